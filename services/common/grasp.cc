#include "services/common/grasp.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace clasp {

double ImageGrasp::angle_rad() const {
  const Eigen::Vector2d d = p2_px - p1_px;
  double a = std::atan2(d.y(), d.x());
  // Fold into (-pi/2, pi/2]: a jaw direction and its opposite are the same grasp.
  if (a <= -std::numbers::pi / 2) a += std::numbers::pi;
  if (a > std::numbers::pi / 2) a -= std::numbers::pi;
  return a;
}

const char* VerdictName(Verdict v) {
  switch (v) {
    case Verdict::kSuccess: return "SUCCESS";
    case Verdict::kAdjustmentNeeded: return "ADJUSTMENT_NEEDED";
    case Verdict::kObjectRemoved: return "OBJECT_REMOVED";
    default: return "UNSPECIFIED";
  }
}

std::optional<TopSurfaceEstimate> EstimateTopSurface(const CameraModel& camera,
                                                     const cv::Mat& depth_m,
                                                     const ImageGrasp& grasp,
                                                     const TopSurfaceSampling& sampling,
                                                     double table_z_m) {
  if (depth_m.empty()) return std::nullopt;
  std::vector<cv::Point> pixels;
  const Eigen::Vector2d c = grasp.center_px();
  const int cu = static_cast<int>(std::floor(c.x()));
  const int cv_ = static_cast<int>(std::floor(c.y()));
  const int r = sampling.window_radius_px;
  for (int dv = -r; dv <= r; ++dv) {
    for (int du = -r; du <= r; ++du) pixels.emplace_back(cu + du, cv_ + dv);
  }
  // One sample per pixel of length along the central fraction of p1 -> p2.
  const Eigen::Vector2d half = 0.5 * sampling.jaw_line_fraction * (grasp.p2_px - grasp.p1_px);
  const int n = static_cast<int>(std::ceil(2.0 * half.norm()));
  for (int i = 0; i <= n && n > 0; ++i) {
    const Eigen::Vector2d p = c - half + (2.0 * i / n) * half;
    pixels.emplace_back(static_cast<int>(std::floor(p.x())), static_cast<int>(std::floor(p.y())));
  }
  std::vector<double> h;
  h.reserve(pixels.size());
  for (const cv::Point& px : pixels) {
    if (px.x < 0 || px.y < 0 || px.x >= depth_m.cols || px.y >= depth_m.rows) continue;
    const float z = depth_m.at<float>(px.y, px.x);
    if (!std::isfinite(z) || z <= 0.0f) continue;
    // The pixel centre is at (u + 0.5, v + 0.5).
    const Eigen::Vector3d p_CP =
        PixelToCamera(camera.intrinsics, Eigen::Vector2d(px.x + 0.5, px.y + 0.5), z);
    h.push_back((camera.X_BC * p_CP).z() - table_z_m);
  }
  if (h.empty()) return std::nullopt;
  std::sort(h.begin(), h.end());
  const double pos = sampling.height_percentile * static_cast<double>(h.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, h.size() - 1);
  TopSurfaceEstimate out;
  out.height_m = std::max(0.0, h[lo] + (pos - static_cast<double>(lo)) * (h[hi] - h[lo]));
  out.samples = static_cast<int>(h.size());
  return out;
}

}  // namespace clasp
