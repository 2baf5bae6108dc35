// Geometric pathway, description stage: an instance's metric geometry (box, mask, centroids
// in B, principal axis, length, width, height, hull, width profile, dominant colours).

#include "services/perception/geometric_pathway.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <random>

#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace clasp::perception {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

inline bool ValidDepth(float z) { return std::isfinite(z) && z > 0.0f; }

// The point in B seen at pixel centre (u + 0.5, v + 0.5): from depth when valid, else from the
// ray cut with the plane z = plane_z_B.
inline Eigen::Vector3d PointInBase(const CameraModel& camera, int u, int v, float depth,
                                   double plane_z_B) {
  const PinholeIntrinsics& k = camera.intrinsics;
  const Eigen::Vector3d ray_C((u + 0.5 - k.cx_px) / k.fx_px, (v + 0.5 - k.cy_px) / k.fy_px, 1.0);
  if (ValidDepth(depth)) return camera.X_BC * (ray_C * static_cast<double>(depth));
  const Eigen::Vector3d ray_B = camera.X_BC.linear() * ray_C;
  const Eigen::Vector3d o = camera.X_BC.translation();
  const double t = std::abs(ray_B.z()) > 1e-12 ? (plane_z_B - o.z()) / ray_B.z() : 0.0;
  return o + t * ray_B;
}

}  // namespace

