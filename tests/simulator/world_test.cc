// World: rest stability, absurd grasps, scoring, determinism, bad input, servo model.
#include "services/simulator/world.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/servo_model.h"
#include "tests/simulator/grasp_script.h"
#include "tests/status_matchers.h"

namespace clasp::sim {
namespace {

using ::clasp::sim::testing::ScriptedPick;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;

ArmGoal SleepCommand() {
  ArmGoal cmd;
  cmd.position_rad = robot::Wx250s().sleep_pose_rad;
  cmd.gripper.mode = GripperCommand::Mode::kOpen;
  return cmd;
}

double AngleBetween(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

TEST(ServoModelTest, ReachesGoalWithinLimits) {
  ServoState s;
  double max_v = 0, max_a = 0;
  for (int k = 0; k < 2000; ++k) {
    const ServoState n = StepServo(s, 1.5, kPi, 5.0, 0.002);
    max_v = std::max(max_v, std::abs(n.velocity_rad_s));
    max_a = std::max(max_a, std::abs(n.velocity_rad_s - s.velocity_rad_s) / 0.002);
    s = n;
  }
  EXPECT_DOUBLE_EQ(s.position_rad, 1.5);
  EXPECT_DOUBLE_EQ(s.velocity_rad_s, 0.0);
  EXPECT_LE(max_v, kPi + 1e-9);
  EXPECT_LE(max_a, 5.0 + 1e-6);
  // 1.5 rad with a = 5 rad/s^2 and v <= pi: triangular profile, 2 * sqrt(1.5 / 5) = 1.095 s.
  ServoState t;
  int steps = 0;
  while (t.position_rad != 1.5 && steps < 5000) {
    t = StepServo(t, 1.5, kPi, 5.0, 0.002);
    ++steps;
  }
  // Never faster than the continuous profile; the discrete stop costs under 0.12 s.
  EXPECT_GE(steps * 0.002, 2 * std::sqrt(1.5 / 5.0) - 0.004);
  EXPECT_LE(steps * 0.002, 2 * std::sqrt(1.5 / 5.0) + 0.12);
}

TEST(CatalogTest, EveryClassHasPartsMassAndFitsTheJaws) {
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    const ObjectModel& m = CatalogModel(static_cast<ObjectClass>(c));
    EXPECT_FALSE(m.parts.empty()) << c;
    EXPECT_GT(m.mass_kg, 0.01) << c;
    EXPECT_LT(m.mass_kg, 0.5) << c;
    const double max_gap = cell::MaxPadGap_m(cell::DefaultCell());
    EXPECT_LT(m.grasp.width_m, max_gap) << ObjectClassName(static_cast<ObjectClass>(c));
    EXPECT_GT(m.height_m, 0.005);
  }
}

// Every class alone on the table for 10 s: drift < 1 mm and < 1 degree.
TEST(RestStabilityTest, EveryClassAloneStaysPut) {
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    World world;
    ResetRequest req;
    req.objects = {{ObjectClassName(static_cast<ObjectClass>(c)), 0.30, 0.05, 0.7}};
    ASSERT_THAT(world.Reset(req), IsOk());
    const Eigen::Isometry3d X0 = world.GetGroundTruth().value().objects[0].X_BO;
    // Settled where it was put.
    EXPECT_LT((X0.translation().head<2>() - Eigen::Vector2d(0.30, 0.05)).norm(), 0.005) << c;
    for (int k = 0; k < 50; ++k) ASSERT_THAT(world.StepControl(SleepCommand()), IsOk());
    const Eigen::Isometry3d X1 = world.GetGroundTruth().value().objects[0].X_BO;
    EXPECT_LT((X1.translation() - X0.translation()).norm(), 1e-3)
        << ObjectClassName(static_cast<ObjectClass>(c));
    EXPECT_LT(AngleBetween(X0, X1), kPi / 180) << ObjectClassName(static_cast<ObjectClass>(c));
  }
}

TEST(RestStabilityTest, SettledEightObjectSceneStaysPut) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    World world;
    ResetRequest req;
    req.seed = seed;
    req.num_objects = 8;
    auto objects = world.Reset(req);
    ASSERT_THAT(objects, IsOk());
    ASSERT_EQ(objects->size(), 8u);
    for (int k = 0; k < 50; ++k) ASSERT_THAT(world.StepControl(SleepCommand()), IsOk());
    const GroundTruth gt = world.GetGroundTruth().value();
    for (size_t i = 0; i < 8; ++i) {
      EXPECT_LT((gt.objects[i].X_BO.translation() - (*objects)[i].X_BO.translation()).norm(), 1e-3)
          << (*objects)[i].class_name;
      EXPECT_LT(AngleBetween(gt.objects[i].X_BO, (*objects)[i].X_BO), kPi / 180);
      EXPECT_FALSE(gt.objects[i].off_table);
      // Inside the spawn area, on the table.
      EXPECT_GT(gt.objects[i].X_BO.translation().x(), DefaultTableLayout().spawn_min.x());
      EXPECT_LT(std::abs(gt.objects[i].X_BO.translation().z()), 0.003);
    }
  }
}

