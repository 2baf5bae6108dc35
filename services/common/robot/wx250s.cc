#include "services/common/robot/wx250s.h"

#include <numbers>

namespace clasp::robot {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
// Arm joints accelerate at up to about 5 rad/s^2 (MoveIt config, widowx250s.md).
constexpr double kMaxAccel = 5.0;

ArmDescription MakeWx250s() {
  ArmDescription d;
  // Interbotix wx250s.urdf.xacro: parent -> child origins, axes, limits; velocity pi rad/s.
  d.joints = {{
      {"waist", Eigen::Vector3d::UnitZ(), Eigen::Vector3d(0, 0, 0.072), -kPi, kPi, kPi, kMaxAccel},
      {"shoulder", Eigen::Vector3d::UnitY(), Eigen::Vector3d(0, 0, 0.03865), -108 * kDeg,
       114 * kDeg, kPi, kMaxAccel},
      {"elbow", Eigen::Vector3d::UnitY(), Eigen::Vector3d(0.04975, 0, 0.25), -123 * kDeg, 92 * kDeg,
       kPi, kMaxAccel},
      {"forearm_roll", Eigen::Vector3d::UnitX(), Eigen::Vector3d(0.175, 0, 0), -kPi, kPi, kPi,
       kMaxAccel},
      {"wrist_angle", Eigen::Vector3d::UnitY(), Eigen::Vector3d(0.075, 0, 0), -100 * kDeg,
       123 * kDeg, kPi, kMaxAccel},
      {"wrist_rotate", Eigen::Vector3d::UnitX(), Eigen::Vector3d(0.065, 0, 0), -kPi, kPi, kPi,
       kMaxAccel},
  }};
  // ee_arm 0.043, gripper_bar 0, ee_bar 0.023, ee_gripper 0.027575 (all along x).
  d.wrist_to_fingertip_m = 0.043 + 0.0 + 0.023 + 0.027575;
  d.sleep_pose_rad << 0, -1.80, 1.55, 0, 0.8, 0;
  d.home_pose_rad = JointVector::Zero();
  return d;
}

}  // namespace

const ArmDescription& Wx250s() {
  static const ArmDescription* const kDescription = new ArmDescription(MakeWx250s());
  return *kDescription;
}

}  // namespace clasp::robot
