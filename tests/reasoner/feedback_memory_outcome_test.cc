// Issue 11: the feedback memory keeps the arm's execution outcome with the verdict, and after a
// slip or a close on nothing that came without a shift (a judger that did not react to it)
// it records one toward the target's centroid, so that the heuristic's next grasp moves there.

#include <cmath>
#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/reasoner/analytic_planner.h"
#include "services/reasoner/feedback_memory.h"
#include "tests/reasoner/synthetic_scene.h"

namespace clasp::reasoner {
namespace {

using ::clasp::testing::SceneBuilder;
using ::clasp::testing::SyntheticObject;
using ::testing::HasSubstr;
constexpr double kPi = std::numbers::pi;

Scene Banana() {
  SyntheticObject o;
  o.cls = ObjectClass::kBanana;
  o.footprint_B = testing::Transform(testing::EllipseFootprint(0.16, 0.035), {0.3, 0.0}, 0.0);
  o.height_m = 0.03;
  o.colour_rgb = {230, 210, 40};
  SceneBuilder b;
  b.Add(o);
  return b.Build();
}

// A grasp across the banana `offset_m` along its axis from its centroid.
absl::StatusOr<GraspDecision> GraspOff(const TargetView& view, double offset_m) {
  PlanRequest near;
  PoseBias want;
  want.center_px = view.frame.centroid_px + offset_m / view.metres_per_px * view.frame.axis();
  want.angle_rad = FoldAngle(view.frame.axis_rad + kPi / 2);
  near.bias = want;
  ReasonerConfig strong;
  strong.heuristic.bias_weight = 10.0;
  return PlanAnalytic(view, strong, near);
}

TEST(FeedbackMemoryOutcome, ASlipWithoutAShiftRecordsOneTowardTheCentroid) {
  const Scene s = Banana();
  absl::StatusOr<TargetView> view = BuildTargetView(s, 1);
  ASSERT_TRUE(view.ok()) << view.status();
  absl::StatusOr<GraspDecision> failed = GraspOff(*view, 0.05);
  ASSERT_TRUE(failed.ok()) << failed.status();
  const Eigen::Vector2d com = view->frame.centroid_px;
  const double failed_off_m = (failed->grasp.center_px() - com).norm() * view->metres_per_px;
  ASSERT_GT(failed_off_m, 0.035);

  // A VLM judge's verdict: it saw the banana fallen back, gave no shift.
  Judgement j;
  j.verdict = Verdict::kAdjustmentNeeded;
  j.rationale = "the banana fell back onto the table";
  j.execution_outcome = ExecutionOutcome::kSlippedInTransport;
  FeedbackMemory memory;
  ASSERT_TRUE(memory.Record(s, *failed, j).ok());
  const FailedAttempt& a = memory.attempts()[0];
  EXPECT_EQ(a.judgement.execution_outcome, ExecutionOutcome::kSlippedInTransport);
  // The shift points at the centroid and is bounded by kOutcomeShiftMax_m.
  const Eigen::Vector2d shift = a.judgement.correction.shift_px;
  EXPECT_NEAR(shift.norm() * view->metres_per_px, kOutcomeShiftMax_m, 1e-9);
  EXPECT_GT(shift.normalized().dot((com - failed->grasp.center_px()).normalized()), 0.999);
  EXPECT_THAT(memory.Describe(), HasSubstr("ADJUSTMENT_NEEDED (execution outcome: slipped in "
                                           "transport): the banana fell back"));

  // The heuristic's next grasp moves toward the centre of mass by the shift.
  const ReasonerConfig cfg;
  const PoseBias corrected = CorrectedPose(a, *view, cfg.heuristic);
  PlanRequest next;
  next.bias = corrected;
  for (const ImageGrasp& g : FeedbackMemory::MapInto(a, *view)) next.forbidden.push_back(g);
  absl::StatusOr<GraspDecision> d = PlanAnalytic(*view, cfg, next);
  ASSERT_TRUE(d.ok()) << d.status();
  const double new_off_m = (d->grasp.center_px() - com).norm() * view->metres_per_px;
  EXPECT_LT(new_off_m, failed_off_m - 0.01) << d->rationale;
}

TEST(FeedbackMemoryOutcome, TheJudgersOwnShiftAndOtherOutcomesAreKept) {
  const Scene s = Banana();
  absl::StatusOr<TargetView> view = BuildTargetView(s, 1);
  ASSERT_TRUE(view.ok());
  absl::StatusOr<GraspDecision> failed = GraspOff(*view, 0.05);
  ASSERT_TRUE(failed.ok());
  FeedbackMemory memory;
  // The judger's shift stands.
  Judgement with_shift;
  with_shift.execution_outcome = ExecutionOutcome::kClosedOnNothing;
  with_shift.correction.shift_px = Eigen::Vector2d(3.0, 0.0);
  ASSERT_TRUE(memory.Record(s, *failed, with_shift).ok());
  EXPECT_EQ(memory.attempts()[0].judgement.correction.shift_px, Eigen::Vector2d(3.0, 0.0));
  // A blocked release or a completed motion says nothing about where to grasp.
  for (ExecutionOutcome o : {ExecutionOutcome::kReleaseBlocked, ExecutionOutcome::kCompleted,
                             ExecutionOutcome::kUnspecified}) {
    Judgement j;
    j.execution_outcome = o;
    ASSERT_TRUE(memory.Record(s, *failed, j).ok());
    EXPECT_EQ(memory.attempts().back().judgement.correction.shift_px, Eigen::Vector2d::Zero());
  }
  EXPECT_THAT(memory.Describe(), HasSubstr("(execution outcome: release blocked)"));
}

}  // namespace
}  // namespace clasp::reasoner
