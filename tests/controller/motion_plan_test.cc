#include "services/controller/motion_plan.h"

#include <cmath>
#include <limits>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "tests/controller/planner_fixtures.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using robot::JointVector;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;

using ::clasp::controller::testing::TestCommand;
using ::clasp::controller::testing::TestConfig;
using ::clasp::controller::testing::TestZones;

std::vector<PhaseKind> Kinds(const std::vector<Phase>& phases) {
  std::vector<PhaseKind> kinds;
  for (const Phase& p : phases) kinds.push_back(p.kind);
  return kinds;
}

double DistanceToSegment(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                         const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

// Angle between a pose's orientation and top-down at yaw (yaw + pi is the same grasp).
double TopDownError(const Eigen::Isometry3d& X_BF, double yaw_rad) {
  const Eigen::AngleAxisd err(X_BF.linear().transpose() * robot::TopDownRotation(yaw_rad));
  return std::min(std::abs(err.angle()), std::abs(kPi - err.angle()));
}

// Sleep from where a guard stop leaves the arm: low over the table, even below the
// envelope's fingertip floor. It rises straight up (unguarded) to sleep_clearance_m, then
// moves to the sleep pose; it never goes lower than it started.
TEST(MotionPlanTest, SleepFromAStopRisesStraightUpFirst) {
  const PlannerConfig config = TestConfig();
  for (double z_m : {0.5 * config.envelope.min_fingertip_height_m, 0.04}) {
    SCOPED_TRACE(z_m);
    absl::StatusOr<JointVector> q_low =
        robot::SolveTopDownIk(Eigen::Vector3d(0.30, 0.05, z_m), 0.4, robot::Wx250s().home_pose_rad);
    ASSERT_THAT(q_low, IsOk());
    absl::StatusOr<MotionPlan> sleep = PlanSleep(*q_low, config);
    ASSERT_THAT(sleep, IsOk());
    ASSERT_EQ(sleep->phases.size(), 2u);
    const Phase& rise = sleep->phases[0];
    EXPECT_EQ(rise.kind, PhaseKind::kSleep);
    EXPECT_FALSE(rise.guarded);
    const Eigen::Vector3d p0 = robot::FingertipPose(*q_low).translation();
    double z_prev = p0.z();
    for (const ArmGoal& g : rise.goals) {
      const Eigen::Vector3d p = robot::FingertipPose(g.position_rad).translation();
      EXPECT_LT((p - p0).head<2>().norm(), 1e-3);
      EXPECT_GE(p.z(), z_prev - 1e-6);
      z_prev = p.z();
    }
    EXPECT_NEAR(z_prev, config.envelope.table_z_m + config.sleep_clearance_m, 1e-3);
    EXPECT_TRUE(sleep->phases[1].guarded);
    EXPECT_EQ(sleep->phases[1].q_end_rad, robot::Wx250s().sleep_pose_rad);
  }
  // From above the clearance: straight to the sleep pose, guarded.
  absl::StatusOr<JointVector> q_high =
      robot::SolveTopDownIk(Eigen::Vector3d(0.30, 0.05, 0.15), 0.4, robot::Wx250s().home_pose_rad);
  ASSERT_THAT(q_high, IsOk());
  absl::StatusOr<MotionPlan> sleep = PlanSleep(*q_high, config);
  ASSERT_THAT(sleep, IsOk());
  ASSERT_EQ(sleep->phases.size(), 1u);
  EXPECT_TRUE(sleep->phases[0].guarded);
}

TEST(MotionPlanTest, GraspAndPlaceHasAllPhasesInOrderAndHitsTheTargets) {
  const PlannerConfig config = TestConfig();
  const GraspPlaceCommand cmd = TestCommand();
  const JointVector q0 = robot::Wx250s().sleep_pose_rad;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, q0, config);
  ASSERT_THAT(plan, IsOk());
  EXPECT_THAT(
      Kinds(plan->phases),
      ElementsAre(PhaseKind::kOpen, PhaseKind::kPreGrasp, PhaseKind::kDescend, PhaseKind::kClose,
                  PhaseKind::kLift, PhaseKind::kTransport, PhaseKind::kPlaceDescend,
                  PhaseKind::kRelease, PhaseKind::kRetreat, PhaseKind::kSleep));
  EXPECT_THAT(Kinds(plan->on_empty_grasp), ElementsAre(PhaseKind::kSleep));
  EXPECT_THAT(CheckPlan(*plan, config.envelope), IsOk());
  const auto& ph = plan->phases;
  auto fingertip = [](const Phase& p) { return robot::FingertipPose(p.q_end_rad); };
  // Hover, grasp, lift, place hover, release, retreat positions.
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  EXPECT_LT((fingertip(ph[1]).translation() - (cmd.p_BG + 0.08 * up)).norm(), 1e-4);
  EXPECT_LT((fingertip(ph[2]).translation() - cmd.p_BG).norm(), 1e-4);
  EXPECT_LT((fingertip(ph[4]).translation() - (cmd.p_BG + 0.10 * up)).norm(), 1e-4);
  const Eigen::Vector3d p_release(0.10, 0.32, cmd.p_BG.z() + 0.01);
  EXPECT_LT((fingertip(ph[5]).translation() - (p_release + 0.08 * up)).norm(), 1e-4);
  EXPECT_LT((fingertip(ph[6]).translation() - p_release).norm(), 1e-4);
  EXPECT_LT((fingertip(ph[8]).translation() - (p_release + 0.08 * up)).norm(), 1e-4);
  EXPECT_LT((ph[9].q_end_rad - robot::Wx250s().sleep_pose_rad).norm(), 1e-12);
  for (int i : {1, 2, 4, 5, 6, 8}) EXPECT_LT(TopDownError(fingertip(ph[i]), cmd.yaw_rad), 1e-3);
  // Gripper commands: open until CLOSE, squeeze until RELEASE, open after.
  EXPECT_EQ(ph[0].gripper.mode, GripperCommand::Mode::kOpen);
  EXPECT_EQ(ph[2].goals.back().gripper.mode, GripperCommand::Mode::kOpen);
  EXPECT_EQ(ph[3].gripper.mode, GripperCommand::Mode::kClose);
  EXPECT_EQ(ph[5].goals.front().gripper.mode, GripperCommand::Mode::kClose);
  EXPECT_EQ(ph[7].gripper.mode, GripperCommand::Mode::kOpen);
  EXPECT_TRUE(ph[3].is_gripper_phase());
  // At 5 Hz the whole motion fits the paper's 120-step budget.
  EXPECT_LT(plan->num_goals(), 120);
  EXPECT_GT(plan->num_goals(), 20);
}