absl::StatusOr<ObjectInstance> DescribeInstance(const cv::Mat& mask_in, const cv::Mat& rgb,
                                                const FrameGeometry& g,
                                                const SegmentationOptions& options, int id,
                                                const cv::Rect& box_hint) {
  const cv::Rect roi = box_hint.area() > 0 ? box_hint : cv::boundingRect(mask_in);
  if (roi.area() == 0) {
    return absl::InvalidArgumentError(absl::StrCat("instance ", id, " has an empty mask"));
  }
  ObjectInstance o;
  o.id = id;
  // Share the caller's mask when it is already 0/255 (the pipeline's masks are), else copy.
  bool binary = mask_in.type() == CV_8UC1;
  for (int v = roi.y; binary && v < roi.y + roi.height; ++v) {
    const std::uint8_t* mk = mask_in.ptr<std::uint8_t>(v);
    for (int u = roi.x; u < roi.x + roi.width; ++u) binary &= mk[u] == 0 || mk[u] == 255;
  }
  if (binary) {
    o.mask = mask_in;
  } else {
    o.mask = cv::Mat::zeros(mask_in.size(), CV_8UC1);
    o.mask.setTo(255, mask_in);
  }
  const cv::Mat roi_mask = o.mask(roi);
  o.box = {roi.x, roi.y, roi.width, roi.height};

  // Image moments and outline.
  const cv::Moments m = cv::moments(roi_mask, true);
  o.area_px = m.m00;
  o.centroid_px = Eigen::Vector2d(roi.x + m.m10 / m.m00 + 0.5, roi.y + m.m01 / m.m00 + 0.5);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(roi_mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE, roi.tl());
  std::vector<cv::Point> outline;
  for (const auto& c : contours) outline.insert(outline.end(), c.begin(), c.end());
  o.min_area_rect = cv::minAreaRect(outline);
  cv::convexHull(outline, o.convex_hull_px);

  // Points of the visible surface in B.
  const bool has_depth = !g.depth_m.empty();
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(static_cast<size_t>(o.area_px));
  double depth_sum = 0.0;
  int depth_count = 0;
  for (int v = roi.y; v < roi.y + roi.height; ++v) {
    const std::uint8_t* mk = o.mask.ptr<std::uint8_t>(v);
    const float* z = has_depth ? g.depth_m.ptr<float>(v) : nullptr;
    for (int u = roi.x; u < roi.x + roi.width; ++u) {
      if (!mk[u]) continue;
      const float d = z ? z[u] : kNaN;
      if (has_depth && !ValidDepth(d)) continue;
      if (ValidDepth(d)) {
        depth_sum += d;
        ++depth_count;
      }
      pts.push_back(PointInBase(g.camera, u, v, d, options.rgb_only_projection_height_m));
    }
  }
  if (pts.empty()) {  // depth given but invalid everywhere on the mask: project on the table
    for (int v = roi.y; v < roi.y + roi.height; ++v) {
      for (int u = roi.x; u < roi.x + roi.width; ++u) {
        if (o.mask.at<std::uint8_t>(v, u)) {
          pts.push_back(PointInBase(g.camera, u, v, kNaN, options.rgb_only_projection_height_m));
        }
      }
    }
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  o.p_BCentroid = mean;
  if (depth_count > 0) {
    std::vector<double> zs(pts.size());
    for (size_t i = 0; i < pts.size(); ++i) zs[i] = pts[i].z();
    const size_t k = std::min(zs.size() - 1, static_cast<size_t>(0.98 * zs.size()));
    std::nth_element(zs.begin(), zs.begin() + k, zs.end());
    o.height_m = std::max(0.0, zs[k]);
  }
  const double pixel_m =
      depth_count > 0 ? depth_sum / depth_count / g.camera.intrinsics.fx_px : PixelSizeAtTable(g);

  // Principal axis of the footprint in B (PCA of x, y).
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  for (const auto& p : pts) {
    const Eigen::Vector2d d = p.head<2>() - mean.head<2>();
    cov += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  Eigen::Vector2d a = eig.eigenvectors().col(1).normalized();
  // Orient the axis so that it runs toward +u in the image (angle in (-pi/2, pi/2]).
  const Eigen::Isometry3d X_CB = g.camera.X_BC.inverse();
  auto project = [&](const Eigen::Vector2d& xy) {
    const auto uv =
        ProjectToPixel(g.camera.intrinsics, X_CB * Eigen::Vector3d(xy.x(), xy.y(), mean.z()));
    return uv.value_or(Eigen::Vector2d::Zero());
  };
  Eigen::Vector2d duv = project(mean.head<2>() + 0.01 * a) - project(mean.head<2>() - 0.01 * a);
  if (!(duv.x() > 1e-12 || (std::abs(duv.x()) <= 1e-12 && duv.y() > 0))) {
    a = -a;
    duv = -duv;
  }
  o.principal_angle_rad = std::atan2(duv.y(), duv.x());
  if (o.principal_angle_rad <= -M_PI / 2) o.principal_angle_rad += M_PI;
  if (o.principal_angle_rad > M_PI / 2) o.principal_angle_rad -= M_PI;
  const Eigen::Vector2d b(-a.y(), a.x());

  // Extents along and across the axis, and the width profile at evenly spaced stations.
  double s_min = 1e9, s_max = -1e9, t_min = 1e9, t_max = -1e9;
  std::vector<Eigen::Vector2d> st(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    const Eigen::Vector2d d = pts[i].head<2>() - mean.head<2>();
    st[i] = Eigen::Vector2d(d.dot(a), d.dot(b));
    s_min = std::min(s_min, st[i].x());
    s_max = std::max(s_max, st[i].x());
    t_min = std::min(t_min, st[i].y());
    t_max = std::max(t_max, st[i].y());
  }
  o.length_m = s_max - s_min + pixel_m;
  o.width_m = t_max - t_min + pixel_m;
  const int stations = std::max(1, options.profile_stations);
  std::vector<double> lo(stations, 1e9), hi(stations, -1e9);
  const double span = std::max(s_max - s_min, 1e-9);
  for (const auto& p : st) {
    const int k = std::clamp(static_cast<int>((p.x() - s_min) / span * stations), 0, stations - 1);
    lo[k] = std::min(lo[k], p.y());
    hi[k] = std::max(hi[k], p.y());
  }
  // Stations between pixel columns (more stations than pixels) take the nearest filled one.
  o.width_profile_m.assign(stations, 0.0);
  for (int k = 0; k < stations; ++k) {
    int src = -1;
    for (int d = 0; d < stations && src < 0; ++d) {
      if (k - d >= 0 && hi[k - d] >= lo[k - d])
        src = k - d;
      else if (k + d < stations && hi[k + d] >= lo[k + d])
        src = k + d;
    }
    if (src >= 0) o.width_profile_m[k] = hi[src] - lo[src] + pixel_m;
  }

  // Dominant colours: the most populated 8-level RGB bins, as the mean of their pixels.
  std::map<int, cv::Vec4d> bins;  // bin -> (sum r, g, b, count)
  for (int v = roi.y; v < roi.y + roi.height; ++v) {
    const std::uint8_t* mk = o.mask.ptr<std::uint8_t>(v);
    const cv::Vec3b* c = rgb.ptr<cv::Vec3b>(v);
    for (int u = roi.x; u < roi.x + roi.width; ++u) {
      if (!mk[u]) continue;
      const int bin = (c[u][0] >> 5) << 6 | (c[u][1] >> 5) << 3 | (c[u][2] >> 5);
      bins[bin] += cv::Vec4d(c[u][0], c[u][1], c[u][2], 1.0);
    }
  }
  std::vector<cv::Vec4d> sorted;
  for (const auto& [bin, s] : bins) sorted.push_back(s);
  std::sort(sorted.begin(), sorted.end(),
            [](const cv::Vec4d& x, const cv::Vec4d& y) { return x[3] > y[3]; });
  for (const auto& s : sorted) {
    if (static_cast<int>(o.dominant_colours_rgb.size()) >= options.max_dominant_colours) break;
    if (!o.dominant_colours_rgb.empty() && s[3] < 0.08 * o.area_px) break;
    o.dominant_colours_rgb.push_back(cv::Vec3b(cv::saturate_cast<uchar>(s[0] / s[3]),
                                               cv::saturate_cast<uchar>(s[1] / s[3]),
                                               cv::saturate_cast<uchar>(s[2] / s[3])));
  }
  return o;
}

}  // namespace clasp::perception
