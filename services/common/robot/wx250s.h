#pragma once
// The WidowX 250S (wx250s) arm description as data. Figures from Interbotix's published
// robot description (wx250s.urdf.xacro, wx250s.yaml), see shared/reference/widowx250s.md.

#include <array>
#include <string_view>

#include "Eigen/Core"

namespace clasp::robot {

inline constexpr int kNumArmJoints = 6;
using JointVector = Eigen::Matrix<double, kNumArmJoints, 1>;

// Joint indices in the order of the kinematic chain.
enum JointIndex { kWaist = 0, kShoulder, kElbow, kForearmRoll, kWristAngle, kWristRotate };

struct JointDescription {
  std::string_view name;
  Eigen::Vector3d axis;             // in the joint's own frame
  Eigen::Vector3d origin_m;         // translation from the parent joint frame at q = 0
  double lower_rad;
  double upper_rad;
  double max_velocity_rad_s;
  double max_acceleration_rad_s2;
};

struct GripperDescription {
  // Each finger's distance from the gripper centre line (finger frames), metres.
  double finger_min_m = 0.015;
  double finger_max_m = 0.037;
  double max_finger_speed_m_s = 1.0;
};

// Arm description: joints in chain order plus the fixed offset from wrist_rotate to the
// fingertip frame (ee_gripper, between the fingertips), all along +x.
struct ArmDescription {
  std::array<JointDescription, kNumArmJoints> joints;
  double wrist_to_fingertip_m;  // 0.043 + 0 + 0.023 + 0.027575
  GripperDescription gripper;
  JointVector sleep_pose_rad;   // [0, -1.80, 1.55, 0, 0.8, 0]
  JointVector home_pose_rad;    // zeros
};

// The wx250s description (a process-wide constant).
const ArmDescription& Wx250s();

}  // namespace clasp::robot
