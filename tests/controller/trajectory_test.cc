#include "services/controller/trajectory.h"

#include <cmath>
#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using robot::JointVector;
using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;

// Distance from p to the segment a-b.
double DistanceToSegment(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                         const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

// Finite-difference velocity and acceleration peaks of goals sampled every dt from q0.
struct Peaks {
  JointVector velocity = JointVector::Zero();
  JointVector acceleration = JointVector::Zero();
};
Peaks MeasurePeaks(const JointVector& q0, const std::vector<JointVector>& goals, double dt) {
  std::vector<JointVector> q{q0};
  q.insert(q.end(), goals.begin(), goals.end());
  q.push_back(goals.back());  // at rest afterwards
  Peaks p;
  for (size_t k = 1; k < q.size(); ++k) {
    p.velocity = p.velocity.cwiseMax(((q[k] - q[k - 1]) / dt).cwiseAbs());
  }
  for (size_t k = 1; k + 1 < q.size(); ++k) {
    p.acceleration =
        p.acceleration.cwiseMax(((q[k + 1] - 2 * q[k] + q[k - 1]) / (dt * dt)).cwiseAbs());
  }
  return p;
}

TEST(UnitTrapezoidTest, TrapezoidAndTriangleShapes) {
  // Cruise: v^2/a = 0.25 < 1.
  UnitTrapezoid trap(0.5, 1.0);
  EXPECT_NEAR(trap.duration_s(), 1.0 / 0.5 + 0.5, 1e-12);
  EXPECT_NEAR(trap.Position(0.0), 0.0, 1e-12);
  EXPECT_NEAR(trap.Position(trap.duration_s()), 1.0, 1e-12);
  EXPECT_NEAR(trap.Velocity(1.0), 0.5, 1e-12);
  EXPECT_NEAR(trap.Acceleration(0.1), 1.0, 1e-12);
  EXPECT_NEAR(trap.Acceleration(trap.duration_s() - 0.1), -1.0, 1e-12);
  // Triangle: v^2/a = 4 >= 1.
  UnitTrapezoid tri(2.0, 1.0);
  EXPECT_NEAR(tri.duration_s(), 2.0, 1e-12);
  EXPECT_NEAR(tri.Position(1.0), 0.5, 1e-12);
  EXPECT_NEAR(tri.Velocity(1.0), 1.0, 1e-12);
  // Continuous position.
  for (double t = 0.0; t < trap.duration_s(); t += 0.01) {
    EXPECT_NEAR(trap.Position(t + 1e-6) - trap.Position(t), trap.Velocity(t) * 1e-6, 1e-9);
  }
}

TEST(JointMoveTest, SynchronisedWithinLimitsAndReachesTheGoal) {
  const JointLimits limits = ArmJointLimits(1.0);
  EXPECT_NEAR(limits.max_velocity_rad_s[0], kPi, 1e-12);
  EXPECT_NEAR(limits.max_acceleration_rad_s2[0], 5.0, 1e-12);
  const JointVector q0 = robot::Wx250s().sleep_pose_rad;
  JointVector q1;
  q1 << 1.2, 0.3, -0.4, 0.5, 1.0, -2.0;
  absl::StatusOr<JointMove> move = JointMove::Create(q0, q1, limits);
  ASSERT_THAT(move, IsOk());
  // The widest joint (shoulder, 2.1 rad) sets the pace: trapezoid at pi rad/s, 5 rad/s^2.
  int widest = 0;
  (q1 - q0).cwiseAbs().maxCoeff(&widest);
  ASSERT_EQ(widest, robot::kShoulder);
  EXPECT_NEAR(move->duration_s(), 2.1 / kPi + kPi / 5.0, 1e-9);
  const double dt = 0.001;
  absl::StatusOr<std::vector<JointVector>> goals = SampleJointMove(*move, absl::Milliseconds(1));
  ASSERT_THAT(goals, IsOk());
  EXPECT_EQ(goals->back(), q1);
  const Peaks peaks = MeasurePeaks(q0, *goals, dt);
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    EXPECT_LE(peaks.velocity[i], limits.max_velocity_rad_s[i] * (1 + 1e-6)) << "joint " << i;
    EXPECT_LE(peaks.acceleration[i], limits.max_acceleration_rad_s2[i] * (1 + 1e-3)) << i;
  }
  // Time-optimal for the limiting joint: it touches both limits.
  EXPECT_GT(peaks.velocity[widest], 0.99 * kPi);
  EXPECT_GT(peaks.acceleration[widest], 0.95 * 5.0);
  // Synchronised: every joint is the same fraction of the way at every instant.
  for (double t : {0.1, 0.4, 0.7}) {
    const JointVector q = move->Position(t);
    const double s = (q[widest] - q0[widest]) / (q1[widest] - q0[widest]);
    for (int i = 0; i < robot::kNumArmJoints; ++i) {
      EXPECT_NEAR((q[i] - q0[i]) / (q1[i] - q0[i]), s, 1e-12);
    }
  }
}

