#include "services/controller/scene_clearance.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "services/common/robot/kinematics.h"
#include "services/common/status_macros.h"

namespace clasp::controller {
namespace {

// Squared distance from p to the segment a -> b.
double SegmentDistanceSq(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                         const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double len_sq = ab.squaredNorm();
  const double t = len_sq > 0.0 ? std::clamp((p - a).dot(ab) / len_sq, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).squaredNorm();
}

// The rectangle's local coordinates of p (along, across its length).
Eigen::Vector2d InRectangle(const Eigen::Vector2d& p, const Eigen::Vector2d& c, double axis_rad) {
  const Eigen::Vector2d d = p - c;
  const double cs = std::cos(axis_rad);
  const double sn = std::sin(axis_rad);
  return Eigen::Vector2d(cs * d.x() + sn * d.y(), -sn * d.x() + cs * d.y());
}

// Axis-aligned half extents of the rectangle.
Eigen::Vector2d RectangleBox(double axis_rad, double half_length_m, double half_width_m) {
  const double cs = std::abs(std::cos(axis_rad));
  const double sn = std::abs(std::sin(axis_rad));
  return Eigen::Vector2d(cs * half_length_m + sn * half_width_m,
                         sn * half_length_m + cs * half_width_m);
}

// Whether a depth point is the sleeping arm: within arm_keepout_radius_m of its chain
// horizontally, and not lower than the chain there by more than arm_keepout_below_m.
bool OnArm(const SceneClearanceOptions& o, const Eigen::Vector3d& p_B) {
  const double r_sq = o.arm_keepout_radius_m * o.arm_keepout_radius_m;
  for (size_t i = 1; i < o.arm_chain_B.size(); ++i) {
    const Eigen::Vector3d& a = o.arm_chain_B[i - 1];
    const Eigen::Vector3d& b = o.arm_chain_B[i];
    if (SegmentDistanceSq(p_B.head<2>(), a.head<2>(), b.head<2>()) <= r_sq &&
        p_B.z() >= std::min(a.z(), b.z()) - o.arm_keepout_below_m) {
      return true;
    }
  }
  return false;
}

}  // namespace

void SetSleepingArmKeepout(SceneClearanceOptions* options) {
  const robot::JointVector& q = robot::Wx250s().sleep_pose_rad;
  const robot::LinkPoses poses = robot::ForwardKinematics(q);
  options->arm_chain_B.clear();
  for (int i : {robot::kElbow, robot::kForearmRoll, robot::kWristAngle, robot::kWristRotate}) {
    options->arm_chain_B.push_back(poses.X_BL[i].translation());
  }
  options->arm_chain_B.push_back(poses.X_BF.translation());
  // Plus three cells: the depth of the pads' outer edges smears over a cell or two (measured on
  // the simulator's view: the sleeping gripper's edge 5 mm beyond its open pads).
  options->arm_keepout_radius_m = robot::Wx250s().gripper.finger_max_m +
                                  0.5 * cell::DefaultCell().gripper.pad.thickness_m +
                                  3.0 * options->cell_m;
}

absl::Status ValidateSceneClearanceOptions(const SceneClearanceOptions& o) {
  if (!std::isfinite(o.cell_m) || o.cell_m <= 0.0 || o.cell_m > 0.1) {
    return absl::InvalidArgumentError(
        absl::StrCat("scene clearance: cell_m must be in (0, 0.1], got ", o.cell_m));
  }
  if (!std::isfinite(o.table_z_m)) {
    return absl::InvalidArgumentError("scene clearance: table_z_m must be finite");
  }
  if (!o.table_min_xy.allFinite() || !o.table_max_xy.allFinite() ||
      (o.table_max_xy - o.table_min_xy).minCoeff() <= 0.0) {
    return absl::InvalidArgumentError(
        "scene clearance: table_min_xy must be finite and below table_max_xy");
  }
  if (!std::isfinite(o.min_object_height_m) || o.min_object_height_m < 0.0 ||
      !std::isfinite(o.max_object_height_m) || o.max_object_height_m <= o.min_object_height_m) {
    return absl::InvalidArgumentError(
        absl::StrCat("scene clearance: need 0 <= min_object_height_m < max_object_height_m, got ",
                     o.min_object_height_m, " and ", o.max_object_height_m));
  }
  if (!std::isfinite(o.arm_keepout_radius_m) || o.arm_keepout_radius_m < 0.0 ||
      !std::isfinite(o.arm_keepout_below_m) || o.arm_keepout_below_m < 0.0) {
    return absl::InvalidArgumentError(
        "scene clearance: arm_keepout_radius_m and arm_keepout_below_m must be >= 0");
  }
  for (const Eigen::Vector3d& p : o.arm_chain_B) {
    if (!p.allFinite())
      return absl::InvalidArgumentError("scene clearance: arm_chain_B not finite");
  }
  if (!std::isfinite(o.base_keepout_radius_m) || o.base_keepout_radius_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "scene clearance: base_keepout_radius_m must be >= 0, got ", o.base_keepout_radius_m));
  }
  return absl::OkStatus();
}

