#include "services/controller/scene_clearance.h"

#include <cmath>
#include <limits>
#include <memory>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "services/controller/motion_plan.h"
#include "tests/controller/planner_fixtures.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::controller::testing::TestCommand;
using ::clasp::controller::testing::TestConfig;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

// The cell's overhead camera, square, 256 px.
CameraModel TestCamera() {
  const cell::CameraMount& mount = cell::DefaultCell().camera;
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(256, 256, mount.horizontal_fov_rad);
  const Eigen::Vector3d eye = mount.look_at_B + Eigen::Vector3d(0.0, 0.0, mount.distance_m);
  camera.X_BC = LookAt(eye, mount.look_at_B, Eigen::Vector3d(0.0, -1.0, 0.0));
  return camera;
}

// A box standing on the table (z = 0): axis-aligned footprint centre +- half, top at top_m.
struct Box {
  Eigen::Vector2d centre;
  Eigen::Vector2d half;
  double top_m;
};

// The depth the camera sees of the table and the boxes' tops (their sides are not rendered:
// seen from above they add nothing higher).
cv::Mat RenderDepth(const CameraModel& camera, const std::vector<Box>& boxes) {
  cv::Mat depth(camera.intrinsics.height_px, camera.intrinsics.width_px, CV_32FC1);
  const Eigen::Vector3d eye = camera.X_BC.translation();
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 0; u < depth.cols; ++u) {
      const Eigen::Vector3d ray_B =
          camera.X_BC.linear() * PixelToCamera(camera.intrinsics, Eigen::Vector2d(u, v), 1.0);
      // Depth along the optical axis of the first horizontal plane hit (ray z component < 0).
      double best = -eye.z() / ray_B.z();
      for (const Box& b : boxes) {
        const double t = (b.top_m - eye.z()) / ray_B.z();
        const Eigen::Vector2d p = (eye + t * ray_B).head<2>();
        if ((p - b.centre).cwiseAbs().maxCoeff() <= 0.0 ||
            ((p - b.centre).array().abs() <= b.half.array()).all()) {
          best = std::min(best, t);
        }
      }
      depth.at<float>(v, u) = static_cast<float>(best);
    }
  }
  return depth;
}

TEST(SceneHeightMapTest, SeesBoxTopsAndNotTheTable) {
  const CameraModel camera = TestCamera();
  const Box box{{0.30, 0.10}, {0.03, 0.02}, 0.08};
  absl::StatusOr<SceneHeightMap> map =
      SceneHeightMap::FromDepth(camera, RenderDepth(camera, {box}));
  ASSERT_THAT(map, IsOk());
  EXPECT_NEAR(map->MaxZInDisc(box.centre, 0.005), 0.08, 0.002);
  // The table around it: 3 cm off its edge nothing is higher than the table.
  EXPECT_DOUBLE_EQ(map->MaxZInDisc({0.30, 0.10 + 0.02 + 0.03}, 0.01), 0.0);
  EXPECT_DOUBLE_EQ(map->MaxZInDisc({0.45, -0.20}, 0.05), 0.0);
  // A segment passing over the box, and one passing 4 cm beside it.
  EXPECT_NEAR(map->MaxZAlongSegment({0.20, 0.10}, {0.40, 0.10}, 0.005), 0.08, 0.002);
  EXPECT_DOUBLE_EQ(map->MaxZAlongSegment({0.20, 0.16}, {0.40, 0.16}, 0.005), 0.0);
  // The footprint: 6 x 4 cm at 5 mm cells, about 96 cells.
  EXPECT_NEAR(map->occupied_cells(), 96, 30);
}

TEST(SceneHeightMapTest, IgnoresTheArmAboveTheObjectsAndAtItsBase) {
  const CameraModel camera = TestCamera();
  // Something 0.35 m up (the arm passing through the view) and something at the base.
  const Box arm{{0.30, -0.10}, {0.02, 0.02}, 0.35};
  const Box base{{0.05, 0.0}, {0.03, 0.03}, 0.10};
  absl::StatusOr<SceneHeightMap> map =
      SceneHeightMap::FromDepth(camera, RenderDepth(camera, {arm, base}));
  ASSERT_THAT(map, IsOk());
  EXPECT_EQ(map->occupied_cells(), 0);
}

