// Issue 12's bars at the World level: scenes that would blow up are refused, a diverged world
// says so on every call, generated layouts always fit, scoring is bounded wherever an object
// is, released is told from dropped, and the servo-limited arm feels what it touches.
#include <chrono>
#include <cmath>
#include <cstdio>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "services/simulator/world.h"
#include "tests/simulator/grasp_script.h"
#include "tests/status_matchers.h"

namespace clasp::sim {
namespace {

using ::clasp::sim::testing::ScriptedPick;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

ArmGoal Goal(const robot::JointVector& q, bool guarded = false) {
  ArmGoal cmd;
  cmd.position_rad = q;
  cmd.gripper = {GripperCommand::Mode::kOpen, 1.0};
  cmd.stop_on_contact = guarded;
  return cmd;
}

// The scene of the issue: the scissors overlap the robot's base.
TEST(ResetValidationTest, ObjectInsideTheRobotIsRefusedNamingIt) {
  World world;
  ResetRequest req;
  req.objects = {{"scissors", 0.1152, -0.0524, 0.0},
                 {"banana", 0.3005, -0.0524, 0.0663},
                 {"semi_cylinder", 0.4287, -0.0524, 0.0},
                 {"triangular", 0.3005, -0.1201, 0.0}};
  EXPECT_THAT(world.Reset(req), StatusIs(absl::StatusCode::kInvalidArgument,
                                         AllOf(HasSubstr("objects[0]"), HasSubstr("robot"))));
  // Nothing was built: the world still has no scene.
  EXPECT_THAT(world.GetGroundTruth(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("no scene")));
  // The same objects clear of the base are fine.
  req.objects[0] = {"scissors", 0.22, 0.16, 0.0};
  ASSERT_THAT(world.Reset(req), IsOk());
}

// 480 single-object scenes near the robot (the sweep): each is refused or settles
// in place; none is flung.
TEST(ResetValidationTest, ObjectsNearTheRobotAreRefusedOrStayPut) {
  int refused = 0, built = 0;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    const std::string name(ObjectClassName(static_cast<ObjectClass>(c)));
    for (double x : {0.06, 0.09, 0.12, 0.15, 0.17}) {
      for (double y : {0.0, 0.05, -0.08}) {
        for (double yaw : {0.0, 0.8}) {
          World world;
          ResetRequest req;
          req.objects = {{name, x, y, yaw}};
          const auto states = world.Reset(req);
          if (!states.ok()) {
            EXPECT_THAT(states,
                        StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("objects[0]")));
            ++refused;
            continue;
          }
          ++built;
          const Eigen::Vector3d p = states->at(0).X_BO.translation();
          EXPECT_LT(std::hypot(p.x() - x, p.y() - y), 0.02) << name << " at " << x << ", " << y;
          EXPECT_FALSE(states->at(0).off_table) << name;
        }
      }
    }
  }
  std::printf("near the robot: %d refused, %d built and at rest\n", refused, built);
  EXPECT_GT(refused, 0);
  EXPECT_GT(built, 0);
}

TEST(DivergenceTest, ADivergedWorldFailsEveryCallUntilReset) {
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.30, 0.10, 0.0}, {"ball", 0.30, -0.10, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  // Teleport the ball far beyond the table: the next physics step finds it.
  ASSERT_THAT(world.SetObjectPose(2, Eigen::Isometry3d(Eigen::Translation3d(50.0, 112.0, 0.1))),
              IsOk());
  const ArmGoal hold = Goal(robot::Wx250s().sleep_pose_rad);
  const auto step = world.StepControl(hold);
  ASSERT_THAT(step, StatusIs(absl::StatusCode::kFailedPrecondition,
                             AllOf(HasSubstr("control step 1"), HasSubstr("ball (object 2)"))));
  EXPECT_THAT(world.StepControl(hold),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("ball (object 2)")));
  EXPECT_THAT(world.GetGroundTruth(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("diverged")));
  EXPECT_THAT(world.ScorePlacement(2),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("diverged")));
  EXPECT_THAT(world.ScoreAllPlacements(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("diverged")));
  EXPECT_THAT(world.SetObjectPose(1, Eigen::Isometry3d::Identity()),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("diverged")));
  // Reset builds a new world.
  ASSERT_THAT(world.Reset(req), IsOk());
  EXPECT_THAT(world.StepControl(hold), IsOk());
  EXPECT_TRUE(world.diverged().empty());
}