SceneHeightMap::SceneHeightMap(const SceneClearanceOptions& options) : options_(options) {
  const Eigen::Vector2d size = options_.table_max_xy - options_.table_min_xy;
  nx_ = std::max(1, static_cast<int>(std::ceil(size.x() / options_.cell_m)));
  ny_ = std::max(1, static_cast<int>(std::ceil(size.y() / options_.cell_m)));
  z_.assign(static_cast<size_t>(nx_) * ny_, static_cast<float>(options_.table_z_m));
}

absl::StatusOr<SceneHeightMap> SceneHeightMap::FromDepth(const CameraModel& camera,
                                                         const cv::Mat& depth,
                                                         const SceneClearanceOptions& options) {
  RETURN_IF_ERROR(ValidateSceneClearanceOptions(options));
  RETURN_IF_ERROR(ValidateIntrinsics(camera.intrinsics));
  if (!camera.X_BC.matrix().allFinite()) {
    return absl::InvalidArgumentError("camera.X_BC must be finite");
  }
  if (depth.empty()) return absl::InvalidArgumentError("depth: empty image");
  if (depth.type() != CV_32FC1 && depth.type() != CV_16UC1) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth must be CV_32FC1 (metres) or CV_16UC1 (millimetres), got OpenCV type ",
                     depth.type()));
  }
  if (depth.cols != camera.intrinsics.width_px || depth.rows != camera.intrinsics.height_px) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth is ", depth.cols, "x", depth.rows, " but the camera is ",
                     camera.intrinsics.width_px, "x", camera.intrinsics.height_px));
  }
  SceneHeightMap map(options);
  const double lo_z = options.table_z_m + options.min_object_height_m;
  const double hi_z = options.table_z_m + options.max_object_height_m;
  const double keepout_sq = options.base_keepout_radius_m * options.base_keepout_radius_m;
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 0; u < depth.cols; ++u) {
      const double z_m =
          depth.type() == CV_32FC1 ? depth.at<float>(v, u) : 1e-3 * depth.at<uint16_t>(v, u);
      if (!std::isfinite(z_m) || z_m <= 0.0) continue;
      const Eigen::Vector3d p_B =
          camera.X_BC * PixelToCamera(camera.intrinsics, Eigen::Vector2d(u, v), z_m);
      // Only objects on the table: not the table, not the arm above it or at its base.
      if (p_B.z() < lo_z || p_B.z() > hi_z) continue;
      if (p_B.head<2>().squaredNorm() < keepout_sq) continue;
      if (OnArm(options, p_B)) continue;
      const Eigen::Vector2d cell = (p_B.head<2>() - options.table_min_xy) / options.cell_m;
      const int ix = static_cast<int>(std::floor(cell.x()));
      const int iy = static_cast<int>(std::floor(cell.y()));
      if (ix < 0 || iy < 0 || ix >= map.nx_ || iy >= map.ny_) continue;
      float& z = map.z_[static_cast<size_t>(iy) * map.nx_ + ix];
      z = std::max(z, static_cast<float>(p_B.z()));
    }
  }
  return map;
}

template <typename Inside, typename Visit>
void SceneHeightMap::ForCells(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, Inside inside,
                              Visit visit) const {
  const Eigen::Vector2d a = (lo - options_.table_min_xy) / options_.cell_m;
  const Eigen::Vector2d b = (hi - options_.table_min_xy) / options_.cell_m;
  const int x0 = std::max(0, static_cast<int>(std::floor(a.x())));
  const int y0 = std::max(0, static_cast<int>(std::floor(a.y())));
  const int x1 = std::min(nx_ - 1, static_cast<int>(std::floor(b.x())));
  const int y1 = std::min(ny_ - 1, static_cast<int>(std::floor(b.y())));
  for (int iy = y0; iy <= y1; ++iy) {
    for (int ix = x0; ix <= x1; ++ix) {
      const Eigen::Vector2d centre =
          options_.table_min_xy + options_.cell_m * Eigen::Vector2d(ix + 0.5, iy + 0.5);
      if (inside(centre)) visit(static_cast<size_t>(iy) * nx_ + ix);
    }
  }
}

