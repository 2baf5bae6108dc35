// Geometric pathway, table stage: the table plane (from the extrinsics or fitted by RANSAC)
// and every pixel's height above it.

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

}  // namespace

TablePlane TablePlaneFromExtrinsics(const Eigen::Isometry3d& X_BC) {
  TablePlane plane;
  plane.normal_C = X_BC.linear().row(2).transpose();
  plane.offset_m = X_BC.translation().z();
  return plane;
}

Eigen::Isometry3d BaseFrameFromPlane(const TablePlane& plane) {
  const Eigen::Vector3d n = plane.normal_C.normalized();
  const Eigen::Vector3d foot_C = -plane.offset_m * n;
  Eigen::Vector3d x = Eigen::Vector3d(0, -1, 0);
  x -= x.dot(n) * n;
  if (x.norm() < 1e-9) x = Eigen::Vector3d(1, 0, 0) - n.x() * n;
  x.normalize();
  const Eigen::Vector3d y = n.cross(x);
  Eigen::Isometry3d X_CB = Eigen::Isometry3d::Identity();
  X_CB.linear().col(0) = x;
  X_CB.linear().col(1) = y;
  X_CB.linear().col(2) = n;
  X_CB.translation() = foot_C;
  return X_CB.inverse();
}

absl::StatusOr<TablePlane> FitTablePlaneRansac(const cv::Mat& depth_m, const PinholeIntrinsics& k,
                                               const RansacOptions& options) {
  if (depth_m.empty() || depth_m.type() != CV_32FC1) {
    return absl::InvalidArgumentError("depth for the plane fit must be a non-empty CV_32FC1");
  }
  // Evenly strided sample of valid pixels, in C.
  int valid = 0;
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* row = depth_m.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) valid += ValidDepth(row[u]);
  }
  if (valid < 50) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth has only ", valid, " valid pixels; the plane fit needs 50"));
  }
  const int stride = std::max(1, valid / std::max(3, options.max_samples));
  std::vector<Eigen::Vector3d> pts;
  int seen = 0;
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* row = depth_m.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      if (!ValidDepth(row[u])) continue;
      if (seen++ % stride != 0) continue;
      pts.push_back(PixelToCamera(k, Eigen::Vector2d(u + 0.5, v + 0.5), row[u]));
    }
  }
  std::mt19937_64 rng(options.seed);
  std::uniform_int_distribution<size_t> pick(0, pts.size() - 1);
  int best_inliers = -1;
  Eigen::Vector3d best_n(0, 0, -1);
  double best_d = 0.0;
  for (int it = 0; it < options.iterations; ++it) {
    const Eigen::Vector3d& a = pts[pick(rng)];
    const Eigen::Vector3d& b = pts[pick(rng)];
    const Eigen::Vector3d& c = pts[pick(rng)];
    Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.norm() < 1e-12) continue;
    n.normalize();
    double d = -n.dot(a);
    if (d < 0) {  // orient toward the camera (the optical centre is above the table)
      n = -n;
      d = -d;
    }
    if (std::acos(std::clamp(-n.z(), -1.0, 1.0)) > options.max_tilt_rad) continue;
    int inliers = 0;
    for (const auto& p : pts) inliers += std::abs(n.dot(p) + d) < options.inlier_threshold_m;
    if (inliers > best_inliers) {
      best_inliers = inliers;
      best_n = n;
      best_d = d;
    }
  }
  if (best_inliers < 0.3 * static_cast<double>(pts.size())) {
    return absl::NotFoundError(absl::StrCat("no table plane found: best plane holds ",
                                            std::max(best_inliers, 0), " of ", pts.size(),
                                            " depth samples"));
  }
  // Least-squares refinement on the inliers.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> in;
  for (const auto& p : pts) {
    if (std::abs(best_n.dot(p) + best_d) < options.inlier_threshold_m) in.push_back(p);
  }
  for (const auto& p : in) mean += p;
  mean /= static_cast<double>(in.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : in) cov += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Vector3d n = eig.eigenvectors().col(0).normalized();
  if (n.dot(best_n) < 0) n = -n;
  TablePlane plane;
  plane.normal_C = n;
  plane.offset_m = -n.dot(mean);
  return plane;
}

cv::Mat HeightAboveTable(const cv::Mat& depth_m, const PinholeIntrinsics& k,
                         const TablePlane& plane) {
  cv::Mat height;
  HeightAboveTableInto(depth_m, k, plane, &height);
  return height;
}

void HeightAboveTableInto(const cv::Mat& depth_m, const PinholeIntrinsics& k,
                          const TablePlane& plane, cv::Mat* height_out) {
  height_out->create(depth_m.size(), CV_32FC1);
  cv::Mat& height = *height_out;
  const Eigen::Vector3d& n = plane.normal_C;
  std::vector<float> ax(depth_m.cols);
  for (int u = 0; u < depth_m.cols; ++u) {
    ax[u] = static_cast<float>(n.x() * (u + 0.5 - k.cx_px) / k.fx_px);
  }
  const float d = static_cast<float>(plane.offset_m);
  for (int v = 0; v < depth_m.rows; ++v) {
    const float by = static_cast<float>(n.y() * (v + 0.5 - k.cy_px) / k.fy_px + n.z());
    const float* z = depth_m.ptr<float>(v);
    float* h = height.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      h[u] = ValidDepth(z[u]) ? z[u] * (ax[u] + by) + d : kNaN;
    }
  }
}

double PixelSizeAtTable(const FrameGeometry& g) {
  const double nz = g.plane.normal_C.z();
  const double z = std::abs(nz) > 1e-9 ? std::abs(g.plane.offset_m / nz) : 1.0;
  return z / g.camera.intrinsics.fx_px;
}

}  // namespace clasp::perception