TEST(MotionPlanTest, SampledFastPlanNeverExceedsVelocityOrAccelerationLimits) {
  // 100 Hz sampling resolves the profiles; second differences approximate accelerations.
  const PlannerConfig config = TestConfig(absl::Milliseconds(10));
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  const JointLimits limits = EnvelopeJointLimits(config.envelope);
  const double dt = 0.01;
  for (const Phase& phase : plan->phases) {
    if (phase.is_gripper_phase()) continue;
    std::vector<JointVector> q{phase.q_start_rad};
    for (const ArmGoal& g : phase.goals) q.push_back(g.position_rad);
    q.push_back(phase.q_end_rad);
    JointVector vmax = JointVector::Zero();
    JointVector amax = JointVector::Zero();
    for (size_t k = 1; k < q.size(); ++k) vmax = vmax.cwiseMax(((q[k] - q[k - 1]) / dt).cwiseAbs());
    for (size_t k = 1; k + 1 < q.size(); ++k) {
      amax = amax.cwiseMax(((q[k + 1] - 2 * q[k] + q[k - 1]) / (dt * dt)).cwiseAbs());
    }
    for (int i = 0; i < robot::kNumArmJoints; ++i) {
      EXPECT_LE(vmax[i], limits.max_velocity_rad_s[i] * (1 + 1e-6))
          << PhaseName(phase.kind) << " joint " << i;
      EXPECT_LE(amax[i], limits.max_acceleration_rad_s2[i] * 1.02)
          << PhaseName(phase.kind) << " joint " << i;
    }
    // Every phase ends exactly at its last goal.
    EXPECT_EQ(phase.goals.back().position_rad, phase.q_end_rad);
  }
}