// A ball that has rolled off the table rolls on along the floor, beyond the box the
// divergence check keeps above the table: that is physics, not a blow-up (the soak bench
// found sessions failing "the world diverged" for a ball 1.6 m away on the floor).
TEST(DivergenceTest, ABallRollingAwayOnTheFloorIsNotDivergence) {
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.30, 0.10, 0.0}, {"ball", 0.30, -0.10, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  // Just above the floor, 3 m beyond the table's edge (the box reaches 1 m past it).
  const double y_m = DefaultTableLayout().table_min.y() - 3.0;
  ASSERT_THAT(world.SetObjectPose(2, Eigen::Isometry3d(Eigen::Translation3d(0.3, y_m, -0.70))),
              IsOk());
  const ArmGoal hold = Goal(robot::Wx250s().sleep_pose_rad);
  for (int i = 0; i < 50; ++i) ASSERT_THAT(world.StepControl(hold), IsOk()) << "step " << i;
  EXPECT_TRUE(world.diverged().empty()) << world.diverged();
  const auto truth = world.GetGroundTruth();
  ASSERT_THAT(truth, IsOk());
  EXPECT_TRUE(truth->objects[1].off_table);
  // Above the table's top, the same place is still outside the box: diverged.
  ASSERT_THAT(world.SetObjectPose(2, Eigen::Isometry3d(Eigen::Translation3d(0.3, y_m, 0.10))),
              IsOk());
  EXPECT_THAT(world.StepControl(hold),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("ball (object 2)")));
}