TEST(JointMoveTest, ScaledVelocityAndControlRateSampling) {
  const JointLimits limits = ArmJointLimits(0.5);
  const JointVector q0 = JointVector::Zero();
  JointVector q1 = JointVector::Zero();
  q1[0] = 1.5;
  absl::StatusOr<JointMove> move = JointMove::Create(q0, q1, limits);
  ASSERT_THAT(move, IsOk());
  absl::StatusOr<std::vector<JointVector>> goals = SampleJointMove(*move, absl::Milliseconds(200));
  ASSERT_THAT(goals, IsOk());
  EXPECT_EQ(static_cast<int>(goals->size()),
            static_cast<int>(std::ceil(move->duration_s() / 0.2 - 1e-9)));
  EXPECT_EQ(goals->back(), q1);
  const Peaks peaks = MeasurePeaks(q0, *goals, 0.2);
  EXPECT_LE(peaks.velocity[0], 0.5 * kPi * (1 + 1e-9));
  // Zero-length move: a single goal at the target.
  absl::StatusOr<JointMove> still = JointMove::Create(q1, q1, limits);
  ASSERT_THAT(still, IsOk());
  absl::StatusOr<std::vector<JointVector>> one = SampleJointMove(*still, absl::Milliseconds(200));
  ASSERT_THAT(one, IsOk());
  ASSERT_EQ(one->size(), 1u);
  EXPECT_EQ(one->front(), q1);
}

TEST(JointMoveTest, RejectsBadInput) {
  JointVector bad = JointVector::Zero();
  bad[2] = std::nan("");
  EXPECT_THAT(JointMove::Create(bad, JointVector::Zero(), ArmJointLimits()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("q_start_rad")));
  JointLimits limits = ArmJointLimits();
  limits.max_velocity_rad_s[3] = 0.0;
  EXPECT_THAT(JointMove::Create(JointVector::Zero(), JointVector::Ones(), limits),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_velocity_rad_s[3]")));
  absl::StatusOr<JointMove> move =
      JointMove::Create(JointVector::Zero(), JointVector::Ones(), ArmJointLimits());
  ASSERT_THAT(move, IsOk());
  EXPECT_THAT(SampleJointMove(*move, absl::ZeroDuration()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("control period")));
}

struct LineCase {
  Eigen::Vector3d start;
  Eigen::Vector3d goal;
  double yaw_rad;
  double max_speed_m_s;
};

class CartesianLineTest : public ::testing::TestWithParam<LineCase> {};

TEST_P(CartesianLineTest, StaysOnTheLineWithinLimits) {
  const LineCase c = GetParam();
  const JointLimits limits = ArmJointLimits(1.0);
  CartesianLimits cart;
  cart.max_speed_m_s = c.max_speed_m_s;
  cart.max_acceleration_m_s2 = 2.0;
  absl::StatusOr<JointVector> seed = robot::SolveTopDownIk(c.start, c.yaw_rad, JointVector::Zero());
  ASSERT_THAT(seed, IsOk());
  absl::StatusOr<CartesianLine> line =
      CartesianLine::Create(c.start, c.goal, c.yaw_rad, *seed, limits, cart);
  ASSERT_THAT(line, IsOk());
  const double dt = 0.01;
  absl::StatusOr<std::vector<JointVector>> goals =
      SampleCartesianLine(*line, absl::Milliseconds(10));
  ASSERT_THAT(goals, IsOk());
  ASSERT_GE(goals->size(), 2u);
  // On the line (at the goals and halfway between them in joint space), top-down at the yaw.
  JointVector prev = line->q_start();
  double max_off_line = 0.0;
  for (const JointVector& q : *goals) {
    for (double f : {0.5, 1.0}) {
      const Eigen::Isometry3d X = robot::FingertipPose(prev + f * (q - prev));
      max_off_line = std::max(max_off_line, DistanceToSegment(X.translation(), c.start, c.goal));
      const Eigen::AngleAxisd err(X.linear().transpose() * robot::TopDownRotation(c.yaw_rad));
      // The jaw axis is symmetric: yaw and yaw + pi are the same grasp.
      EXPECT_LT(std::min(std::abs(err.angle()), std::abs(kPi - err.angle())), 1e-3);
    }
    prev = q;
  }
  EXPECT_LT(max_off_line, 1e-3);
  EXPECT_LT((robot::FingertipPose(goals->back()).translation() - c.goal).norm(), 1e-4);
  // Joint and Cartesian limits at 100 Hz.
  const Peaks peaks = MeasurePeaks(line->q_start(), *goals, dt);
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    EXPECT_LE(peaks.velocity[i], limits.max_velocity_rad_s[i]) << "joint " << i;
    EXPECT_LE(peaks.acceleration[i], limits.max_acceleration_rad_s2[i] * 1.02) << "joint " << i;
  }
  Eigen::Vector3d p_prev = c.start;
  for (const JointVector& q : *goals) {
    const Eigen::Vector3d p = robot::FingertipPose(q).translation();
    EXPECT_LE((p - p_prev).norm() / dt, c.max_speed_m_s * 1.01);
    p_prev = p;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Lines, CartesianLineTest,
    ::testing::Values(
        // Top-down descent and lift.
        LineCase{{0.30, 0.10, 0.15}, {0.30, 0.10, 0.03}, 0.4, 0.10},
        LineCase{{0.25, -0.15, 0.02}, {0.25, -0.15, 0.14}, -1.0, 0.10},
        // A long, fast horizontal sweep: the joint limits bind, not the Cartesian speed.
        LineCase{{0.20, -0.25, 0.12}, {0.40, 0.25, 0.12}, 0.0, 2.0}));

TEST(CartesianLineTest, UnreachableLineIsOutOfRange) {
  const JointVector seed = JointVector::Zero();
  EXPECT_THAT(CartesianLine::Create({0.3, 0, 0.1}, {0.9, 0, 0.1}, 0.0, seed, ArmJointLimits(), {}),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("unreachable")));
  EXPECT_THAT(
      CartesianLine::Create({0.3, 0, 0.1}, {0.3, 0, std::nan("")}, 0.0, seed, ArmJointLimits(), {}),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("p_BGoal")));
}

}  // namespace
}  // namespace clasp::controller