TEST(SceneTest, GeneratorIsSeededAndNonOverlapping) {
  World a, b, c;
  ResetRequest req;
  req.seed = 99;
  req.num_objects = 10;
  auto sa = a.Reset(req);
  auto sb = b.Reset(req);
  req.seed = 100;
  auto sc = c.Reset(req);
  ASSERT_THAT(sa, IsOk());
  ASSERT_THAT(sb, IsOk());
  ASSERT_THAT(sc, IsOk());
  ASSERT_EQ(sa->size(), 10u);
  bool differs = false;
  for (size_t i = 0; i < sa->size(); ++i) {
    EXPECT_EQ((*sa)[i].X_BO.matrix(), (*sb)[i].X_BO.matrix());
    if ((*sa)[i].class_name != (*sc)[i].class_name || !(*sa)[i].X_BO.isApprox((*sc)[i].X_BO)) {
      differs = true;
    }
  }
  EXPECT_TRUE(differs);
  // Chosen classes, random poses; a random count when none is given.
  World d;
  ResetRequest chosen;
  chosen.seed = 5;
  chosen.class_names = {"hammer", "duck", "ball"};
  chosen.target_class = "duck";
  auto sd = d.Reset(chosen);
  ASSERT_THAT(sd, IsOk());
  ASSERT_EQ(sd->size(), 3u);
  EXPECT_EQ((*sd)[1].class_name, "duck");
  EXPECT_EQ(d.GetGroundTruth().value().target_object_id, 2);
  World e;
  ResetRequest any;
  any.seed = 11;
  auto se = e.Reset(any);
  ASSERT_THAT(se, IsOk());
  EXPECT_GE(se->size(), 1u);
  EXPECT_LE(se->size(), 10u);
}

TEST(GraspFailureTest, ClosingOnEmptySpaceLiftsNothing) {
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.30, 0.10, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  // Object frame point far from the cuboid (0.15 m to its -y side).
  auto out = ScriptedPick(world, 1, Eigen::Vector3d(0, -0.15, 0.012), 0.0);
  ASSERT_THAT(out, IsOk());
  EXPECT_FALSE(out->lifted);
  EXPECT_FALSE(out->held_after_transport);
  const GroundTruth gt = world.GetGroundTruth().value();
  EXPECT_EQ(gt.held_object_id, 0);
  EXPECT_LT(std::abs(gt.objects[0].lift_m), 1e-3);
  // The fingers closed fully on nothing.
  EXPECT_NEAR(gt.joints.finger_left_m, robot::Wx250s().gripper.finger_min_m, 1e-3);
}

TEST(GraspFailureTest, HammerHandleTipFails) {
  const ObjectModel& hammer = CatalogModel(ObjectClass::kHammer);
  const PartSpec& handle = hammer.parts[0];
  ASSERT_EQ(handle.name, "handle");
  const double tip_x = handle.X_OP.translation().x() - handle.box_size_m.x() / 2 + 0.012;
  int successes = 0;
  for (int trial = 0; trial < 3; ++trial) {
    World world;
    ResetRequest req;
    req.objects = {{"hammer", 0.30, -0.05 + 0.05 * trial, 0.4 * trial}};
    ASSERT_THAT(world.Reset(req), IsOk());
    auto out = ScriptedPick(world, 1, Eigen::Vector3d(tip_x, 0, 0.004), 0.0);
    ASSERT_THAT(out, IsOk());
    successes += out->held_after_transport;
  }
  EXPECT_EQ(successes, 0);
}

