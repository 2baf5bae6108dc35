// Rendering a world: the default overhead camera sees the table, the objects and the arm.
#include "services/simulator/world_render.h"

#include <cmath>
#include <set>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "tests/status_matchers.h"

namespace clasp::sim {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

TEST(WorldRenderTest, ObjectsTableAndZonesAppearWithMetricDepth) {
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.28, 0.0, 0.0}, {"ball", 0.30, 0.12, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  auto camera = DefaultCamera(128, 128);
  ASSERT_THAT(camera, IsOk());
  auto frame = RenderWorld(world, *camera);
  ASSERT_THAT(frame, IsOk());
  ASSERT_EQ(frame->rgb.rows, 128);
  std::set<int> ids;
  for (int r = 0; r < 128; ++r)
    for (int c = 0; c < 128; ++c) ids.insert(frame->instance.at<int>(r, c));
  EXPECT_TRUE(ids.count(1));
  EXPECT_TRUE(ids.count(2));
  EXPECT_TRUE(ids.count(kInstanceTable));
  for (int z = 0; z < 3; ++z) EXPECT_TRUE(ids.count(kInstanceZoneFirst + z)) << z;
  // The cuboid (0.05 m tall) is under the image centre, 0.9 - 0.05 m from the camera.
  EXPECT_EQ(frame->instance.at<int>(64, 64), 1);
  EXPECT_NEAR(frame->depth.at<float>(64, 64), 0.85, 0.003);
  // Cuboid colour (blue), shaded.
  const cv::Vec3b rgb = frame->rgb.at<cv::Vec3b>(64, 64);
  EXPECT_GT(rgb[2], rgb[0]);
}

TEST(WorldRenderTest, ArmOccludesWhenReachingOverAnObject) {
  World world;
  ResetRequest req;
  req.objects = {{"cuboid", 0.28, 0.0, 0.0}};
  ASSERT_THAT(world.Reset(req), IsOk());
  auto q = robot::SolveTopDownIk(Eigen::Vector3d(0.28, 0.0, 0.12), 0.0, robot::JointVector::Zero());
  ASSERT_THAT(q, IsOk());
  ArmGoal cmd;
  cmd.position_rad = *q;
  cmd.gripper.mode = GripperCommand::Mode::kOpen;
  for (int k = 0; k < 12; ++k) ASSERT_THAT(world.StepControl(cmd), IsOk());
  auto frame = RenderWorld(world, *DefaultCamera(128, 128));
  ASSERT_THAT(frame, IsOk());
  const int id = frame->instance.at<int>(64, 64);
  EXPECT_GE(id, kInstanceArmBase) << id;
  EXPECT_LT(id, kInstanceTable);
  EXPECT_LT(frame->depth.at<float>(64, 64), 0.85 - 0.05);
}

TEST(WorldRenderTest, BadResolutionRejected) {
  World world;
  CameraModel camera = *DefaultCamera(64, 64);
  camera.intrinsics.width_px = 0;
  EXPECT_THAT(RenderWorld(world, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width")));
}

}  // namespace
}  // namespace clasp::sim
