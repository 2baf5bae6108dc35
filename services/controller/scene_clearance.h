#pragma once
// Scene clearance: a height map of the table scene in the base frame B, built from the depth
// image the grasp decision was made on, so that the planner can keep the fingers, and the
// object they carry, above everything else on the table (issue 11: "transport and retreat
// paths clear the highest point under them by a margin").
//
// The map is a grid over the table top (cell::TableLayout) holding, per cell, the highest
// surface point seen there, z in B, metres. Cells nobody saw, or that saw only the table, hold
// the table height. What the camera cannot see (below an overhang, behind a tall object) is
// not in the map: the margins are there for it.

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/cell/cell.h"
#include "services/common/robot/wx250s.h"

namespace clasp::controller {

struct SceneClearanceOptions {
  // Grid cell size, metres (> 0): 5 mm resolves the 3-8 mm gaps of tight clutter only
  // roughly, which is why queries take a radius.
  double cell_m = 0.005;
  // The table: its plane and extent in B.
  double table_z_m = cell::DefaultCell().table.surface_z_m;
  Eigen::Vector2d table_min_xy = cell::DefaultCell().table.table_min;
  Eigen::Vector2d table_max_xy = cell::DefaultCell().table.table_max;
  // Points less than this above the table are the table (depth noise, the zones' markings),
  // metres (>= 0).
  double min_object_height_m = 0.004;
  // Points more than this above the table are not objects on it but the arm itself (its
  // sleep pose is in view) or noise, metres (> 0); desktop objects are well below it.
  double max_object_height_m = 0.20;
  // The arm's base stands within this of the base origin, metres (>= 0): nothing placed on
  // the table lies there, so depth there is the arm.
  double base_keepout_radius_m = 0.12;
  // The arm asleep (the pose the decision frame is taken in): its chain of link frames and
  // fingertip in B (SleepingArmChain), and how far around it, horizontally, depth that is not
  // below the chain's lower end by more than arm_keepout_below_m is the arm, metres (>= 0).
  std::vector<Eigen::Vector3d> arm_chain_B;
  double arm_keepout_radius_m = 0.0;
  double arm_keepout_below_m = 0.02;
};

// The wx250s at its sleep pose: the elbow, forearm, wrist and wrist-rotate frames and the
// fingertip in B (robot::ForwardKinematics), and the reach of the gripper around that chain:
// the open jaws' half span (finger_max_m plus half a pad, cell::PadGeometry) plus three cells
// of options->cell_m. Fills arm_chain_B and arm_keepout_radius_m.
void SetSleepingArmKeepout(SceneClearanceOptions* options);

// INVALID_ARGUMENT naming the field for malformed options.
absl::Status ValidateSceneClearanceOptions(const SceneClearanceOptions& options);

class SceneHeightMap {
 public:
  // A flat table (every cell at table_z_m).
  explicit SceneHeightMap(const SceneClearanceOptions& options = {});

  // The map of what `depth` (CV_32FC1 metres along the optical axis, NaN = invalid, or CV_16UC1
  // millimetres, 0 = invalid) shows through `camera`. INVALID_ARGUMENT naming the field for bad
  // intrinsics, a depth image that is empty, of another type or of a size other than the
  // intrinsics', or bad options.
  static absl::StatusOr<SceneHeightMap> FromDepth(const CameraModel& camera, const cv::Mat& depth,
                                                  const SceneClearanceOptions& options = {});

  // Forgets (sets to the table) every cell whose centre lies within the rectangle centred at
  // p_BCenter_xy with its length along axis_rad (from +x of B), half extents half_length_m x
  // half_width_m: the object the gripper carries is not an obstacle to itself.
  void ClearRectangle(const Eigen::Vector2d& p_BCenter_xy, double axis_rad, double half_length_m,
                      double half_width_m);
  // The same for a disc.
  void ClearDisc(const Eigen::Vector2d& p_BCenter_xy, double radius_m);
  // Raises every cell within the rectangle to at least z_m (B): an object put down there
  // after the image was taken.
  void RaiseRectangle(const Eigen::Vector2d& p_BCenter_xy, double axis_rad, double half_length_m,
                      double half_width_m, double z_m);

  // The highest surface z in B over the rectangle (as ClearRectangle) or the disc; the table
  // height where nothing is higher. Cells that the shape touches count.
  double MaxZInRectangle(const Eigen::Vector2d& p_BCenter_xy, double axis_rad, double half_length_m,
                         double half_width_m) const;
  double MaxZInDisc(const Eigen::Vector2d& p_BCenter_xy, double radius_m) const;
  // Over every point within radius_m of the segment a -> b.
  double MaxZAlongSegment(const Eigen::Vector2d& p_BA_xy, const Eigen::Vector2d& p_BB_xy,
                          double radius_m) const;

  // How far a path dips into the scene: the largest, over the fingertip positions of the
  // joint configurations q_rad, of (the highest point within radius_m of the fingertip's x, y)
  // + hang_m + margin_m - (the fingertip's z); -infinity for no configuration. hang_m is how
  // far below the fingertip what it carries may reach, metres.
  double PathDeficit(const std::vector<robot::JointVector>& q_rad, double radius_m, double hang_m,
                     double margin_m) const;

  double table_z_m() const { return options_.table_z_m; }
  // Cells holding something above the table.
  int occupied_cells() const;

 private:
  // Visits the cells whose centre lies within `inside`'s shape, given its bounding box.
  template <typename Inside, typename Visit>
  void ForCells(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, Inside inside,
                Visit visit) const;
  // Visits the cells whose centre lies in the rectangle (centre, long axis at axis_rad, half
  // extents).
  template <typename Visit>
  void ForRectangleCells(const Eigen::Vector2d& p_BCenter_xy, double axis_rad, double half_length_m,
                         double half_width_m, Visit visit) const;

  SceneClearanceOptions options_;
  int nx_ = 0;
  int ny_ = 0;
  std::vector<float> z_;  // row-major (iy * nx_ + ix), z in B
};

}  // namespace clasp::controller