TEST(MotionPlanTest, DescentAndLiftStayOnTheirLinesWithinOneMillimetre) {
  const PlannerConfig config = TestConfig(absl::Milliseconds(50));
  const GraspPlaceCommand cmd = TestCommand();
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  for (int i : {2, 4, 6, 8}) {
    const Phase& phase = plan->phases[i];
    const Eigen::Vector3d a = robot::FingertipPose(phase.q_start_rad).translation();
    const Eigen::Vector3d b = robot::FingertipPose(phase.q_end_rad).translation();
    EXPECT_NEAR(std::abs(b.z() - a.z()), (b - a).norm(), 1e-9) << "vertical";
    JointVector prev = phase.q_start_rad;
    for (const ArmGoal& g : phase.goals) {
      for (double f : {0.5, 1.0}) {
        const Eigen::Vector3d p =
            robot::FingertipPose(prev + f * (g.position_rad - prev)).translation();
        EXPECT_LT(DistanceToSegment(p, a, b), 1e-3) << PhaseName(phase.kind);
      }
      prev = g.position_rad;
    }
  }
}

TEST(MotionPlanTest, TransportKeepsTheLoadAboveTheHoverHeights) {
  const PlannerConfig config = TestConfig(absl::Milliseconds(20));
  for (const char* zone : {"toys", "blocks", "tools"}) {
    GraspPlaceCommand cmd = TestCommand();
    cmd.zone = zone;
    absl::StatusOr<MotionPlan> plan =
        PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
    ASSERT_THAT(plan, IsOk());
    const Phase& transport = plan->phases[5];
    ASSERT_EQ(transport.kind, PhaseKind::kTransport);
    const double z0 = robot::FingertipPose(transport.q_start_rad).translation().z();
    const double z1 = robot::FingertipPose(transport.q_end_rad).translation().z();
    double z_min = std::min(z0, z1);
    for (const ArmGoal& g : transport.goals) {
      z_min = std::min(z_min, robot::FingertipPose(g.position_rad).translation().z());
    }
    EXPECT_GT(z_min, std::min(z0, z1) - 0.02) << zone;
  }
}

TEST(MotionPlanTest, PlacePointAndYawOverrides) {
  const PlannerConfig config = TestConfig();
  GraspPlaceCommand cmd = TestCommand();
  cmd.zone = "tools";
  cmd.p_BPlace_xy = Eigen::Vector2d(0.30, 0.28);
  cmd.place_yaw_rad = -0.3;
  cmd.end_at_sleep = false;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  ASSERT_EQ(plan->phases.size(), 9u);
  EXPECT_TRUE(plan->on_empty_grasp.empty());
  const Eigen::Isometry3d X = robot::FingertipPose(plan->phases[6].q_end_rad);
  EXPECT_LT((X.translation() - Eigen::Vector3d(0.30, 0.28, 0.04)).norm(), 1e-4);
  EXPECT_LT(TopDownError(X, -0.3), 1e-3);
}

// Where a point rigidly held by the fingers at the end of CLOSE is at the end of RELEASE's
// preceding descent (the release pose), x, y in B.
Eigen::Vector2d CarriedPoint(const MotionPlan& plan, const Eigen::Vector2d& p_B_xy) {
  const Phase* close = nullptr;
  const Phase* release = nullptr;
  for (const Phase& p : plan.phases) {
    if (p.kind == PhaseKind::kClose) close = &p;
    if (p.kind == PhaseKind::kRelease) release = &p;
  }
  const Eigen::Isometry3d X_BFgrasp = robot::FingertipPose(close->q_end_rad);
  const Eigen::Isometry3d X_BFrelease = robot::FingertipPose(release->q_end_rad);
  const Eigen::Vector3d p_B(p_B_xy.x(), p_B_xy.y(), X_BFgrasp.translation().z());
  return (X_BFrelease * X_BFgrasp.inverse() * p_B).head<2>();
}

// The direction of an axis carried by the fingers from CLOSE to RELEASE, radians.
double CarriedAxis(const MotionPlan& plan, double axis_rad) {
  const Eigen::Vector2d a(std::cos(axis_rad), std::sin(axis_rad));
  const Eigen::Vector2d d = CarriedPoint(plan, a) - CarriedPoint(plan, Eigen::Vector2d::Zero());
  return std::atan2(d.y(), d.x());
}

double FoldHalfTurn(double a) { return std::remainder(a, kPi); }

bool InZone(const Zone& z, const Eigen::Vector2d& p) {
  const Eigen::Vector2d local = Eigen::Rotation2Dd(-z.yaw_rad) * (p - z.center_B);
  return std::abs(local.x()) <= 0.5 * z.size_m.x() + 1e-9 &&
         std::abs(local.y()) <= 0.5 * z.size_m.y() + 1e-9;
}

