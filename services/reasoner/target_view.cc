#include "services/reasoner/target_view.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"
#include "services/common/status_macros.h"

namespace clasp::reasoner {
namespace {

constexpr int kProfileStations = 32;

absl::Status ValidateMask(const cv::Mat& mask, const PinholeIntrinsics& k,
                          absl::string_view field) {
  if (mask.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " is empty"));
  if (mask.type() != CV_8UC1) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be CV_8UC1, got type ", mask.type()));
  }
  if (mask.cols != k.width_px || mask.rows != k.height_px) {
    return absl::InvalidArgumentError(absl::StrCat(field, " is ", mask.cols, "x", mask.rows,
                                                   ", the camera is ", k.width_px, "x",
                                                   k.height_px));
  }
  return absl::OkStatus();
}

// Outward normals along a closed contour, from the tangent over +-k points; the sign is chosen by
// a majority vote of "outside in front, inside behind" so it does not depend on the orientation
// findContours happens to return.
std::vector<ContourPoint> ContourWithNormals(const TargetView& view,
                                             const std::vector<cv::Point>& pts) {
  const int n = static_cast<int>(pts.size());
  std::vector<ContourPoint> out(n);
  if (n < 3) return out;
  const int k = std::clamp(n / 40, 2, 6);
  int votes = 0;
  for (int i = 0; i < n; ++i) {
    const cv::Point a = pts[(i - k + n) % n];
    const cv::Point b = pts[(i + k) % n];
    Eigen::Vector2d t(b.x - a.x, b.y - a.y);
    if (t.norm() < 1e-9) t = Eigen::Vector2d(1.0, 0.0);
    t.normalize();
    out[i].p_px = Eigen::Vector2d(pts[i].x + 0.5, pts[i].y + 0.5);
    out[i].normal = Eigen::Vector2d(t.y(), -t.x());
    const bool front_out = !view.InMask(out[i].p_px + 1.5 * out[i].normal);
    const bool back_in = view.InMask(out[i].p_px - 1.5 * out[i].normal);
    const bool front_in = view.InMask(out[i].p_px + 1.5 * out[i].normal);
    const bool back_out = !view.InMask(out[i].p_px - 1.5 * out[i].normal);
    votes += (front_out && back_in) ? 1 : 0;
    votes -= (front_in && back_out) ? 1 : 0;
  }
  if (votes < 0) {
    for (ContourPoint& c : out) c.normal = -c.normal;
  }
  return out;
}

}  // namespace

Eigen::Vector2d ObjectFrame::axis() const {
  return Eigen::Vector2d(std::cos(axis_rad), std::sin(axis_rad));
}
Eigen::Vector2d ObjectFrame::normal() const {
  return Eigen::Vector2d(-std::sin(axis_rad), std::cos(axis_rad));
}
Eigen::Vector2d ObjectFrame::ToFrame(const Eigen::Vector2d& p_px) const {
  const Eigen::Vector2d d = p_px - centroid_px;
  return Eigen::Vector2d(d.dot(axis()), d.dot(normal()));
}
Eigen::Vector2d ObjectFrame::FromFrame(const Eigen::Vector2d& q) const {
  return centroid_px + q.x() * axis() + q.y() * normal();
}

double FoldAngle(double a) {
  a = std::fmod(a, std::numbers::pi);
  if (a <= -std::numbers::pi / 2) a += std::numbers::pi;
  if (a > std::numbers::pi / 2) a -= std::numbers::pi;
  return a;
}

double UndirectedAngleDiff(double a, double b) {
  const double d = std::fmod(std::abs(a - b), std::numbers::pi);
  return std::min(d, std::numbers::pi - d);
}

double MetresPerPixel(const PinholeIntrinsics& k, double z_m) {
  return z_m / (0.5 * (k.fx_px + k.fy_px));
}