// The gripper of the sleeping arm stands over the table just beyond the base keep-out: seen,
// it is not an object; an object lower than the gripper there is.
TEST(SceneHeightMapTest, IgnoresTheSleepingGripperButNotAnObjectUnderIt) {
  const CameraModel camera = TestCamera();
  SceneClearanceOptions options;
  SetSleepingArmKeepout(&options);
  ASSERT_EQ(options.arm_chain_B.size(), 5u);
  const Eigen::Vector3d tip = options.arm_chain_B.back();
  EXPECT_GT(tip.head<2>().norm(), options.base_keepout_radius_m);
  const Box gripper{tip.head<2>(), {0.01, 0.02}, tip.z() + 0.03};
  absl::StatusOr<SceneHeightMap> map =
      SceneHeightMap::FromDepth(camera, RenderDepth(camera, {gripper}), options);
  ASSERT_THAT(map, IsOk());
  EXPECT_EQ(map->occupied_cells(), 0);
  const Box low{tip.head<2>(), {0.02, 0.02}, 0.03};
  map = SceneHeightMap::FromDepth(camera, RenderDepth(camera, {low}), options);
  ASSERT_THAT(map, IsOk());
  EXPECT_NEAR(map->MaxZInDisc(low.centre, 0.005), 0.03, 0.002);
  // Without the keep-out the gripper is an obstacle.
  map = SceneHeightMap::FromDepth(camera, RenderDepth(camera, {gripper}));
  ASSERT_THAT(map, IsOk());
  EXPECT_GT(map->occupied_cells(), 0);
}

TEST(SceneHeightMapTest, ClearAndRaiseRectangles) {
  SceneHeightMap map;
  EXPECT_EQ(map.occupied_cells(), 0);
  map.RaiseRectangle({0.30, 0.0}, 0.5, 0.05, 0.02, 0.06);
  EXPECT_NEAR(map.MaxZInRectangle({0.30, 0.0}, 0.5, 0.01, 0.01), 0.06, 1e-6);
  // Along its axis (0.5 rad) 4 cm out is still on it; across, 4 cm out is not.
  const Eigen::Vector2d along(std::cos(0.5), std::sin(0.5));
  const Eigen::Vector2d across(-std::sin(0.5), std::cos(0.5));
  EXPECT_NEAR(map.MaxZInDisc(Eigen::Vector2d(0.30, 0.0) + 0.04 * along, 0.001), 0.06, 1e-6);
  EXPECT_DOUBLE_EQ(map.MaxZInDisc(Eigen::Vector2d(0.30, 0.0) + 0.04 * across, 0.001), 0.0);
  map.ClearDisc({0.30, 0.0}, 0.10);
  EXPECT_EQ(map.occupied_cells(), 0);
}