// With the object's footprint the object's centre, not the grasp point, lands on the zone
// centre, for many grasp poses (some need the wrist held against the IK's nearer half-turn),
// and a long object is turned onto the (rotated) zone's long axis.
TEST(MotionPlanTest, ObjectCentreLandsOnTheZoneCentreWithItsAxisAlongTheZone) {
  const PlannerConfig config = TestConfig();
  const Zone tools = FindZone(config.zones, "tools").value();  // 0.10 x 0.16 at yaw 0.5
  const double zone_long_axis = tools.yaw_rad + kPi / 2;
  int cases = 0;
  for (double grasp_y : {-0.15, 0.0, 0.15}) {
    for (double yaw : {-1.4, -0.7, 0.0, 0.7, 1.4}) {
      for (double axis : {0.3, -1.2}) {
        SCOPED_TRACE(absl::StrCat("grasp y ", grasp_y, " yaw ", yaw, " axis ", axis));
        GraspPlaceCommand cmd = TestCommand();
        cmd.p_BG.y() = grasp_y;
        cmd.yaw_rad = yaw;
        cmd.zone = "tools";
        BaseFootprint object;
        // The centre 5 cm along the object's axis from the grasp (a handle grasp).
        object.axis_angle_rad = axis;
        object.p_BCenter_xy =
            cmd.p_BG.head<2>() + 0.05 * Eigen::Vector2d(std::cos(axis), std::sin(axis));
        object.length_m = 0.15;
        object.width_m = 0.04;
        cmd.object = object;
        absl::StatusOr<MotionPlan> plan =
            PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
        ASSERT_THAT(plan, IsOk());
        const Placement& place = plan->placement;
        EXPECT_TRUE(place.object_centred);
        ASSERT_TRUE(place.p_BObject_xy.has_value());
        EXPECT_LT((*place.p_BObject_xy - tools.center_B).norm(), 1e-9);
        // Independently of the planner's bookkeeping: carry the centre with the fingertip.
        EXPECT_LT((CarriedPoint(*plan, object.p_BCenter_xy) - tools.center_B).norm(), 1e-3);
        EXPECT_LT(std::abs(FoldHalfTurn(CarriedAxis(*plan, axis) - zone_long_axis)), 1e-3);
        EXPECT_NEAR(place.overhang_m, 0.0, 1e-9);
        EXPECT_TRUE(InZone(tools, place.p_BRelease.head<2>()));
        EXPECT_LT((robot::FingertipPose(plan->phases[6].q_end_rad).translation() - place.p_BRelease)
                      .norm(),
                  1e-4);
        ++cases;
      }
    }
  }
  EXPECT_EQ(cases, 30);
}

TEST(MotionPlanTest, ObjectOfUnknownLengthIsCentredButNotTurned) {
  const PlannerConfig config = TestConfig();
  const Zone toys = FindZone(config.zones, "toys").value();
  GraspPlaceCommand cmd = TestCommand();  // toys
  BaseFootprint object;
  object.p_BCenter_xy = cmd.p_BG.head<2>() + Eigen::Vector2d(0.02, -0.03);
  object.axis_angle_rad = 1.0;
  cmd.object = object;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  EXPECT_TRUE(plan->placement.object_centred);
  EXPECT_LT((CarriedPoint(*plan, object.p_BCenter_xy) - toys.center_B).norm(), 1e-3);
  // Turned by 0 or a half-turn (the wrist's choice), i.e. the axis is unchanged.
  EXPECT_LT(std::abs(FoldHalfTurn(plan->placement.turn_rad)), 1e-6);
  EXPECT_LT(std::abs(FoldHalfTurn(CarriedAxis(*plan, 1.0) - 1.0)), 1e-3);

  // An explicit place yaw fixes the turn (mod a half-turn); the centre is still placed.
  cmd.place_yaw_rad = cmd.yaw_rad + 0.4;
  plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  EXPECT_LT(std::abs(FoldHalfTurn(plan->placement.turn_rad - 0.4)), 1e-6);
  EXPECT_LT((CarriedPoint(*plan, object.p_BCenter_xy) - toys.center_B).norm(), 1e-3);
}

