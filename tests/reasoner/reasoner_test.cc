// The Reasoner facade with the analytic backend, and one closed loop with the judger:
// reason -> (failed attempt) -> judge -> remember -> reason again.
#include "services/reasoner/reasoner.h"

#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/judger/judger.h"
#include "services/reasoner/constraint_predicates.h"
#include "tests/reasoner/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::reasoner {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

testing::SyntheticObject Banana(Eigen::Vector2d c, double yaw) {
  testing::SyntheticObject o;
  o.cls = ObjectClass::kBanana;
  o.footprint_B = testing::Transform(testing::EllipseFootprint(0.16, 0.035), c, yaw);
  o.height_m = 0.03;
  o.colour_rgb = {230, 210, 40};
  return o;
}

Scene BananaScene(Eigen::Vector2d c, double yaw) {
  testing::SceneBuilder b;
  b.Add(Banana(c, yaw));
  b.AddZone(Category::kToys, {0.15, 0.22}, {0.1, 0.1});
  b.AddZone(Category::kTools, {0.45, 0.22}, {0.1, 0.1});
  return b.Build();
}

TEST(Reasoner, RejectsBadConfigAndRequests) {
  ReasonerConfig bad;
  bad.gripper.min_object_width_m = 0.06;
  EXPECT_THAT(Reasoner::Create(bad), StatusIs(absl::StatusCode::kInvalidArgument,
                                              HasSubstr("gripper.min_object_width_m")));
  bad = ReasonerConfig{};
  bad.weights.torque = -1;
  EXPECT_THAT(Reasoner::Create(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("weights.torque")));
  auto r = Reasoner::Create(ReasonerConfig{});
  ASSERT_TRUE(r.ok());
  Scene empty;
  empty.camera = testing::TopDownCamera();
  EXPECT_THAT((*r)->Reason(empty, 1, "pick", FeedbackMemory{}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scene.objects")));
  const Scene s = BananaScene({0.3, 0.0}, 0.2);
  EXPECT_THAT((*r)->Reason(s, 7, "pick", FeedbackMemory{}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("target_id 7")));
  ReasonOptions late;
  late.deadline = absl::Now() - absl::Seconds(1);
  EXPECT_THAT((*r)->Reason(s, 1, "pick", FeedbackMemory{}, late),
              StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("deadline")));
}

TEST(Reasoner, DecidesAndStreamsCandidates) {
  auto r = Reasoner::Create(ReasonerConfig{});
  ASSERT_TRUE(r.ok());
  const Scene s = BananaScene({0.3, 0.0}, 0.2);
  int events = 0;
  double best = 1e9;
  auto d = (*r)->ReasonStream(s, 1, "put the banana away", FeedbackMemory{}, {},
                              [&](const ReasonEvent& e) {
                                EXPECT_EQ(e.kind, ReasonEvent::Kind::kCandidate);
                                ++events;
                                best = std::min(best, e.candidate.terms.total);
                                return true;
                              });
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_GT(events, 10);
  EXPECT_DOUBLE_EQ(d->energy, best);
  EXPECT_EQ(d->zone, "toys");
  EXPECT_EQ(d->category, Category::kToys);
  EXPECT_EQ(d->target_class, ObjectClass::kBanana);
  EXPECT_LE(static_cast<int>(d->alternatives.size()), ReasonerConfig{}.sampler.top_k);
  EXPECT_FALSE(d->alternatives.empty());
  auto plain = (*r)->Reason(s, 1, "put the banana away", FeedbackMemory{});
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(plain->grasp.p1_px, d->grasp.p1_px);
}

TEST(Reasoner, ZoneNamedInTheInstructionWins) {
  auto r = Reasoner::Create(ReasonerConfig{});
  ASSERT_TRUE(r.ok());
  auto d = (*r)->Reason(BananaScene({0.3, 0.0}, 0.2), 1, "put the banana in the tools zone",
                        FeedbackMemory{});
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->zone, "tools");
  EXPECT_EQ(d->category, Category::kTools);
  EXPECT_THAT(d->rationale, HasSubstr("instruction names the tools zone"));
}

TEST(Reasoner, ClosedLoopWithTheJudgerShiftsTowardTheCentreOfMass) {
  const ReasonerConfig cfg;
  auto r = Reasoner::Create(cfg);
  ASSERT_TRUE(r.ok());
  const Scene before = BananaScene({0.3, 0.0}, 0.0);
  auto view = BuildTargetView(before, 1);
  ASSERT_TRUE(view.ok());
  // An executed grasp 4 cm off the middle (as a poor first choice would be).
  PlanRequest off;
  PoseBias want;
  want.center_px = view->frame.centroid_px + 0.04 / view->metres_per_px * view->frame.axis();
  want.angle_rad = FoldAngle(view->frame.axis_rad + std::numbers::pi / 2);
  off.bias = want;
  auto executed = PlanAnalytic(*view, cfg, off);
  ASSERT_TRUE(executed.ok());
  // The banana slid 1.5 cm and turned 10 degrees; still on the table.
  const Scene after = BananaScene({0.29, 0.012}, 0.17);
  judger::JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = *executed;
  in.final_opening_m = 0.0;
  auto j = judger::Judge(in);
  ASSERT_TRUE(j.ok()) << j.status();
  ASSERT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  FeedbackMemory memory;
  ASSERT_TRUE(memory.Record(before, *executed, *j).ok());

  auto next = (*r)->Reason(after, 1, "put the banana away", memory);
  ASSERT_TRUE(next.ok()) << next.status();
  auto after_view = BuildTargetView(after, 1);
  ASSERT_TRUE(after_view.ok());
  EXPECT_TRUE(CheckDecision(*after_view, *next, cfg).empty());
  // Compare offsets from the centre of mass in each scene's object frame, in metres.
  const double was =
      (executed->grasp.center_px() - view->frame.centroid_px).norm() * view->metres_per_px;
  const double now =
      (next->grasp.center_px() - after_view->frame.centroid_px).norm() * after_view->metres_per_px;
  EXPECT_LT(now, was - 0.01) << next->rationale;
  EXPECT_THAT(next->rationale, HasSubstr("correction: shift 2.0 cm"));
}

}  // namespace
}  // namespace clasp::reasoner