TEST(GraspFailureTest, ObjectWiderThanTheJawsFails) {
  // The hammer head is 0.10 m long, wider than the 0.058 m jaw opening.
  const ObjectModel& hammer = CatalogModel(ObjectClass::kHammer);
  const PartSpec& head = hammer.parts[1];
  ASSERT_EQ(head.name, "head");
  World world;
  ResetRequest req;
  req.objects = {{"hammer", 0.28, 0.0, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  Eigen::Vector3d p = head.X_OP.translation();
  p.z() = 0.01;
  auto out = ScriptedPick(world, 1, p, 0.0);
  ASSERT_THAT(out, IsOk());
  EXPECT_FALSE(out->lifted);
  EXPECT_FALSE(out->held_after_transport);
}

TEST(ScoringTest, IouOfAHandPlacedCuboidMatchesGeometry) {
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.30, 0.0, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  const Zone blocks = DefaultZones()[1];
  ASSERT_EQ(blocks.category, Category::kBlocks);
  const double zone_area = blocks.size_m.x() * blocks.size_m.y();
  const double cube = 0.04 * 0.04;
  // Shifted 6 cm along x from the zone centre: 3 cm x 4 cm inside.
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(blocks.center_B.x() + 0.06, blocks.center_B.y(), 0.0);
  ASSERT_THAT(world.SetObjectPose(1, X), IsOk());
  auto s = world.ScorePlacement(1);
  ASSERT_THAT(s, IsOk());
  const double inter = 0.03 * 0.04;
  EXPECT_NEAR(s->correct_zone_iou, inter / (zone_area + cube - inter), 0.002);
  EXPECT_NEAR(s->footprint_area_m2, cube, 2e-5);
  EXPECT_NEAR(s->footprint_center_B.x(), X.translation().x(), 5e-4);
  EXPECT_TRUE(s->placed_in_correct_zone);
  EXPECT_DOUBLE_EQ(s->zone_iou[0], 0.0);
  // Rotated 45 degrees, fully inside: IoU = cube / zone.
  X.linear() = Eigen::AngleAxisd(kPi / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X.translation().head<2>() = blocks.center_B;
  ASSERT_THAT(world.SetObjectPose(1, X), IsOk());
  s = world.ScorePlacement(1);
  EXPECT_NEAR(s->correct_zone_iou, cube / zone_area, 0.002);
  EXPECT_TRUE(s->placed_in_correct_zone);
  // In the toys zone: wrong zone.
  const Zone toys = DefaultZones()[0];
  X.translation().head<2>() = toys.center_B;
  ASSERT_THAT(world.SetObjectPose(1, X), IsOk());
  s = world.ScorePlacement(1);
  EXPECT_NEAR(s->zone_iou[0], cube / (toys.size_m.x() * toys.size_m.y()), 0.002);
  EXPECT_DOUBLE_EQ(s->correct_zone_iou, 0.0);
  EXPECT_FALSE(s->placed_in_correct_zone);
  // Centre just outside the zone edge: partial overlap but not placed.
  X.linear().setIdentity();
  X.translation() = Eigen::Vector3d(blocks.center_B.x() + 0.075, blocks.center_B.y(), 0.0);
  ASSERT_THAT(world.SetObjectPose(1, X), IsOk());
  s = world.ScorePlacement(1);
  EXPECT_GT(s->correct_zone_iou, 0.0);
  EXPECT_FALSE(s->placed_in_correct_zone);
}

TEST(ScoringTest, ObjectOnTheFloorCountsAsRemoved) {
  World world;
  ResetRequest req;
  req.objects = {{"ball", 0.30, 0.0, 0.0}, {"cuboid", 0.30, 0.10, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  // Push the cuboid over the table's edge: it falls to the floor.
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(0.3, DefaultTableLayout().table_max.y() + 0.05, 0.05);
  ASSERT_THAT(world.SetObjectPose(2, X), IsOk());
  for (int k = 0; k < 5; ++k) ASSERT_THAT(world.StepControl(SleepCommand()), IsOk());
  const GroundTruth gt = world.GetGroundTruth().value();
  EXPECT_TRUE(gt.objects[1].off_table);
  EXPECT_LT(gt.objects[1].p_BCm.z(), -0.5);
  EXPECT_FALSE(gt.objects[0].off_table);
  auto s = world.ScorePlacement(2);
  ASSERT_THAT(s, IsOk());
  EXPECT_TRUE(s->removed);
  EXPECT_FALSE(s->placed_in_correct_zone);
  auto all = world.ScoreAllPlacements();
  ASSERT_THAT(all, IsOk());
  EXPECT_EQ(all->size(), 2u);
  EXPECT_FALSE((*all)[0].removed);
}

// Same seed and commands: bit-identical trajectories.
TEST(DeterminismTest, SameSeedSameCommandsBitIdentical) {
  auto run = [](std::vector<Eigen::Matrix4d>* poses, std::vector<robot::JointVector>* joints) {
    World world;
    ResetRequest req;
    req.seed = 4242;
    req.class_names = {"cylinder", "banana", "hammer", "lego", "ball"};
    ASSERT_THAT(world.Reset(req), IsOk());
    const ObjectModel& m = CatalogModel(ObjectClass::kCylinder);
    auto out = ScriptedPick(world, 1, m.grasp.p_OF, m.grasp.jaw_yaw_O_rad);
    ASSERT_THAT(out, IsOk());
    EXPECT_TRUE(out->held_after_transport);
    for (int k = 0; k < 5; ++k) {
      auto r = world.StepControl(SleepCommand());
      ASSERT_THAT(r, IsOk());
      joints->push_back(r->joints.position_rad);
      joints->push_back(Eigen::Matrix<double, 6, 1>::Constant(r->joints.finger_left_m));
      const GroundTruth gt = world.GetGroundTruth().value();
      for (size_t i = 0; i < gt.objects.size(); ++i) poses->push_back(gt.objects[i].X_BO.matrix());
    }
  };
  std::vector<Eigen::Matrix4d> pa, pb;
  std::vector<robot::JointVector> ja, jb;
  run(&pa, &ja);
  run(&pb, &jb);
  ASSERT_EQ(pa.size(), pb.size());
  ASSERT_FALSE(pa.empty());
  for (size_t i = 0; i < pa.size(); ++i) {
    EXPECT_EQ(std::memcmp(pa[i].data(), pb[i].data(), sizeof(double) * 16), 0) << i;
  }
  for (size_t i = 0; i < ja.size(); ++i) {
    EXPECT_EQ(std::memcmp(ja[i].data(), jb[i].data(), sizeof(double) * 6), 0) << i;
  }
}

TEST(BadInputTest, ResetRejectsBadScenesAndKeepsThePreviousOne) {
  World world;
  ResetRequest good;
  good.objects = {{"duck", 0.30, 0.0, 0.0}};
  ASSERT_THAT(world.Reset(good), IsOk());
  const Eigen::Matrix4d before = world.GetGroundTruth().value().objects[0].X_BO.matrix();

  ResetRequest bad;
  bad.objects = {{"duck", 0.30, 0.0, 0.0}, {"unicorn", 0.2, 0.1, 0.0}};
  EXPECT_THAT(world.Reset(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("objects[1].class_name")));
  bad.objects = {{"duck", 3.0, 0.0, 0.0}};
  EXPECT_THAT(world.Reset(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("off the table")));
  bad.objects = {{"duck", std::nan(""), 0.0, 0.0}};
  EXPECT_THAT(world.Reset(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("objects[0]")));
  bad.objects = {{"duck", 0.3, 0.0, 0.0}, {"ball", 0.31, 0.0, 0.0}};
  EXPECT_THAT(world.Reset(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("overlaps")));
  bad.objects.clear();
  bad.num_objects = 11;
  EXPECT_THAT(world.Reset(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("num_objects")));
  bad.num_objects = 0;
  bad.class_names = {"ball", "toaster"};
  EXPECT_THAT(world.Reset(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("class_names[1]")));
  ResetRequest bad_target = good;
  bad_target.target_class = "hammer";
  EXPECT_THAT(world.Reset(bad_target),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("target_class")));

  // The previous scene is untouched.
  const GroundTruth gt = world.GetGroundTruth().value();
  ASSERT_EQ(gt.objects.size(), 1u);
  EXPECT_EQ(gt.objects[0].class_name, "duck");
  EXPECT_EQ(gt.objects[0].X_BO.matrix(), before);
}

TEST(BadInputTest, StepRejectsBadGoalsAndEnforcesTheBudget) {
  World world;
  EXPECT_THAT(world.StepControl(SleepCommand()),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("Reset")));
  ResetRequest req;
  req.objects = {{"ball", 0.30, 0.0, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  ArmGoal cmd = SleepCommand();
  cmd.position_rad[robot::kElbow] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(world.StepControl(cmd),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("position_rad[2] (elbow)")));
  cmd = SleepCommand();
  cmd.position_rad[robot::kShoulder] = 2.5;
  EXPECT_THAT(world.StepControl(cmd), StatusIs(absl::StatusCode::kInvalidArgument,
                                               HasSubstr("position_rad[1] (shoulder)")));
  cmd = SleepCommand();
  cmd.gripper = {GripperCommand::Mode::kClose, 1.5};
  EXPECT_THAT(world.StepControl(cmd),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("gripper.effort_fraction")));
  // Nothing moved on error.
  EXPECT_EQ(world.GetGroundTruth().value().control_step, 0);
  EXPECT_EQ(world.episode_time_s(), 0.0);
  EXPECT_THAT(world.ScorePlacement(7),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("object_id")));
  EXPECT_THAT(world.SetObjectPose(0, Eigen::Isometry3d::Identity()),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("object_id")));

  // The grasp-type budget is 80 control steps.
  for (int k = 0; k < 80; ++k) {
    auto r = world.StepControl(SleepCommand());
    ASSERT_THAT(r, IsOk());
    EXPECT_EQ(r->steps_remaining, 79 - k);
  }
  EXPECT_THAT(world.StepControl(SleepCommand()),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("budget of 80")));
  EXPECT_NEAR(world.episode_time_s(), 80 * kControlDt_s, 1e-9);
  req.episode = EpisodeKind::kPutOn;
  ASSERT_THAT(world.Reset(req), IsOk());
  EXPECT_EQ(world.GetGroundTruth().value().step_budget, 120);
}

