#include "services/judger/judger.h"

#include <cmath>
#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/reasoner/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::judger {
namespace {

using ::clasp::testing::SceneBuilder;
using ::clasp::testing::StatusIs;
using ::clasp::testing::SyntheticObject;
using ::testing::HasSubstr;
constexpr double kPi = std::numbers::pi;

SyntheticObject Banana(Eigen::Vector2d c, double yaw) {
  SyntheticObject o;
  o.cls = ObjectClass::kBanana;
  o.footprint_B = testing::Transform(testing::EllipseFootprint(0.16, 0.035), c, yaw);
  o.height_m = 0.03;
  o.colour_rgb = {230, 210, 40};
  return o;
}

SyntheticObject Block(Eigen::Vector2d c, double yaw) {
  SyntheticObject o;
  o.cls = ObjectClass::kCuboid;
  o.footprint_B = testing::Transform(testing::RectangleFootprint(0.05, 0.03), c, yaw);
  o.height_m = 0.03;
  o.colour_rgb = {40, 80, 220};
  return o;
}

// Before: banana at (0.3, 0) and a block; zones for toys and blocks.
Scene MakeScene(const std::vector<SyntheticObject>& objects) {
  SceneBuilder b;
  for (const SyntheticObject& o : objects) b.Add(o);
  b.AddZone(Category::kToys, {0.18, 0.20}, {0.12, 0.12});
  b.AddZone(Category::kBlocks, {0.42, 0.20}, {0.12, 0.12});
  return b.Build();
}

// A grasp across the banana, `offset_m` along its axis from the middle, in the before image.
GraspDecision GraspOn(const Scene& s, double offset_m) {
  const auto px = [&](double x, double y) {
    return *ProjectToPixel(s.camera.intrinsics,
                           s.camera.X_BC.inverse() * Eigen::Vector3d(x, y, 0.03));
  };
  GraspDecision d;
  d.target_id = 1;
  d.target_class = ObjectClass::kBanana;
  d.grasp.p1_px = px(0.3 + offset_m, -0.017);
  d.grasp.p2_px = px(0.3 + offset_m, 0.017);
  d.width_m = 0.034;
  d.category = Category::kToys;
  d.zone = "toys";
  return d;
}

TEST(Judger, MovedAndRotatedNeedsAShiftTowardTheCentreOfMass) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0), Block({0.3, -0.15}, 0.3)});
  // The grasp was 4 cm off the middle; the banana slid 2 cm along the jaw axis and turned 14 deg.
  const Scene after = MakeScene({Banana({0.3, 0.02}, 14 * kPi / 180), Block({0.3, -0.15}, 0.3)});
  JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = GraspOn(before, 0.04);
  in.final_opening_m = 0.0;
  JudgeEvidence ev;
  auto j = Judge(in, {}, &ev);
  ASSERT_TRUE(j.ok()) << j.status();
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_FALSE(j->placed_in_correct_zone);
  EXPECT_NEAR(std::abs(ev.along_jaw_m), 0.02, 0.004);
  EXPECT_NEAR(std::abs(ev.rotation_rad), 14 * kPi / 180, 3 * kPi / 180);
  EXPECT_NEAR(ev.contact_offset_m, 0.04, 0.004);
  // The shift points from the grasp centre toward the centre of mass (-x in base), bounded.
  EXPECT_NEAR(j->correction.shift_m.norm(), 0.02, 1e-9);
  EXPECT_LT(j->correction.shift_m.x(), -0.019);
  const Eigen::Vector2d to_com = before.objects[0].centroid_px - in.decision.grasp.center_px();
  EXPECT_GT(j->correction.shift_px.normalized().dot(to_com.normalized()), 0.99);
  EXPECT_NEAR(std::abs(j->correction.rotate_rad), 14 * kPi / 180, 3 * kPi / 180);
  EXPECT_GT(j->correction.width_change_m, 0.0);  // the jaws closed on nothing
  EXPECT_THAT(j->rationale, HasSubstr("moved 2."));
  EXPECT_THAT(j->rationale, HasSubstr("along the jaw axis"));
  EXPECT_THAT(j->rationale, HasSubstr("off its centre of mass; shift 2.0 cm toward it"));
}

TEST(Judger, UnmovedCentredGraspSuggestsRotation) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0)});
  JudgeInput in;
  in.before = &before;
  in.after = &before;
  in.decision = GraspOn(before, 0.0);
  auto j = Judge(in);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_LT(j->correction.shift_m.norm(), 0.004);
  EXPECT_GT(std::abs(j->correction.rotate_rad), 0.1);
  EXPECT_THAT(j->rationale, HasSubstr("did not move"));
}

TEST(Judger, RemovedWhenTheTargetIsGone) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0), Block({0.3, -0.15}, 0.3)});
  const Scene after = MakeScene({Block({0.3, -0.15}, 0.3)});
  JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = GraspOn(before, 0.0);
  in.final_opening_m = 0.033;
  auto j = Judge(in);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kObjectRemoved);
  EXPECT_THAT(j->rationale, HasSubstr("no longer visible"));
  EXPECT_THAT(j->rationale, HasSubstr("may hold it"));
}

TEST(Judger, SuccessWhenPlacedInTheRightZone) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0), Block({0.3, -0.15}, 0.3)});
  const Scene after = MakeScene({Banana({0.18, 0.20}, 0.2), Block({0.3, -0.15}, 0.3)});
  JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = GraspOn(before, 0.0);
  JudgeEvidence ev;
  auto j = Judge(in, {}, &ev);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kSuccess) << j->rationale;
  EXPECT_TRUE(j->placed_in_correct_zone);
  // Footprint 0.16 x 0.035 ellipse (0.0044 m^2) in a 0.12 x 0.12 zone (0.0144 m^2): the part
  // outside the zone counts against the IoU.
  EXPECT_GT(j->placement_iou, 0.15);
  EXPECT_LT(j->placement_iou, 0.35);
  EXPECT_GT(ev.zone_coverage, 0.5);
  EXPECT_THAT(j->rationale, HasSubstr("toys zone"));
}

TEST(Judger, WrongZoneNeedsAdjustment) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0)});
  const Scene after = MakeScene({Banana({0.42, 0.20}, 0.0)});
  JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = GraspOn(before, 0.0);
  auto j = Judge(in);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_THAT(j->rationale, HasSubstr("landed in the blocks zone"));
}

TEST(Judger, MatchesTheTargetByAppearanceNotOrder) {
  // After the attempt the instance order and ids changed; the banana must still be found.
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0), Block({0.3, -0.15}, 0.3)});
  Scene after = MakeScene({Block({0.3, -0.15}, 0.3), Banana({0.31, 0.0}, 0.1)});
  double cost = 0;
  EXPECT_EQ(MatchTarget(before, before.objects[0], after, 1.0, &cost), 1);
  EXPECT_EQ(MatchTarget(before, before.objects[1], after, 1.0, &cost), 0);
}

TEST(Judger, ValidatesItsInput) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0)});
  Scene other = before;
  other.camera.intrinsics.fx_px += 5.0;
  JudgeInput in;
  in.before = &before;
  in.after = &other;
  in.decision = GraspOn(before, 0.0);
  EXPECT_THAT(Judge(in), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("after.camera")));
  in.after = &before;
  in.decision.target_id = 42;
  EXPECT_THAT(Judge(in),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("decision.target_id 42")));
  in.after = nullptr;
  EXPECT_THAT(Judge(in), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("after")));
}

}  // namespace
}  // namespace clasp::judger