ObjectFrame ComputeObjectFrame(const cv::Mat& mask) {
  ObjectFrame f;
  const cv::Moments m = cv::moments(mask, /*binaryImage=*/true);
  if (m.m00 <= 0.0) return f;
  // Pixel centres sit at integer + 0.5 (camera.h convention).
  f.centroid_px = Eigen::Vector2d(m.m10 / m.m00 + 0.5, m.m01 / m.m00 + 0.5);
  f.axis_rad = FoldAngle(0.5 * std::atan2(2.0 * m.mu11, m.mu20 - m.mu02));
  const double mean = 0.5 * (m.mu20 + m.mu02);
  const double dev = std::sqrt(0.25 * (m.mu20 - m.mu02) * (m.mu20 - m.mu02) + m.mu11 * m.mu11);
  const double l1 = mean + dev;
  const double l2 = std::max(mean - dev, 1e-9);
  f.elongation = std::sqrt(l1 / l2);
  std::vector<cv::Point> pts;
  cv::findNonZero(mask, pts);
  f.min_along_px = 0.0;
  f.max_along_px = 0.0;
  for (const cv::Point& p : pts) {
    const double a = f.ToFrame(Eigen::Vector2d(p.x + 0.5, p.y + 0.5)).x();
    f.min_along_px = std::min(f.min_along_px, a - 0.5);
    f.max_along_px = std::max(f.max_along_px, a + 0.5);
  }
  return f;
}

bool TargetView::InImage(const Eigen::Vector2d& p) const {
  return p.x() >= 0.0 && p.y() >= 0.0 && p.x() < width_px && p.y() < height_px;
}

bool TargetView::InMask(const Eigen::Vector2d& p) const {
  if (!InImage(p)) return false;
  return mask.at<uint8_t>(static_cast<int>(p.y()), static_cast<int>(p.x())) != 0;
}

double TargetView::BoundaryDistancePx(const Eigen::Vector2d& p) const {
  if (!InImage(p)) return 0.0;
  const int r = static_cast<int>(p.y());
  const int c = static_cast<int>(p.x());
  const float d = mask.at<uint8_t>(r, c) ? dist_in.at<float>(r, c) : dist_out.at<float>(r, c);
  return std::max(0.0, static_cast<double>(d) - 0.5);
}

double TargetView::TableDepthAt(const Eigen::Vector2d& p) const {
  const auto p_B = PixelRayToBasePlane(scene->camera, p, 0.0);
  if (!p_B) return std::nan("");
  return (scene->camera.X_BC.inverse() * *p_B).z();
}