// The unlimited arm (the model before the servo-limited one) passes into the table and says
// so; the servo-limited arm stalls on its pads first (robustness_test.cc).
TEST(ArmContactTest, ArmDrivenIntoTheTableIsReported) {
  World world({ArmModel::kUnlimited});
  ResetRequest req;
  req.objects = {{"ball", 0.30, 0.15, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  ArmGoal cmd = SleepCommand();
  auto r = world.StepControl(cmd);
  ASSERT_THAT(r, IsOk());
  EXPECT_FALSE(r->joints.arm_touching_table);
  // Shoulder pitched fully forward with the elbow straight: the forearm is under the table.
  cmd.position_rad = robot::JointVector::Zero();
  cmd.position_rad[robot::kShoulder] = 1.9;
  bool touched = false;
  for (int k = 0; k < 10; ++k) {
    r = world.StepControl(cmd);
    ASSERT_THAT(r, IsOk());
    touched |= r->joints.arm_touching_table;
  }
  EXPECT_TRUE(touched);
}

TEST(CameraTest, DefaultCameraLooksDownAndValidates) {
  auto cam = DefaultCamera(128, 128);
  ASSERT_THAT(cam, IsOk());
  // Optical axis straight down.
  EXPECT_TRUE(cam->X_BC.linear().col(2).isApprox(Eigen::Vector3d(0, 0, -1), 1e-9));
  // The workspace centre projects to the image centre.
  const Eigen::Vector3d p_C = cam->X_BC.inverse() * Eigen::Vector3d(0.28, 0, 0);
  auto uv = ProjectToPixel(cam->intrinsics, p_C);
  ASSERT_TRUE(uv.has_value());
  EXPECT_NEAR(uv->x(), 64.0, 1e-6);
  EXPECT_NEAR(uv->y(), 64.0, 1e-6);
  auto tilted = DefaultCamera(512, 512, 10 * kPi / 180);
  ASSERT_THAT(tilted, IsOk());
  EXPECT_NEAR(std::acos(-tilted->X_BC.linear().col(2).z()), 10 * kPi / 180, 1e-9);
  EXPECT_THAT(DefaultCamera(0, 128),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width")));
  EXPECT_THAT(DefaultCamera(128, 5000),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("height")));
  EXPECT_THAT(DefaultCamera(128, 128, 0.5),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tilt_rad")));
}

TEST(RenderShapesTest, InstanceIdsFollowTheScheme) {
  World world;
  ResetRequest req;
  req.objects = {{"hammer", 0.30, 0.0, 0.0}, {"ball", 0.25, 0.12, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  std::map<int, int> count;
  for (const render::Shape& s : world.RenderShapes()) ++count[s.instance_id];
  EXPECT_EQ(count[1], 2);  // hammer: handle + head
  EXPECT_EQ(count[2], 1);  // ball
  EXPECT_EQ(count[kInstanceTable], 1);
  EXPECT_EQ(count[kInstanceFingerLeft], 1);
  EXPECT_EQ(count[kInstanceFingerRight], 1);
  for (int z = 0; z < 3; ++z) EXPECT_EQ(count[kInstanceZoneFirst + z], 1);
  for (int l = 1; l <= 6; ++l) EXPECT_EQ(count[kInstanceArmBase + l], 1);
}

}  // namespace
}  // namespace clasp::sim