TEST(SceneHeightMapTest, RefusesBadInput) {
  const CameraModel camera = TestCamera();
  EXPECT_THAT(SceneHeightMap::FromDepth(camera, cv::Mat()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth")));
  EXPECT_THAT(SceneHeightMap::FromDepth(camera, cv::Mat(256, 256, CV_8UC1, cv::Scalar(0))),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("CV_32FC1")));
  EXPECT_THAT(SceneHeightMap::FromDepth(camera, cv::Mat(100, 256, CV_32FC1, cv::Scalar(0.9))),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth is 256x100")));
  SceneClearanceOptions bad;
  bad.cell_m = 0.0;
  EXPECT_THAT(SceneHeightMap::FromDepth(camera, RenderDepth(camera, {}), bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("cell_m")));
  bad = {};
  bad.max_object_height_m = 0.001;
  EXPECT_THAT(ValidateSceneClearanceOptions(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_object_height_m")));
  // Millimetre depth works like metres.
  cv::Mat mm;
  RenderDepth(camera, {Box{{0.30, 0.10}, {0.03, 0.03}, 0.05}}).convertTo(mm, CV_16UC1, 1000.0);
  absl::StatusOr<SceneHeightMap> map = SceneHeightMap::FromDepth(camera, mm);
  ASSERT_THAT(map, IsOk());
  EXPECT_NEAR(map->MaxZInDisc({0.30, 0.10}, 0.005), 0.05, 0.003);
}

// The lowest clearance, over the goals of `phase`, between the carried object's lowest point
// (the fingertip less hang_m) and the top of `box` wherever the fingertip comes within reach_m
// of the box's footprint; +infinity when it never does.
double ClearanceOverBox(const Phase& phase, const Box& box, double hang_m, double reach_m) {
  double lowest = std::numeric_limits<double>::infinity();
  for (const ArmGoal& g : phase.goals) {
    const Eigen::Vector3d p = robot::FingertipPose(g.position_rad).translation();
    const Eigen::Vector2d d = ((p.head<2>() - box.centre).cwiseAbs() - box.half).cwiseMax(0.0);
    if (d.norm() <= reach_m) lowest = std::min(lowest, p.z() - hang_m - box.top_m);
  }
  return lowest;
}

const Phase* FindPhase(const MotionPlan& plan, PhaseKind kind) {
  for (const Phase& p : plan.phases) {
    if (p.kind == kind) return &p;
  }
  return nullptr;
}

// A 15 cm tall box under the default transport from the test grasp to the toys zone: with the
// scene the load goes over it by the margin; without, the same command sweeps through it.
TEST(SceneClearancePlanTest, TransportClearsATallObjectUnderItsPath) {
  const Box box{{0.29, 0.13}, {0.03, 0.03}, 0.15};
  auto scene = std::make_shared<SceneHeightMap>();
  scene->RaiseRectangle(box.centre, 0.0, box.half.x(), box.half.y(), box.top_m);
  GraspPlaceCommand cmd = TestCommand();
  cmd.scene = scene;
  const PlannerConfig config = TestConfig(absl::Milliseconds(20));
  // The test command's object: 3 cm tall under the grasp point, no footprint (a disc of 4 cm).
  const double hang_m = cmd.p_BG.z() + config.carried_tilt_fraction * 0.04;
  absl::StatusOr<MotionPlan> with = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(with, IsOk());
  const Phase* transport = FindPhase(*with, PhaseKind::kTransport);
  ASSERT_NE(transport, nullptr);
  EXPECT_GE(ClearanceOverBox(*transport, box, hang_m, 0.04), config.scene_margin_m - 0.003);
  EXPECT_GT(with->placement.transport_z_m, box.top_m + hang_m);

  PlannerConfig off = config;
  off.use_scene_clearance = false;
  absl::StatusOr<MotionPlan> without = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, off);
  ASSERT_THAT(without, IsOk());
  EXPECT_LT(ClearanceOverBox(*FindPhase(*without, PhaseKind::kTransport), box, hang_m, 0.04), 0.0);
  EXPECT_EQ(without->placement.transport_z_m, 0.0);
}

// An object already at the zone centre: the release moves within the zone to where neither the
// carried object's footprint nor the open pads meet it.
TEST(SceneClearancePlanTest, ReleaseMovesOffAnObjectAlreadyInTheZone) {
  const PlannerConfig config = TestConfig(absl::Milliseconds(20));
  const Zone toys = config.zones[0];
  auto scene = std::make_shared<SceneHeightMap>();
  const Box placed{toys.center_B, {0.02, 0.02}, 0.05};
  scene->RaiseRectangle(placed.centre, 0.0, placed.half.x(), placed.half.y(), placed.top_m);
  GraspPlaceCommand cmd = TestCommand();
  cmd.object = BaseFootprint{cmd.p_BG.head<2>(), 0.0, 0.05, 0.03};
  cmd.scene = scene;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  const Placement& p = plan->placement;
  ASSERT_TRUE(p.p_BObject_xy.has_value());
  EXPECT_GT(p.release_offset_m, 0.0);
  EXPECT_EQ(p.release_blocked_m, 0.0);
  // The object's centre stays in the zone, and its rectangle and the pads miss the box.
  EXPECT_LE((*p.p_BObject_xy - toys.center_B).cwiseAbs().maxCoeff(), 0.06 + 1e-9);
  SceneHeightMap check = *scene;
  EXPECT_DOUBLE_EQ(check.MaxZInRectangle(*p.p_BObject_xy, p.turn_rad, 0.025, 0.015), 0.0);
  // The release goes as low as without the box.
  EXPECT_NEAR(p.p_BRelease.z(), cmd.p_BG.z() + config.place_clearance_m, 1e-9);

  // Without the scene the object lands on the box.
  PlannerConfig off = config;
  off.use_scene_clearance = false;
  absl::StatusOr<MotionPlan> blind = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, off);
  ASSERT_THAT(blind, IsOk());
  EXPECT_GT(check.MaxZInRectangle(*blind->placement.p_BObject_xy, 0.0, 0.025, 0.015), 0.0);
}

// A start low among objects (where a guard stop left the arm): the approach first rises
// straight up out of them, unguarded, and the joint move then clears the whole scene.
TEST(SceneClearancePlanTest, ApproachFromALowStartRisesFirst) {
  const PlannerConfig config = TestConfig(absl::Milliseconds(20));
  absl::StatusOr<robot::JointVector> q_low =
      robot::SolveTopDownIk({0.20, 0.25, 0.03}, 0.0, robot::Wx250s().sleep_pose_rad);
  ASSERT_THAT(q_low, IsOk());
  auto scene = std::make_shared<SceneHeightMap>();
  const Box neighbour{{0.20, 0.20}, {0.02, 0.02}, 0.07};
  scene->RaiseRectangle(neighbour.centre, 0.0, neighbour.half.x(), neighbour.half.y(),
                        neighbour.top_m);
  GraspPlaceCommand cmd = TestCommand();
  cmd.scene = scene;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, *q_low, config);
  ASSERT_THAT(plan, IsOk());
  ASSERT_GE(plan->phases.size(), 3u);
  const Phase& rise = plan->phases[1];
  EXPECT_EQ(rise.kind, PhaseKind::kPreGrasp);
  EXPECT_FALSE(rise.guarded);
  const Eigen::Vector3d p0 = robot::FingertipPose(rise.q_start_rad).translation();
  const Eigen::Vector3d p1 = robot::FingertipPose(rise.q_end_rad).translation();
  EXPECT_NEAR((p1 - p0).head<2>().norm(), 0.0, 1e-3);
  EXPECT_GE(p1.z(), neighbour.top_m + config.scene_margin_m - 1e-6);
  const Phase& approach = plan->phases[2];
  EXPECT_EQ(approach.kind, PhaseKind::kPreGrasp);
  EXPECT_TRUE(approach.guarded);
  EXPECT_GE(ClearanceOverBox(approach, neighbour, 0.0, 0.046), config.scene_margin_m - 0.003);
  EXPECT_THAT(CheckPlan(*plan, config.envelope), IsOk());
}

// The move to sleep after the release passes over what is between the zone and the sleep
// pose: the retreat rises until it clears it.
TEST(SceneClearancePlanTest, RetreatRisesUntilTheMoveToSleepClearsTheScene) {
  const PlannerConfig config = TestConfig(absl::Milliseconds(20));
  GraspPlaceCommand cmd = TestCommand();
  cmd.zone = "blocks";
  cmd.scene = std::make_shared<SceneHeightMap>();
  absl::StatusOr<MotionPlan> flat = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(flat, IsOk());
  // A box reaching 1 cm above the middle of the flat plan's move to sleep.
  const Phase* sleep = FindPhase(*flat, PhaseKind::kSleep);
  ASSERT_NE(sleep, nullptr);
  ASSERT_FALSE(sleep->goals.empty());
  const Eigen::Vector3d mid =
      robot::FingertipPose(sleep->goals[sleep->goals.size() / 2].position_rad).translation();
  const Box box{mid.head<2>(), {0.02, 0.02}, mid.z() + 0.01};
  auto scene = std::make_shared<SceneHeightMap>();
  scene->RaiseRectangle(box.centre, 0.0, box.half.x(), box.half.y(), box.top_m);
  cmd.scene = scene;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  EXPECT_GT(plan->placement.retreat_z_m, flat->placement.retreat_z_m);
  // Where the sleep move's fingertip is within the open pads' reach of the box.
  EXPECT_GE(ClearanceOverBox(*FindPhase(*plan, PhaseKind::kSleep), box, 0.0, 0.04),
            config.scene_margin_m - 0.003);
  EXPECT_LT(ClearanceOverBox(*sleep, box, 0.0, 0.04), 0.0);
}

// After a CLOSE on nothing the recovery goes to sleep from the end of LIFT, the target still on
// the table: it first rises until that move clears the scene (a box a third of the way along
// the move, clear of the sleep pose itself).
TEST(SceneClearancePlanTest, EmptyGraspRecoveryRisesUntilTheMoveToSleepClears) {
  const PlannerConfig config = TestConfig(absl::Milliseconds(20));
  GraspPlaceCommand cmd = TestCommand();
  cmd.scene = std::make_shared<SceneHeightMap>();
  absl::StatusOr<MotionPlan> flat = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(flat, IsOk());
  ASSERT_EQ(flat->on_empty_grasp.size(), 1u);
  const Phase& flat_sleep = flat->on_empty_grasp.back();
  const Eigen::Vector3d mid =
      robot::FingertipPose(flat_sleep.goals[flat_sleep.goals.size() / 3].position_rad)
          .translation();
  const Box box{mid.head<2>(), {0.02, 0.02}, mid.z() + 0.01};
  auto scene = std::make_shared<SceneHeightMap>();
  scene->RaiseRectangle(box.centre, 0.0, box.half.x(), box.half.y(), box.top_m);
  cmd.scene = scene;
  absl::StatusOr<MotionPlan> plan = PlanGraspAndPlace(cmd, robot::Wx250s().sleep_pose_rad, config);
  ASSERT_THAT(plan, IsOk());
  ASSERT_EQ(plan->on_empty_grasp.size(), 2u);
  const Phase& rise = plan->on_empty_grasp.front();
  EXPECT_EQ(rise.kind, PhaseKind::kSleep);
  const Eigen::Vector3d p0 = robot::FingertipPose(rise.q_start_rad).translation();
  const Eigen::Vector3d p1 = robot::FingertipPose(rise.q_end_rad).translation();
  EXPECT_NEAR((p1 - p0).head<2>().norm(), 0.0, 1e-3);
  EXPECT_GT(p1.z(), p0.z());
  EXPECT_GE(ClearanceOverBox(plan->on_empty_grasp.back(), box, 0.0, 0.04),
            config.scene_margin_m - 0.003);
  EXPECT_LT(ClearanceOverBox(flat_sleep, box, 0.0, 0.04), 0.0);
  EXPECT_THAT(CheckPlan(*plan, config.envelope), IsOk());
}

}  // namespace
}  // namespace clasp::controller
