#pragma once
// Forward and inverse kinematics of the WidowX 250S. Frames: B = base_link (on the table
// surface, x forward, z up); F = fingertip frame ee_gripper (x along the approach direction
// out of the gripper, y along the jaw-closing axis, z completing a right-handed frame).

#include <array>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "services/common/robot/wx250s.h"

namespace clasp::robot {

// Poses of each joint's child link frame (waist .. wrist_rotate links) and the fingertip.
struct LinkPoses {
  std::array<Eigen::Isometry3d, kNumArmJoints> X_BL;
  Eigen::Isometry3d X_BF;
};

// Forward kinematics; q in radians (not checked against limits).
LinkPoses ForwardKinematics(const JointVector& q_rad);

// Fingertip pose only.
Eigen::Isometry3d FingertipPose(const JointVector& q_rad);

// INVALID_ARGUMENT for NaN/inf, OUT_OF_RANGE naming the joint and value for limit violations.
absl::Status CheckJointLimits(const JointVector& q_rad);

// Top-down fingertip orientation: approach axis F.x pointing straight down (-z of B) and the
// jaw-closing axis F.y at yaw_rad about +z of B (yaw 0: jaws close along base +y).
Eigen::Matrix3d TopDownRotation(double yaw_rad);

// IK for a fingertip position p_BF with the top-down orientation at yaw_rad. The jaw axis
// is symmetric, so yaw and yaw + pi are the same grasp: the solver picks the one whose
// wrist_rotate is nearer q_seed. Returns a solution within joint limits, or OUT_OF_RANGE
// ("unreachable: ...") when none exists; INVALID_ARGUMENT for non-finite inputs.
absl::StatusOr<JointVector> SolveTopDownIk(const Eigen::Vector3d& p_BF, double yaw_rad,
                                           const JointVector& q_seed_rad);

// General 6-DoF IK for a fingertip pose X_BF, nearest to q_seed within joint limits.
// Position tolerance 1e-4 m, orientation tolerance 1e-3 rad; OUT_OF_RANGE if unreachable.
absl::StatusOr<JointVector> SolveIk(const Eigen::Isometry3d& X_BF, const JointVector& q_seed_rad);

// Geometric Jacobian of the fingertip frame in B: rows 0-2 map joint rates to the linear
// velocity of the fingertip origin (m/s), rows 3-5 to the angular velocity (rad/s).
Eigen::Matrix<double, 6, kNumArmJoints> FingertipJacobian(const JointVector& q_rad);

// Height of the shoulder joint axis above the table (base frame z), metres.
double ShoulderHeight();

}  // namespace clasp::robot
