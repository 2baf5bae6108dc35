#include "services/common/robot/kinematics.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/wx250s.h"
#include "tests/status_matchers.h"

namespace clasp::robot {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;

double RotationAngle(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B) {
  return Eigen::AngleAxisd(A.transpose() * B).angle();
}

JointVector RandomJoints(std::mt19937_64& rng) {
  JointVector q;
  for (int i = 0; i < kNumArmJoints; ++i) {
    std::uniform_real_distribution<double> u(Wx250s().joints[i].lower_rad,
                                             Wx250s().joints[i].upper_rad);
    q[i] = u(rng);
  }
  return q;
}

TEST(Wx250sTest, DescriptionMatchesReference) {
  const ArmDescription& arm = Wx250s();
  EXPECT_EQ(arm.joints[kWaist].name, "waist");
  EXPECT_EQ(arm.joints[kWristRotate].name, "wrist_rotate");
  EXPECT_NEAR(arm.joints[kShoulder].lower_rad, -108 * kPi / 180, 1e-12);
  EXPECT_NEAR(arm.joints[kElbow].upper_rad, 92 * kPi / 180, 1e-12);
  EXPECT_NEAR(arm.wrist_to_fingertip_m, 0.093575, 1e-12);
  EXPECT_NEAR(arm.sleep_pose_rad[kShoulder], -1.80, 1e-12);
  EXPECT_TRUE(arm.home_pose_rad.isZero());
  EXPECT_DOUBLE_EQ(arm.gripper.finger_max_m, 0.037);
}

TEST(ForwardKinematicsTest, ZeroPoseFingertip) {
  const Eigen::Isometry3d X_BF = FingertipPose(JointVector::Zero());
  EXPECT_NEAR(X_BF.translation().x(), 0.458325, 1e-9);
  EXPECT_NEAR(X_BF.translation().y(), 0.0, 1e-9);
  EXPECT_NEAR(X_BF.translation().z(), 0.36065, 1e-9);
  EXPECT_TRUE(X_BF.linear().isIdentity(1e-12));
}

TEST(ForwardKinematicsTest, LinkFramesAtZeroAndWaistRotation) {
  LinkPoses poses = ForwardKinematics(JointVector::Zero());
  EXPECT_TRUE(poses.X_BL[kElbow].translation().isApprox(Eigen::Vector3d(0.04975, 0, 0.36065)));
  EXPECT_TRUE(poses.X_BL[kWristRotate].translation().isApprox(
      Eigen::Vector3d(0.04975 + 0.175 + 0.075 + 0.065, 0, 0.36065)));
  JointVector q = JointVector::Zero();
  q[kWaist] = kPi / 2;
  const Eigen::Vector3d p = FingertipPose(q).translation();
  EXPECT_NEAR(p.x(), 0.0, 1e-9);
  EXPECT_NEAR(p.y(), 0.458325, 1e-9);
  // Positive shoulder pitches the arm forward and down.
  q = JointVector::Zero();
  q[kShoulder] = 0.3;
  EXPECT_LT(FingertipPose(q).translation().z(), 0.36065);
}

TEST(ForwardKinematicsTest, JacobianMatchesFiniteDifferences) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const JointVector q = RandomJoints(rng);
    const auto J = FingertipJacobian(q);
    for (int i = 0; i < kNumArmJoints; ++i) {
      JointVector dq = JointVector::Zero();
      dq[i] = 1e-6;
      const Eigen::Vector3d v =
          (FingertipPose(q + dq).translation() - FingertipPose(q - dq).translation()) / 2e-6;
      EXPECT_TRUE(v.isApprox(J.block<3, 1>(0, i), 1e-5) || v.norm() < 1e-9) << i;
    }
  }
}

TEST(JointLimitsTest, RejectsNanAndOutOfRange) {
  JointVector q = JointVector::Zero();
  EXPECT_THAT(CheckJointLimits(q), IsOk());
  q[kElbow] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(CheckJointLimits(q),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("elbow")));
  q[kElbow] = 2.0;
  EXPECT_THAT(CheckJointLimits(q), StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("elbow")));
}

TEST(TopDownIkTest, OrientationIsStraightDown) {
  const Eigen::Matrix3d R = TopDownRotation(0.3);
  EXPECT_TRUE(R.col(0).isApprox(Eigen::Vector3d(0, 0, -1)));
  EXPECT_NEAR(std::atan2(-R(0, 1), R(1, 1)), 0.3, 1e-12);
  EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
}

// Thousands of top-down targets over the table workspace in front of the arm.
TEST(TopDownIkTest, RoundTripOverTableWorkspace) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> radius(0.12, 0.42);
  std::uniform_real_distribution<double> bearing(-kPi / 2, kPi / 2);
  std::uniform_real_distribution<double> height(0.0, 0.15);
  std::uniform_real_distribution<double> yaw(-kPi, kPi);
  int solved = 0;
  constexpr int kTrials = 5000;
  for (int trial = 0; trial < kTrials; ++trial) {
    const double r = radius(rng), b = bearing(rng);
    const Eigen::Vector3d p(r * std::cos(b), r * std::sin(b), height(rng));
    const double psi = yaw(rng);
    const JointVector seed = JointVector::Zero();
    auto q = SolveTopDownIk(p, psi, seed);
    ASSERT_THAT(q, IsOk()) << p.transpose() << " yaw " << psi;
    ++solved;
    EXPECT_THAT(CheckJointLimits(*q), IsOk());
    EXPECT_DOUBLE_EQ((*q)[kForearmRoll], 0.0);
    const Eigen::Isometry3d X_BF = FingertipPose(*q);
    EXPECT_LT((X_BF.translation() - p).norm(), 1e-3);
    // yaw and yaw + pi are the same grasp: compare the jaw axis up to sign.
    const Eigen::Matrix3d R = TopDownRotation(psi);
    EXPECT_GT(X_BF.linear().col(0).dot(R.col(0)), std::cos(0.5 * kPi / 180));
    EXPECT_GT(std::abs(X_BF.linear().col(1).dot(R.col(1))), std::cos(0.5 * kPi / 180));
  }
  EXPECT_EQ(solved, kTrials);
}