TEST(MotionPlanTest, ObjectCentreTooFarFromTheGraspFallsBackToTheGraspPoint) {
  const PlannerConfig config = TestConfig();
  const Zone toys = FindZone(config.zones, "toys").value();  // 0.12 x 0.12
  GraspPlaceCommand cmd = TestCommand();
  BaseFootprint object;
  // 0.2 m away: the fingertip would leave the zone for every turn.
  object.p_BCenter_xy = cmd.p_BG.head<2>() + Eigen::Vector2d(0.2, 0.0);
  cmd.object = object;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  EXPECT_FALSE(plan->placement.object_centred);
  EXPECT_LT((plan->placement.p_BRelease.head<2>() - toys.center_B).norm(), 1e-9);
  ASSERT_TRUE(plan->placement.p_BObject_xy.has_value());
  EXPECT_GT((*plan->placement.p_BObject_xy - toys.center_B).norm(), 0.19);

  // Without an object nothing changes: the grasp point goes to the zone centre.
  GraspPlaceCommand plain = TestCommand();
  plan = PlanGraspAndPlace(plain, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  EXPECT_FALSE(plan->placement.object_centred);
  EXPECT_FALSE(plan->placement.p_BObject_xy.has_value());
  EXPECT_LT((plan->placement.p_BRelease.head<2>() - toys.center_B).norm(), 1e-9);
}

TEST(MotionPlanTest, RefusesBadObjectFootprints) {
  const PlannerConfig config = TestConfig();
  const JointVector q0 = robot::Wx250s().sleep_pose_rad;
  GraspPlaceCommand cmd = TestCommand();
  cmd.object = BaseFootprint{};
  cmd.object->p_BCenter_xy.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(PlanGraspAndPlace(cmd, q0, config),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("object.p_BCenter_xy")));
  cmd.object = BaseFootprint{};
  cmd.object->axis_angle_rad = std::numeric_limits<double>::infinity();
  EXPECT_THAT(PlanGraspAndPlace(cmd, q0, config),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("object.axis_angle_rad")));
  cmd.object = BaseFootprint{};
  cmd.object->length_m = -0.1;
  EXPECT_THAT(PlanGraspAndPlace(cmd, q0, config),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("object.length_m")));
}

TEST(MotionPlanTest, RefusesBadCommandsByCodeAndReason) {
  const PlannerConfig config = TestConfig();
  const JointVector q0 = robot::Wx250s().sleep_pose_rad;
  auto plan_with = [&](auto mutate) {
    GraspPlaceCommand cmd = TestCommand();
    mutate(cmd);
    return PlanGraspAndPlace(cmd, q0, config);
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.p_BG.y() = nan; }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("p_BG")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.yaw_rad = INFINITY; }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("yaw_rad")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.width_m = nan; }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width_m")));
  // Jaw travel: each finger 0.015-0.037 m from the centre, the cell's pads 8 mm in from the
  // finger frames, 2 mm clearance.
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.width_m = 0.055; }),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("width_m 0.0550")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.width_m = 0.013; }),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("jaws' travel [0.0140, 0.0540]")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.width_m = 0.054; }), IsOk());
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.zone = "kitchen"; }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("unknown zone \"kitchen\"")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.p_BPlace_xy = Eigen::Vector2d(0.3, 0.3); }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("outside zone \"toys\"")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.velocity_scale = 1.5; }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("velocity_scale")));
  // The envelope: too low (the cell's 3 mm fingertip floor), outside the box.
  EXPECT_THAT(
      plan_with([&](GraspPlaceCommand& c) { c.p_BG.z() = 0.002; }),
      StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("below the minimum 0.0030 m")));
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) { c.p_BG.x() = 0.75; }),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("workspace box")));
  // Inside the box but out of reach for a top-down grasp.
  EXPECT_THAT(plan_with([&](GraspPlaceCommand& c) {
                c.p_BG = {0.65, 0.0, 0.02};
              }),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("unreachable")));
  // A non-finite start.
  JointVector bad = q0;
  bad[1] = nan;
  EXPECT_THAT(PlanGraspAndPlace(TestCommand(), bad, config),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("q_start_rad")));
}