template <typename Visit>
void SceneHeightMap::ForRectangleCells(const Eigen::Vector2d& c, double axis_rad,
                                       double half_length_m, double half_width_m,
                                       Visit visit) const {
  const Eigen::Vector2d box = RectangleBox(axis_rad, half_length_m, half_width_m);
  ForCells(
      c - box, c + box,
      [&](const Eigen::Vector2d& p) {
        const Eigen::Vector2d l = InRectangle(p, c, axis_rad);
        return std::abs(l.x()) <= half_length_m && std::abs(l.y()) <= half_width_m;
      },
      visit);
}

void SceneHeightMap::ClearRectangle(const Eigen::Vector2d& c, double axis_rad, double half_length_m,
                                    double half_width_m) {
  const float table = static_cast<float>(options_.table_z_m);
  ForRectangleCells(c, axis_rad, half_length_m, half_width_m, [&](size_t i) { z_[i] = table; });
}

void SceneHeightMap::ClearDisc(const Eigen::Vector2d& c, double radius_m) {
  const Eigen::Vector2d r(radius_m, radius_m);
  const float table = static_cast<float>(options_.table_z_m);
  ForCells(
      c - r, c + r, [&](const Eigen::Vector2d& p) { return (p - c).norm() <= radius_m; },
      [&](size_t i) { z_[i] = table; });
}

void SceneHeightMap::RaiseRectangle(const Eigen::Vector2d& c, double axis_rad, double half_length_m,
                                    double half_width_m, double z_m) {
  ForRectangleCells(c, axis_rad, half_length_m, half_width_m,
                    [&](size_t i) { z_[i] = std::max(z_[i], static_cast<float>(z_m)); });
}

double SceneHeightMap::PathDeficit(const std::vector<robot::JointVector>& q_rad, double radius_m,
                                   double hang_m, double margin_m) const {
  double worst = -std::numeric_limits<double>::infinity();
  for (const robot::JointVector& q : q_rad) {
    const Eigen::Vector3d p_BF = robot::FingertipPose(q).translation();
    worst = std::max(worst, MaxZInDisc(p_BF.head<2>(), radius_m) + hang_m + margin_m - p_BF.z());
  }
  return worst;
}

// Queries grow the shape by half a cell's diagonal, so that a cell the shape touches counts.
double SceneHeightMap::MaxZInRectangle(const Eigen::Vector2d& c, double axis_rad,
                                       double half_length_m, double half_width_m) const {
  const double grow = 0.5 * std::sqrt(2.0) * options_.cell_m;
  float best = static_cast<float>(options_.table_z_m);
  ForRectangleCells(c, axis_rad, half_length_m + grow, half_width_m + grow,
                    [&](size_t i) { best = std::max(best, z_[i]); });
  return best;
}

double SceneHeightMap::MaxZInDisc(const Eigen::Vector2d& c, double radius_m) const {
  return MaxZAlongSegment(c, c, radius_m);
}

double SceneHeightMap::MaxZAlongSegment(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                                        double radius_m) const {
  const double r = radius_m + 0.5 * std::sqrt(2.0) * options_.cell_m;
  const Eigen::Vector2d lo = a.cwiseMin(b) - Eigen::Vector2d(r, r);
  const Eigen::Vector2d hi = a.cwiseMax(b) + Eigen::Vector2d(r, r);
  float best = static_cast<float>(options_.table_z_m);
  ForCells(
      lo, hi, [&](const Eigen::Vector2d& p) { return SegmentDistanceSq(p, a, b) <= r * r; },
      [&](size_t i) { best = std::max(best, z_[i]); });
  return best;
}

int SceneHeightMap::occupied_cells() const {
  const float table = static_cast<float>(options_.table_z_m);
  return static_cast<int>(std::count_if(z_.begin(), z_.end(), [&](float z) { return z > table; }));
}

}  // namespace clasp::controller