TEST(TopDownIkTest, PrefersElbowUpAndSeedNearWristRotate) {
  const Eigen::Vector3d p(0.3, 0.0, 0.05);
  JointVector seed = JointVector::Zero();
  auto q = SolveTopDownIk(p, 0.0, seed);
  ASSERT_THAT(q, IsOk());
  // Elbow up: the elbow joint lies above the shoulder-wrist line.
  const LinkPoses poses = ForwardKinematics(*q);
  const Eigen::Vector3d shoulder = poses.X_BL[kShoulder].translation();
  const Eigen::Vector3d elbow = poses.X_BL[kElbow].translation();
  const Eigen::Vector3d wrist = poses.X_BL[kWristAngle].translation();
  // In the arm plane (waist 0: x radial, z up) the elbow is above the shoulder-wrist line.
  const double t = (elbow.x() - shoulder.x()) / (wrist.x() - shoulder.x());
  EXPECT_GT(elbow.z(), shoulder.z() + t * (wrist.z() - shoulder.z()) + 0.05);
  EXPECT_NEAR((*q)[kWristRotate], 0.0, 1e-9);
  seed[kWristRotate] = 3.0;
  auto q2 = SolveTopDownIk(p, 0.0, seed);
  ASSERT_THAT(q2, IsOk());
  EXPECT_NEAR(std::abs((*q2)[kWristRotate]), kPi, 1e-9);
}

TEST(TopDownIkTest, RejectsUnreachable) {
  const JointVector seed = JointVector::Zero();
  EXPECT_THAT(SolveTopDownIk(Eigen::Vector3d(0.9, 0, 0.05), 0, seed),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("unreachable")));
  EXPECT_THAT(SolveTopDownIk(Eigen::Vector3d(0.3, 0, -0.01), 0, seed),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("below the table")));
  EXPECT_THAT(SolveTopDownIk(Eigen::Vector3d(std::nan(""), 0, 0.05), 0, seed),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("p_BF")));
  EXPECT_THAT(SolveTopDownIk(Eigen::Vector3d(0.3, 0, 0.05), std::nan(""), seed),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("yaw_rad")));
  // Too high above the base for a top-down approach.
  EXPECT_THAT(SolveTopDownIk(Eigen::Vector3d(0.05, 0, 0.5), 0, seed),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("beyond the arm's reach")));
  // On the waist axis the bearing is undefined.
  EXPECT_THAT(SolveTopDownIk(Eigen::Vector3d(0, 0, 0.1), 0, seed),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("waist axis")));
}

// General 6-DoF IK over random configurations (fingertip above the table).
TEST(GeneralIkTest, RoundTripRandomPoses) {
  std::mt19937_64 rng(1234);
  int tested = 0;
  int solved = 0;
  while (tested < 2000) {
    const JointVector q_true = RandomJoints(rng);
    const Eigen::Isometry3d X_BF = FingertipPose(q_true);
    if (X_BF.translation().z() < 0.02) continue;
    ++tested;
    // Half from the home pose, half from a perturbed truth (as a controller would seed).
    JointVector seed = JointVector::Zero();
    if (tested % 2 == 0) seed = q_true + 0.3 * JointVector::Random();
    auto q = SolveIk(X_BF, seed);
    if (!q.ok()) {
      ADD_FAILURE() << q.status() << " q_true " << q_true.transpose();
      continue;
    }
    ++solved;
    EXPECT_THAT(CheckJointLimits(*q), IsOk());
    const Eigen::Isometry3d X = FingertipPose(*q);
    EXPECT_LT((X.translation() - X_BF.translation()).norm(), 1e-3);
    EXPECT_LT(RotationAngle(X.linear(), X_BF.linear()), 0.5 * kPi / 180);
  }
  EXPECT_EQ(solved, tested);
}

TEST(GeneralIkTest, RejectsUnreachable) {
  const JointVector seed = JointVector::Zero();
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(1.0, 0, 0.2);
  EXPECT_THAT(SolveIk(X, seed), StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("unreachable")));
  X.translation() = Eigen::Vector3d(0.3, 0, -0.05);
  EXPECT_THAT(SolveIk(X, seed),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("below the table")));
  X.translation() = Eigen::Vector3d(0.3, std::nan(""), 0.1);
  EXPECT_THAT(SolveIk(X, seed), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("X_BF")));
  X.translation() = Eigen::Vector3d(0.3, 0, 0.1);
  JointVector bad_seed = seed;
  bad_seed[0] = std::numeric_limits<double>::infinity();
  EXPECT_THAT(SolveIk(X, bad_seed),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("q_seed")));
  // Orientation pointing back into the base from the reach limit: no solution.
  X.linear() = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X.translation() = Eigen::Vector3d(0.6, 0, 0.1);
  EXPECT_THAT(SolveIk(X, seed), StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("unreachable")));
}

}  // namespace
}  // namespace clasp::robot