TEST(ScoringTest, FarAwayObjectsScoreAsRemovedAndOffTableQuickly) {
  World world;
  ResetRequest req;
  req.objects = {{"teddy", 0.30, 0.10, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  // Far away on the floor's plane (not yet stepped, so not diverged) and far above.
  for (const Eigen::Vector3d& p :
       {Eigen::Vector3d(50.0, 112.0, -0.75), Eigen::Vector3d(0.3, 0.1, 5.0),
        Eigen::Vector3d(-0.5, 0.0, 0.2)}) {
    ASSERT_THAT(world.SetObjectPose(1, Eigen::Isometry3d(Eigen::Translation3d(p))), IsOk());
    const auto t0 = std::chrono::steady_clock::now();
    const auto score = world.ScorePlacement(1);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_THAT(score, IsOk());
    EXPECT_TRUE(score->removed) << p.transpose();
    EXPECT_FALSE(score->placed_in_correct_zone);
    EXPECT_EQ(score->correct_zone_iou, 0.0);
    EXPECT_LT(ms, 50.0);
    EXPECT_TRUE(world.GetGroundTruth()->objects[0].off_table) << p.transpose();
  }
}

// The generator's failure rate: 1,000 seeds at 10 objects and 1,000 at a random count.
TEST(LayoutTest, RandomScenesOfUpToTenObjectsAlwaysFit) {
  int failures = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int num_objects : {10, 0}) {
    for (std::uint64_t seed = 1; seed <= 1000; ++seed) {
      ResetRequest req;
      req.seed = seed;
      req.num_objects = num_objects;
      const auto layout = GenerateLayout(req);
      if (!layout.ok()) {
        ++failures;
        ADD_FAILURE() << "seed " << seed << " num_objects " << num_objects << ": "
                      << layout.status();
      }
    }
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("2000 layouts: %d failed, %.1f ms per layout\n", failures, 1000.0 * s / 2000);
  EXPECT_EQ(failures, 0);
}

TEST(LayoutTest, CrowdedGeneratedScenesResetAndRest) {
  for (std::uint64_t seed : {2, 3, 4, 11, 12}) {
    World world;
    ResetRequest req;
    req.seed = seed;
    req.num_objects = 10;
    const auto states = world.Reset(req);
    ASSERT_THAT(states, IsOk()) << "seed " << seed;
    ASSERT_EQ(states->size(), 10u);
    for (const ObjectState& o : *states) EXPECT_FALSE(o.off_table) << o.class_name;
  }
}

TEST(GroundTruthTest, PlacedObjectsAreReleasedAndLostOnesDropped) {
  const ObjectModel& m = CatalogModel(ObjectClass::kCuboid);
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.30, 0.0, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  auto out = ScriptedPick(world, 1, m.grasp.p_OF, m.grasp.jaw_yaw_O_rad);
  ASSERT_THAT(out, IsOk());
  ASSERT_TRUE(out->held_after_transport);
  // The held cuboid loads the wrist: effort is felt.
  EXPECT_GT(world.GetGroundTruth()->joints.effort_n_m.cwiseAbs().maxCoeff(), 0.05);
  // Open: the object falls out on purpose.
  const robot::JointVector q = world.GetGroundTruth()->joints.position_rad;
  for (int k = 0; k < 10; ++k) ASSERT_THAT(world.StepControl(Goal(q)), IsOk());
  ObjectState o = world.GetGroundTruth()->objects[0];
  EXPECT_TRUE(o.released);
  EXPECT_FALSE(o.dropped);

  // Pick again and pull the object out of the closed jaws: lost while held.
  ASSERT_THAT(world.Reset(req), IsOk());
  ASSERT_THAT(ScriptedPick(world, 1, m.grasp.p_OF, m.grasp.jaw_yaw_O_rad), IsOk());
  const ObjectState held = world.GetGroundTruth()->objects[0];
  ASSERT_TRUE(held.held);
  ASSERT_THAT(world.SetObjectPose(1, Eigen::Isometry3d(Eigen::Translation3d(0.45, 0.2, 0.0))),
              IsOk());
  ArmGoal keep = Goal(world.GetGroundTruth()->joints.position_rad);
  keep.gripper = {GripperCommand::Mode::kClose, 1.0};
  for (int k = 0; k < 3; ++k) ASSERT_THAT(world.StepControl(keep), IsOk());
  o = world.GetGroundTruth()->objects[0];
  EXPECT_TRUE(o.dropped);
  EXPECT_FALSE(o.released);
}

// A horizontal gripper low over the table, swept by the waist through a standing cylinder.
struct SweepResult {
  double displacement_m = 0.0;
  bool contact_stop = false;
  std::string contact;
};

SweepResult SweepThroughCylinder(WorldOptions options, bool guarded) {
  World world(options);
  ResetRequest req;
  req.objects = {{"cylinder", 0.30 * std::cos(0.3), 0.30 * std::sin(0.3), 0.0}};
  EXPECT_THAT(world.Reset(req), IsOk());
  const Eigen::Vector3d p0 = world.GetGroundTruth()->objects[0].X_BO.translation();
  // Gripper pointing forward (approach +x), 3.5 cm above the table, waist turned away.
  Eigen::Isometry3d X_BF = Eigen::Isometry3d::Identity();
  X_BF.translation() = Eigen::Vector3d(0.42, 0.0, 0.035);
  auto q_low = robot::SolveIk(X_BF, robot::Wx250s().home_pose_rad);
  EXPECT_THAT(q_low, IsOk());
  robot::JointVector q = robot::Wx250s().sleep_pose_rad;
  robot::JointVector target = *q_low;
  target[robot::kWaist] = -0.3;
  for (int k = 1; k <= 20; ++k) {
    EXPECT_THAT(world.StepControl(Goal(q + (target - q) * std::min(1.0, k / 15.0))), IsOk());
  }
  q = target;
  SweepResult out;
  for (int k = 0; k < 12 && !out.contact_stop; ++k) {
    q[robot::kWaist] = std::min(0.9, q[robot::kWaist] + 0.1);  // 0.5 rad/s
    auto r = world.StepControl(Goal(q, guarded));
    EXPECT_THAT(r, IsOk());
    out.contact_stop = r->joints.contact_stop;
    for (const ArmContact& c : r->joints.contacts) {
      out.contact += absl::StrCat(std::string(ArmLinkName(c.link)), "-", c.other_object_id, " ");
    }
  }
  // Let the object come to rest where it is.
  for (int k = 0; k < 5; ++k) {
    EXPECT_THAT(world.StepControl(Goal(world.GetGroundTruth()->joints.position_rad)), IsOk());
  }
  const Eigen::Vector3d p1 = world.GetGroundTruth()->objects[0].X_BO.translation();
  out.displacement_m = (p1 - p0).head<2>().norm();
  return out;
}

TEST(ServoArmTest, AGuardedSweepStopsAtTheFirstTouchInsteadOfPushing) {
  const SweepResult guarded = SweepThroughCylinder({}, /*guarded=*/true);
  const SweepResult unguarded = SweepThroughCylinder({}, /*guarded=*/false);
  const SweepResult unlimited = SweepThroughCylinder({ArmModel::kUnlimited}, false);
  std::printf(
      "cylinder pushed by the sweep: guarded %.1f mm (stop: %d, %s), servo-limited "
      "unguarded %.1f mm, unlimited arm %.1f mm\n",
      1000 * guarded.displacement_m, guarded.contact_stop, guarded.contact.c_str(),
      1000 * unguarded.displacement_m, 1000 * unlimited.displacement_m);
  EXPECT_TRUE(guarded.contact_stop);
  EXPECT_THAT(guarded.contact, HasSubstr("-1"));
  EXPECT_LT(guarded.displacement_m, 0.004);
  // A 60 g cylinder needs little torque: an unguarded servo pushes it (as a real one would).
  EXPECT_GT(unguarded.displacement_m, 0.02);
}

// Driving the fingertip 3 cm into the table: the servos stall and the arm stops above it.
TEST(ServoArmTest, ATopDownPressOnTheTableStopsAboveIt) {
  auto press = [](WorldOptions options, robot::JointVector* effort, bool* stalled) {
    World world(options);
    ResetRequest req;
    req.objects = {{"ball", 0.30, 0.15, 0.0}};
    EXPECT_THAT(world.Reset(req), IsOk());
    testing::Scripter s(world);
    const GripperCommand open{GripperCommand::Mode::kOpen, 1.0};
    EXPECT_THAT(s.Begin(Eigen::Vector3d(0.30, -0.15, 0.10), 0.0), IsOk());
    EXPECT_THAT(s.MoveTo(Eigen::Vector3d(0.30, -0.15, 0.01), 0.0, 0.1, open, 2), IsOk());
    // Then pitch the shoulder 0.15 rad further down: ~4 cm below the table.
    robot::JointVector q = world.GetGroundTruth()->joints.position_rad;
    q[robot::kShoulder] += 0.15;
    *stalled = false;
    for (int k = 0; k < 10; ++k) {
      auto r = world.StepControl(Goal(q));
      EXPECT_THAT(r, IsOk());
      for (bool b : r->joints.stalled) *stalled |= b;
    }
    const GroundTruth gt = *world.GetGroundTruth();
    *effort = gt.joints.effort_n_m;
    return robot::FingertipPose(gt.joints.position_rad).translation().z();
  };
  robot::JointVector effort;
  bool stalled = false;
  const double z_limited = press({}, &effort, &stalled);
  robot::JointVector unused;
  bool unused_stall = false;
  const double z_unlimited = press({ArmModel::kUnlimited}, &unused, &unused_stall);
  std::printf(
      "fingertip commanded to -30 mm: servo-limited arm stops at %.1f mm (effort "
      "shoulder %.2f, elbow %.2f, wrist %.2f N m), unlimited arm reaches %.1f mm\n",
      1000 * z_limited, effort[robot::kShoulder], effort[robot::kElbow], effort[robot::kWristAngle],
      1000 * z_unlimited);
  EXPECT_GT(z_limited, -0.002);
  EXPECT_TRUE(stalled);
  EXPECT_LT(z_unlimited, -0.015);
  // The stalled joints' loads are at their stall torques, not beyond.
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    EXPECT_LE(std::abs(effort[j]), 1.3 * StallTorque_n_m(j)) << j;
  }
}

// The gripper's palm pressed 1 cm down onto a standing cylinder (the judger test's seed
// 7300141): with rigid link contacts the kinematic palm crushed it against the table and
// ODE flung it at 60 m/s, 3130 rad/s. Link contacts are stiff springs: the cylinder stays
// where it stood, upright, and the servos stall on it.
TEST(ServoArmTest, APalmPressingAnObjectOntoTheTableKeepsTheWorldWhole) {
  World world;
  ResetRequest req;
  req.objects = {{"cylinder", 0.25, 0.10, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  const Eigen::Vector3d p0 = world.GetGroundTruth()->objects[0].X_BO.translation();
  testing::Scripter s(world);
  const GripperCommand open{GripperCommand::Mode::kOpen, 1.0};
  ASSERT_THAT(s.Begin(Eigen::Vector3d(0.25, 0.10, 0.15), 0.0), IsOk());
  // Open jaws (58 mm) straddle the 40 mm cylinder; the palm, 50 mm above the fingertip,
  // meets its top (60 mm) at a fingertip height of 10 mm.
  ASSERT_THAT(s.MoveTo(Eigen::Vector3d(0.25, 0.10, 0.02), 0.0, 0.1, open, 2), IsOk());
  ASSERT_THAT(s.MoveTo(Eigen::Vector3d(0.25, 0.10, 0.0), 0.0, 0.02, open, 5), IsOk());
  const absl::StatusOr<GroundTruth> gt = world.GetGroundTruth();
  ASSERT_THAT(gt, IsOk());
  const ObjectState& o = gt->objects[0];
  const Eigen::Vector3d p1 = o.X_BO.translation();
  const double tilt_rad = std::acos(std::clamp(o.X_BO.linear()(2, 2), -1.0, 1.0));
  bool stalled = false;
  for (bool b : gt->joints.stalled) stalled |= b;
  std::printf("palm press on a cylinder: moved %.1f mm, tilted %.1f deg, stalled %d\n",
              1000 * (p1 - p0).norm(), tilt_rad * 180.0 / 3.14159265, stalled);
  EXPECT_LT((p1 - p0).norm(), 0.005);
  EXPECT_LT(tilt_rad, 0.1);
  EXPECT_TRUE(stalled);
}

}  // namespace
}  // namespace clasp::sim