TEST(MotionPlanTest, FingerPadsShiftTheAcceptedWidths) {
  PlannerConfig config = TestConfig();
  config.finger_pad_thickness_m = 0.005;  // gap 0.020-0.060 m with the 2 mm clearance
  GraspPlaceCommand cmd = TestCommand();
  cmd.width_m = 0.022;
  EXPECT_THAT(ValidateGraspPlaceCommand(cmd, config), IsOk());
  cmd.width_m = 0.019;
  EXPECT_THAT(ValidateGraspPlaceCommand(cmd, config),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("[0.0200, 0.0600]")));
  config.finger_pad_thickness_m = 0.02;
  EXPECT_THAT(PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("finger_pad_thickness_m")));
}

TEST(MotionPlanTest, MoveToAndSleepPlans) {
  const PlannerConfig config = TestConfig();
  const JointVector q0 = robot::Wx250s().sleep_pose_rad;
  JointVector q1;
  q1 << 0.5, -0.2, 0.3, 0.0, 0.8, 0.1;
  absl::StatusOr<MotionPlan> move = PlanMoveToJoints(q1, q0, config);
  ASSERT_THAT(move, IsOk());
  ASSERT_EQ(move->phases.size(), 1u);
  EXPECT_EQ(move->phases[0].kind, PhaseKind::kMove);
  EXPECT_EQ(move->phases[0].q_end_rad, q1);
  // Half speed takes longer.
  absl::StatusOr<MotionPlan> slow = PlanMoveToJoints(q1, q0, config, {}, 0.5);
  ASSERT_THAT(slow, IsOk());
  EXPECT_GT(slow->num_goals(), move->num_goals());

  Eigen::Isometry3d X_BF = Eigen::Isometry3d::Identity();
  X_BF.linear() = robot::TopDownRotation(0.2);
  X_BF.translation() = Eigen::Vector3d(0.3, 0.1, 0.12);
  absl::StatusOr<MotionPlan> pose = PlanMoveToPose(X_BF, q0, config);
  ASSERT_THAT(pose, IsOk());
  const Eigen::Isometry3d X_end = robot::FingertipPose(pose->phases.back().q_end_rad);
  EXPECT_LT((X_end.translation() - X_BF.translation()).norm(), 1e-3);

  absl::StatusOr<MotionPlan> sleep = PlanSleep(q1, config);
  ASSERT_THAT(sleep, IsOk());
  EXPECT_EQ(sleep->phases.back().kind, PhaseKind::kSleep);
  EXPECT_EQ(sleep->phases.back().q_end_rad, robot::Wx250s().sleep_pose_rad);

  // Refusals: a joint goal beyond the limits, a pose under the table clearance.
  JointVector beyond = q1;
  beyond[robot::kElbow] = 2.0;  // elbow upper limit 92 deg
  EXPECT_THAT(PlanMoveToJoints(beyond, q0, config),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("joint elbow")));
  X_BF.translation().z() = 0.0;
  EXPECT_THAT(PlanMoveToPose(X_BF, q0, config),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("below the minimum")));
  // A joint goal that drives the fingertip into the table.
  JointVector down = JointVector::Zero();
  down[robot::kShoulder] = 1.3;
  down[robot::kWristAngle] = 0.5;
  EXPECT_THAT(PlanMoveToJoints(down, q0, config),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("above the table")));
}

TEST(SafetyEnvelopeTest, ChecksConfigurationsAndGoalSequences) {
  const SafetyEnvelope envelope;
  EXPECT_THAT(ValidateEnvelope(envelope), IsOk());
  EXPECT_THAT(CheckConfiguration(envelope, robot::Wx250s().sleep_pose_rad), IsOk());
  EXPECT_THAT(CheckConfiguration(envelope, robot::Wx250s().home_pose_rad), IsOk());
  // Velocity: a 0.5 rad jump in one 0.2 s cycle is 2.5 rad/s > pi/2 rad/s.
  JointVector q0 = robot::Wx250s().sleep_pose_rad;
  JointVector q1 = q0;
  q1[0] += 0.5;
  EXPECT_THAT(CheckGoalSequence(envelope, q0, {q1}, absl::Milliseconds(200), "test"),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("joint waist would move")));
  EXPECT_THAT(CheckGoalSequence(envelope, q0, {q1}, absl::Milliseconds(400), "test"), IsOk());
  JointVector nan = q0;
  nan[3] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(CheckConfiguration(envelope, nan),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not finite")));
  SafetyEnvelope bad;
  bad.velocity_scale = 0.0;
  EXPECT_THAT(ValidateEnvelope(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("velocity_scale")));
}

}  // namespace
}  // namespace clasp::controller