absl::StatusOr<TargetView> BuildTargetView(const Scene& scene, int target_id) {
  const PinholeIntrinsics& k = scene.camera.intrinsics;
  if (scene.objects.empty()) return absl::InvalidArgumentError("scene.objects is empty");
  RETURN_IF_ERROR(ValidateIntrinsics(k));
  if (!scene.depth.empty() && (scene.depth.type() != CV_32FC1 || scene.depth.cols != k.width_px ||
                               scene.depth.rows != k.height_px)) {
    return absl::InvalidArgumentError("scene.depth must be CV_32FC1 of the camera's size");
  }
  if (!scene.rgb.empty() && (scene.rgb.type() != CV_8UC3 || scene.rgb.cols != k.width_px ||
                             scene.rgb.rows != k.height_px)) {
    return absl::InvalidArgumentError("scene.rgb must be CV_8UC3 of the camera's size");
  }
  TargetView view;
  view.scene = &scene;
  view.width_px = k.width_px;
  view.height_px = k.height_px;
  view.others = cv::Mat::zeros(k.height_px, k.width_px, CV_8UC1);
  std::string ids;
  for (size_t i = 0; i < scene.objects.size(); ++i) {
    const ObjectInstance& obj = scene.objects[i];
    RETURN_IF_ERROR(ValidateMask(obj.mask, k, absl::StrCat("scene.objects[", i, "].mask")));
    absl::StrAppend(&ids, ids.empty() ? "" : ", ", obj.id);
    if (obj.id == target_id && view.target == nullptr) {
      view.target = &obj;
    } else {
      cv::bitwise_or(view.others, obj.mask, view.others);
    }
  }
  if (view.target == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("target_id ", target_id, " is not in the scene (ids: ", ids, ")"));
  }
  cv::threshold(view.target->mask, view.mask, 0, 255, cv::THRESH_BINARY);
  cv::threshold(view.others, view.others, 0, 255, cv::THRESH_BINARY);
  if (cv::countNonZero(view.mask) == 0) {
    return absl::InvalidArgumentError(absl::StrCat("target ", target_id, " has an empty mask"));
  }
  cv::distanceTransform(view.mask, view.dist_in, cv::DIST_L2, cv::DIST_MASK_5);
  cv::Mat inv;
  cv::bitwise_not(view.mask, inv);
  cv::distanceTransform(inv, view.dist_out, cv::DIST_L2, cv::DIST_MASK_5);
  cv::bitwise_not(view.others, inv);
  cv::distanceTransform(inv, view.dist_others, cv::DIST_L2, cv::DIST_MASK_5);

  // Contour with outward normals (the largest external boundary).
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(view.mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  size_t best = 0;
  for (size_t i = 1; i < contours.size(); ++i) {
    if (contours[i].size() > contours[best].size()) best = i;
  }
  if (!contours.empty()) view.contour = ContourWithNormals(view, contours[best]);

  view.frame = ComputeObjectFrame(view.mask);

  // Depth of the top surface: median valid depth inside the mask, else the 3D centroid.
  std::vector<float> depths;
  if (!scene.depth.empty()) {
    for (int r = 0; r < view.height_px; ++r) {
      const uint8_t* m = view.mask.ptr<uint8_t>(r);
      const float* d = scene.depth.ptr<float>(r);
      for (int c = 0; c < view.width_px; ++c) {
        if (m[c] && std::isfinite(d[c]) && d[c] > 0.0f) depths.push_back(d[c]);
      }
    }
  }
  const double table_depth = view.TableDepthAt(view.frame.centroid_px);
  if (!depths.empty()) {
    std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
    view.top_depth_m = depths[depths.size() / 2];
    view.height_m = std::isfinite(table_depth) ? std::max(0.0, table_depth - view.top_depth_m)
                                               : view.target->height_m;
  } else {
    const Eigen::Vector3d p_C = scene.camera.X_BC.inverse() * view.target->p_BCentroid;
    view.top_depth_m = p_C.z() > 1e-6 ? p_C.z() : table_depth - view.target->height_m;
    view.height_m = view.target->height_m;
  }
  if (!std::isfinite(view.top_depth_m) || view.top_depth_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("target ", target_id, ": no valid depth (scene.depth or p_BCentroid)"));
  }
  view.metres_per_px = MetresPerPixel(k, view.top_depth_m);

  // Width profile across the principal axis.
  view.width_profile_px.assign(kProfileStations, 0.0);
  std::vector<double> lo(kProfileStations, 1e18), hi(kProfileStations, -1e18);
  std::vector<cv::Point> pts;
  cv::findNonZero(view.mask, pts);
  const double span = std::max(view.frame.max_along_px - view.frame.min_along_px, 1e-6);
  for (const cv::Point& p : pts) {
    const Eigen::Vector2d q = view.frame.ToFrame(Eigen::Vector2d(p.x + 0.5, p.y + 0.5));
    const int s =
        std::clamp(static_cast<int>((q.x() - view.frame.min_along_px) / span * kProfileStations), 0,
                   kProfileStations - 1);
    lo[s] = std::min(lo[s], q.y());
    hi[s] = std::max(hi[s], q.y());
  }
  for (int s = 0; s < kProfileStations; ++s) {
    view.width_profile_px[s] = hi[s] >= lo[s] ? hi[s] - lo[s] + 1.0 : 0.0;
  }
  return view;
}

}  // namespace clasp::reasoner
