// clasp-eval's harness: success comes from the simulator's ground truth, not from the loop's
// verdicts. A deliberately bad grasp is a failure; a planted false placement claim and a
// planted false judger verdict show up in the claimed-vs-truth tally and the confusion
// matrix; trials are reproducible.

#include <memory>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/data_files.h"
#include "tests/status_matchers.h"
#include "tools/eval/eval_experiments.h"
#include "tools/eval/eval_harness.h"
#include "tools/eval/eval_report.h"

namespace clasp::eval {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

class EvalHarnessTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    absl::StatusOr<std::string> model =
        ResolveDataFileFlag("", "--perception_model", CLASP_PERCEPTION_MODEL_NAME);
    ASSERT_TRUE(model.ok()) << model.status();
    HarnessOptions options;
    options.sessions = 2;
    options.perception_model = *model;
    absl::StatusOr<std::unique_ptr<EvalHarness>> h = EvalHarness::Start(options);
    ASSERT_TRUE(h.ok()) << h.status();
    harness_ = h->release();
  }
  static void TearDownTestSuite() {
    delete harness_;
    harness_ = nullptr;
  }

  // A lone cuboid: nothing for a displaced grasp to hit by accident. Oracle perception, so
  // that these checks of the scoring do not move with the classifier's training.
  static TrialSpec LoneCuboid(int max_attempts) {
    TrialSpec s;
    s.oracle_perception = true;
    s.experiment = "faults";
    s.config = "P+R+H+J";
    s.scene_classes = {ObjectClass::kCuboid};
    s.seed = 4242;
    s.max_attempts = max_attempts;
    return s;
  }

  static EvalHarness* harness_;
};
EvalHarness* EvalHarnessTest::harness_ = nullptr;

TEST_F(EvalHarnessTest, UnfaultedTrialSucceedsByGroundTruth) {
  absl::StatusOr<TrialResult> r = harness_->Run(LoneCuboid(1));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->error, "");
  EXPECT_TRUE(r->truth_success);
  EXPECT_TRUE(r->claimed_success);
  EXPECT_GT(r->iou, 0.0);
  EXPECT_EQ(r->chosen_zone, "blocks");
  ASSERT_FALSE(r->attempts.empty());
  EXPECT_TRUE(r->attempts[0].truth_known);
  EXPECT_TRUE(r->attempts[0].truth.in_correct_zone);
  EXPECT_TRUE(r->success_within[0]);
}

TEST_F(EvalHarnessTest, BadGraspIsAFailure) {
  TrialSpec s = LoneCuboid(1);
  s.faults = {Fault::kBadGrasp};
  absl::StatusOr<TrialResult> r = harness_->Run(s);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->truth_success);
  EXPECT_FALSE(r->claimed_success);
  EXPECT_EQ(r->objects_placed, 0);
  EXPECT_FALSE(r->success_within[0]);
  EXPECT_DOUBLE_EQ(SuccessRate({*r}), 0.0);
}

TEST_F(EvalHarnessTest, PlantedPlacementClaimShowsInClaimedVsTruth) {
  TrialSpec s = LoneCuboid(1);
  s.faults = {Fault::kBadGrasp, Fault::kPlantedPlacement};
  absl::StatusOr<TrialResult> r = harness_->Run(s);
  ASSERT_TRUE(r.ok()) << r.status();
  // The loop believed its (lying) perception; the simulator says the cuboid never moved in.
  EXPECT_TRUE(r->claimed_success);
  EXPECT_FALSE(r->truth_success);
  const ClaimTally tally = TallyClaims({*r});
  EXPECT_EQ(tally.claimed_success, 1);
  EXPECT_EQ(tally.claimed_not_true, 1);
  EXPECT_DOUBLE_EQ(tally.FalseSuccessRate(), 1.0);
  const Confusion c = JudgerConfusion({*r});
  EXPECT_EQ(c.counts[1][0], 1);  // not placed, loop said placed
  ReportInput in;
  in.trials = {*r};
  EXPECT_THAT(RenderMarkdown(in), HasSubstr("| faults | P+R+H+J | 1 | 0.0% | 1 | 1 | 100.0% |"));
}

TEST_F(EvalHarnessTest, PlantedJudgerVerdictShowsInConfusionMatrix) {
  TrialSpec s = LoneCuboid(2);
  s.faults = {Fault::kBadGrasp, Fault::kPlantedVerdict};
  absl::StatusOr<TrialResult> r = harness_->Run(s);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->truth_success);
  const Confusion c = JudgerConfusion({*r});
  // Both attempts: the cuboid stayed on the table, the planted judger said SUCCESS.
  EXPECT_EQ(c.counts[1][1], 2);
  EXPECT_EQ(c.Total(), 2);
}

TEST_F(EvalHarnessTest, TrialsAreReproducible) {
  TrialSpec s;
  s.experiment = "ablation";
  s.config = "P+R+H+J";
  s.seed = 7;
  s.scene_classes = ClutterScene(ObjectClass::kHammer, s.seed);
  EXPECT_EQ(s.scene_classes, ClutterScene(ObjectClass::kHammer, 7));
  std::vector<TrialResult> r = RunTrials(*harness_, {s, s}, 2, false);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r[0].error, r[1].error);
  EXPECT_EQ(r[0].truth_success, r[1].truth_success);
  EXPECT_EQ(r[0].attempts_used, r[1].attempts_used);
  EXPECT_EQ(r[0].first_decision.grasp.p1_px, r[1].first_decision.grasp.p1_px);
  EXPECT_DOUBLE_EQ(r[0].iou, r[1].iou);
}

TEST_F(EvalHarnessTest, MalformedSpecsAreRejected) {
  TrialSpec s = LoneCuboid(1);
  s.scene_classes.clear();
  EXPECT_THAT(harness_->Run(s),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scene_classes")));
  s = LoneCuboid(0);
  EXPECT_THAT(harness_->Run(s),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_attempts")));
  s = LoneCuboid(1);
  s.method = Method::kVlm;
  EXPECT_THAT(harness_->Run(s), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("VLM")));
}

}  // namespace
}  // namespace clasp::eval
