#pragma once
// One description of the robot cell: the arm, its gripper and finger pads, how low the
// fingertips may go, the table and where objects spawn on it, the category zones, the camera
// mount and the contact parameters. Written once here; the simulator builds its world from
// it, and the controller, reasoner and judger derive their limits from it (issue 17).
//
// Frames and units: B is the arm's base frame (x forward, y left, z up; the table surface at
// z = surface_z_m); every length is metres, every angle radians, every force newtons.
//
// DefaultCell() is the WidowX 250S desk cell the simulator models. A real cell differs in
// its table, zones and camera (a robot file, issue 15); its arm and gripper are the same.

#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "services/common/robot/wx250s.h"
#include "services/common/scene.h"

namespace clasp::cell {

// A finger pad: a box centred on its finger frame (services/simulator/PHYSICS.md).
struct PadGeometry {
  double thickness_m = 0.016;  // along the jaw (closing) axis
  double length_m = 0.050;     // along the approach axis, up from the fingertip
  double width_m = 0.020;      // across the jaw axis

  // How far each pad's inner face stands in from its finger frame.
  double inward_m() const { return 0.5 * thickness_m; }
};

// The palm: the gripper's body above the pads (the wrist_rotate link's housing), a box whose
// underside is the pads' top (services/simulator/PHYSICS.md): wider than the open jaws, it is
// what meets a neighbour taller than the grasped object's top plus a pad length.
struct PalmGeometry {
  double span_m = 0.09;       // along the jaw (closing) axis
  double thickness_m = 0.03;  // across the jaw axis
  // Gap between the pads' top and the palm's underside.
  double gap_above_pads_m = 0.0005;
};

struct GripperCell {
  PadGeometry pad;
  PalmGeometry palm;
  // Squeeze of each jaw at effort_fraction 1 (the simulated force-limited finger motors).
  double max_squeeze_force_n = 20.0;
  // How far below an object's top surface the fingertips go for a grasp (the pads then
  // cover the top 20 mm of the object's sides).
  double finger_insertion_m = 0.020;
  // Clearance the open pads keep from the object on each side on the way down.
  double jaw_clearance_m = 0.002;
  // Travel the pads still have when they meet the narrowest graspable object: a closed
  // gripper squeezes nothing.
  double min_squeeze_travel_m = 0.002;
};

// Lowest heights above the table surface.
struct HeightFloors {
  // The fingertip (frame F, between the pad tips). The simulated pads are soft and may brush
  // the table, and flat objects need it (the scissors' grasp is 2 mm up).
  double min_fingertip_height_m = 0.003;
  // The forearm, wrist and wrist-rotate link frames.
  double min_link_height_m = 0.03;
};

struct TableLayout {
  double surface_z_m = 0.0;
  double thickness_m = 0.04;
  // The table top's extent in B.
  Eigen::Vector2d table_min{-0.30, -0.60};
  Eigen::Vector2d table_max{0.90, 0.60};
  // Where generated scenes put objects: in front of the arm, within reach, clear of the zones.
  Eigen::Vector2d spawn_min{0.12, -0.21};
  Eigen::Vector2d spawn_max{0.46, 0.21};

  // True when (x, y) in B is over the table top.
  bool Contains(const Eigen::Vector2d& p_B) const {
    return p_B.x() >= table_min.x() && p_B.x() <= table_max.x() && p_B.y() >= table_min.y() &&
           p_B.y() <= table_max.y();
  }
};

// The overhead camera: a pinhole `distance_m` from the point it looks at, image right along
// base -y (image up = `up_B`), tilted toward the arm by the caller's tilt.
struct CameraMount {
  Eigen::Vector3d look_at_B{0.28, 0.0, 0.0};
  double distance_m = 0.9;
  double horizontal_fov_rad = 50.0 * 3.14159265358979323846 / 180.0;
  Eigen::Vector3d up_B{0.0, -1.0, 0.0};
};

// Contacts between objects, pads, links and the table (PHYSICS.md has the reasons).
struct ContactParameters {
  double friction_coefficient = 0.5;  // mu, the paper's simulation
  // Finger pads: soft rubber.
  double pad_stiffness_n_m = 2e4;
  double pad_damping_n_s_m = 20.0;
  // Arm links (kinematic bodies) against objects and the table: a stiff spring, so that a
  // link pressing an object onto the table meets a bounded force instead of an unsolvable LCP.
  double link_stiffness_n_m = 1e5;
  double link_damping_n_s_m = 100.0;
};

struct Cell {
  const robot::ArmDescription* arm = &robot::Wx250s();
  GripperCell gripper;
  HeightFloors floors;
  TableLayout table;
  std::vector<Zone> zones;  // toys, blocks, tools
  CameraMount camera;
  ContactParameters contact;
};

// The WidowX 250S desk cell (a process-wide constant).
const Cell& DefaultCell();

// INVALID_ARGUMENT naming the field (e.g. "gripper.pad.thickness_m") for a cell no service
// could work in: a non-finite or non-positive length, stiffness or distance; pads so thick
// that the closed fingers leave no gap or no graspable width; an empty table or a spawn area
// or zone not on it; a field of view outside (0, pi); a camera up parallel to its view.
absl::Status ValidateCell(const Cell& cell);

// Derived figures, so that no service keeps its own copy.
//
// The free gap between the pads with the fingers fully closed and fully open.
double MinPadGap_m(const Cell& cell);
double MaxPadGap_m(const Cell& cell);
// The object widths a grasp is planned for: from the closed gap plus the squeeze travel to
// the open gap less the clearance either side.
double MinGraspWidth_m(const Cell& cell);
double MaxGraspWidth_m(const Cell& cell);

}  // namespace clasp::cell
