#include "services/judger/judger.h"

#include <cmath>
#include <numbers>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/judger/vlm_judger.h"
#include "tests/reasoner/fake_openai_server.h"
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
  // An empty before scene names its objects; an empty after scene is a valid observation.
  Scene empty = before;
  empty.objects.clear();
  in.before = &empty;
  in.after = &before;
  in.decision.target_id = 1;
  EXPECT_THAT(Judge(in),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("before.objects is empty")));
  in.before = &before;
  in.after = &empty;
  const auto removed = Judge(in);
  ASSERT_TRUE(removed.ok()) << removed.status();
  EXPECT_EQ(removed->verdict, Verdict::kObjectRemoved);
}

}  // namespace
}  // namespace clasp::judger

namespace clasp::judger {
namespace {

// Random synthetic attempts with known outcomes: the verdict must match the outcome.
TEST(Judger, VerdictAccuracyOnRandomSyntheticAttempts) {
  std::mt19937 rng(300);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const ObjectClass classes[] = {ObjectClass::kBanana, ObjectClass::kCuboid, ObjectClass::kHammer,
                                 ObjectClass::kDuck, ObjectClass::kCylinder};
  struct Placed {
    testing::SyntheticObject obj;
    Eigen::Vector2d c;
    double yaw;
  };
  const auto make = [](ObjectClass cls, Eigen::Vector2d c, double yaw, double len, double wid,
                       cv::Vec3b colour) {
    testing::SyntheticObject o;
    o.cls = cls;
    o.footprint_B = testing::Transform(testing::EllipseFootprint(len, wid), c, yaw);
    o.height_m = 0.03;
    o.colour_rgb = colour;
    return o;
  };
  const auto with_zones = [](testing::SceneBuilder& b) {
    b.AddZone(Category::kToys, {0.12, 0.21}, {0.16, 0.14});
    b.AddZone(Category::kBlocks, {0.30, 0.21}, {0.16, 0.14});
    b.AddZone(Category::kTools, {0.48, 0.21}, {0.16, 0.14});
  };
  constexpr int kAttempts = 300;
  int correct = 0;
  for (int i = 0; i < kAttempts; ++i) {
    // 1-3 objects in a row along x, away from the zones (y < 0.06).
    const int n = 1 + static_cast<int>(rng() % 3);
    std::vector<Placed> objs;
    std::vector<double> lens, wids;
    std::vector<ObjectClass> cls;
    std::vector<cv::Vec3b> cols;
    for (int k = 0; k < n; ++k) {
      cls.push_back(classes[rng() % 5]);
      lens.push_back(0.05 + 0.06 * u(rng));
      wids.push_back(0.025 + 0.015 * u(rng));
      cols.push_back(cv::Vec3b(static_cast<uchar>(rng() % 256), static_cast<uchar>(rng() % 256),
                               static_cast<uchar>(rng() % 256)));
      const Eigen::Vector2d c(0.12 + 0.16 * k + 0.03 * u(rng), -0.15 + 0.12 * u(rng));
      objs.push_back({make(cls[k], c, 0, lens[k], wids[k], cols[k]), c, 3.0 * u(rng)});
      objs.back().obj = make(cls[k], c, objs.back().yaw, lens[k], wids[k], cols[k]);
    }
    testing::SceneBuilder bb;
    with_zones(bb);
    for (const Placed& p : objs) bb.Add(p.obj);
    const Scene before = bb.Build();

    // Outcome for object 1.
    const int outcome = static_cast<int>(rng() % 5);  // 0 removed 1 placed 2 wrong 3 moved 4 same
    const Category cat = CategoryOf(cls[0]);
    const double zone_x[] = {0.0, 0.12, 0.30, 0.48};
    testing::SceneBuilder ab;
    with_zones(ab);
    std::vector<testing::SyntheticObject> after_objs;
    for (int k = 1; k < n; ++k) after_objs.push_back(objs[k].obj);
    Verdict expected = Verdict::kAdjustmentNeeded;
    if (outcome == 0) {
      expected = Verdict::kObjectRemoved;
    } else {
      Eigen::Vector2d c = objs[0].c;
      double yaw = objs[0].yaw;
      if (outcome == 1 || outcome == 2) {
        int z = static_cast<int>(cat);
        if (outcome == 2) z = 1 + (z % 3);
        c = Eigen::Vector2d(zone_x[z] + 0.01 * (u(rng) - 0.5), 0.21 + 0.01 * (u(rng) - 0.5));
        yaw = (u(rng) - 0.5) * 0.4;  // roughly along x: fits the 0.16 m zone
        expected = outcome == 1 ? Verdict::kSuccess : Verdict::kAdjustmentNeeded;
      } else if (outcome == 3) {
        c += Eigen::Vector2d(0.02 * (u(rng) - 0.5), 0.02 * (u(rng) - 0.5));
        yaw += 0.3 * (u(rng) - 0.5);
      }
      // Shuffle: the target is not always first after the attempt.
      auto moved = make(cls[0], c, yaw, lens[0], wids[0], cols[0]);
      after_objs.insert(after_objs.begin() + static_cast<long>(rng() % (after_objs.size() + 1)),
                        moved);
    }
    for (const auto& o : after_objs) ab.Add(o);
    const Scene after = ab.Build();

    JudgeInput in;
    in.before = &before;
    in.after = &after;
    in.decision.target_id = 1;
    in.decision.target_class = cls[0];
    in.decision.category = cat;
    in.decision.zone = CategoryName(cat);
    in.decision.grasp.p1_px = before.objects[0].centroid_px - Eigen::Vector2d(5, 0);
    in.decision.grasp.p2_px = before.objects[0].centroid_px + Eigen::Vector2d(5, 0);
    auto j = Judge(in);
    ASSERT_TRUE(j.ok()) << j.status();
    if (j->verdict == expected) {
      ++correct;
    } else {
      ADD_FAILURE() << "attempt " << i << " outcome " << outcome << ": got "
                    << VerdictName(j->verdict) << ", expected " << VerdictName(expected) << ": "
                    << j->rationale;
    }
  }
  std::printf("verdict accuracy on %d synthetic attempts: %.1f%%\n", kAttempts,
              100.0 * correct / kAttempts);
  EXPECT_GE(correct, kAttempts * 97 / 100);
}

}  // namespace
}  // namespace clasp::judger

namespace clasp::judger {
namespace {

using ::clasp::testing::ChatEnvelope;
using ::clasp::testing::FakeOpenAiServer;

class VlmJudgerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    before_ = MakeScene({Banana({0.3, 0.0}, 0.0)});
    after_ = MakeScene({Banana({0.3, 0.02}, 0.2)});
    input_.before = &before_;
    input_.after = &after_;
    input_.decision = GraspOn(before_, 0.04);
    cfg_.base_url = server_.base_url();
    cfg_.max_retries = 0;
    cfg_.api_key_env = "";
  }
  FakeOpenAiServer server_;
  Scene before_, after_;
  JudgeInput input_;
  vlm::ChatConfig cfg_;
};

TEST_F(VlmJudgerTest, AcceptsAValidVerdictAndBoundsItsCorrection) {
  server_.Push({200, ChatEnvelope("```json\n{\"verdict\": \"ADJUSTMENT_NEEDED\", \"rationale\": "
                                  "\"slid along the jaws\", \"shift_px\": [-80, 0], "
                                  "\"rotate_rad\": 2.0}\n```")});
  vlm::ChatClient client(cfg_);
  auto j = JudgeWithVlm(input_, {}, client, {});
  ASSERT_TRUE(j.ok()) << j.status();
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_EQ(j->rationale, "slid along the jaws");
  EXPECT_NEAR(j->correction.shift_m.norm(), 0.02, 1e-6);
  EXPECT_NEAR(j->correction.rotate_rad, 0.5, 1e-12);
  const auto reqs = server_.requests();
  ASSERT_EQ(reqs.size(), 1u);
  EXPECT_THAT(reqs[0].body, HasSubstr("BEFORE, then AFTER"));
  EXPECT_THAT(reqs[0].body, HasSubstr("data:image/png;base64,"));
}

TEST_F(VlmJudgerTest, InvalidReplyOrDeadEndpointFallsBackToTheGeometry) {
  server_.Push({200, ChatEnvelope("{\"verdict\": \"MAYBE\", \"rationale\": \"?\"}")});
  server_.Push({500, "{}"});
  vlm::ChatClient client(cfg_);
  for (const char* why : {"\"verdict\" must be", "HTTP 500"}) {
    auto j = JudgeWithVlm(input_, {}, client, {});
    ASSERT_TRUE(j.ok()) << j.status();
    EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
    EXPECT_THAT(j->rationale, HasSubstr("VLM judge fallback"));
    EXPECT_THAT(j->rationale, HasSubstr(why));
  }
  EXPECT_THAT(VerdictFromJson("{\"verdict\": \"SUCCESS\", \"rationale\": \"ok\", "
                              "\"rotate_rad\": \"x\"}"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"rotate_rad\"")));
}

}  // namespace
}  // namespace clasp::judger

// Issue 11: the controller's execution outcome is judged with the scenes.
namespace clasp::judger {
namespace {

TEST(JudgerOutcome, ASlipIsDiagnosedAndAsksForAGraspNearerTheCentreOfMass) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0), Block({0.3, -0.15}, 0.3)});
  // Dropped on the way: it lies 3 cm from where it was, turned 20 deg.
  const Scene after = MakeScene({Banana({0.27, 0.01}, 20 * kPi / 180), Block({0.3, -0.15}, 0.3)});
  JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = GraspOn(before, 0.002);  // 2 mm off the middle: a held grasp needs no shift
  in.final_opening_m = 0.0;              // the jaws ended closed: the object fell out
  in.execution_outcome = ExecutionOutcome::kSlippedInTransport;
  in.execution_message = "PHASE_TRANSPORT: slipped: the object fell out";
  JudgeEvidence ev;
  auto j = Judge(in, {}, &ev);
  ASSERT_TRUE(j.ok()) << j.status();
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_EQ(j->execution_outcome, ExecutionOutcome::kSlippedInTransport);
  EXPECT_THAT(j->rationale,
              ::testing::StartsWith("execution outcome: slipped in transport (PHASE_TRANSPORT: "
                                    "slipped: the object fell out); "));
  EXPECT_THAT(j->rationale, HasSubstr("it slipped out of the jaws during transport"));
  EXPECT_THAT(j->rationale, ::testing::Not(HasSubstr("on nothing")));
  // A slip is not a miss: no wider opening; the shift removes even a 2 mm offset.
  EXPECT_DOUBLE_EQ(j->correction.width_change_m, 0.0);
  EXPECT_NEAR(ev.contact_offset_m, 0.002, 0.001);
  EXPECT_NEAR(j->correction.shift_m.norm(), ev.contact_offset_m, 1e-9);
  const Eigen::Vector2d to_com = before.objects[0].centroid_px - in.decision.grasp.center_px();
  EXPECT_GT(j->correction.shift_px.normalized().dot(to_com.normalized()), 0.99);

  // The same scenes without the outcome: the 2 mm offset is left alone.
  in.execution_outcome = ExecutionOutcome::kUnspecified;
  auto plain = Judge(in, {}, &ev);
  ASSERT_TRUE(plain.ok());
  EXPECT_LT(plain->correction.shift_m.norm(), 1e-9);
  EXPECT_THAT(plain->rationale, ::testing::Not(HasSubstr("execution outcome")));
}

TEST(JudgerOutcome, ClosedOnNothingIsAMissWhateverTheOpening) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0)});
  JudgeInput in;
  in.before = &before;
  in.after = &before;
  in.decision = GraspOn(before, 0.03);
  in.final_opening_m = 0.015;  // above the 1 cm closed opening
  in.execution_outcome = ExecutionOutcome::kClosedOnNothing;
  auto j = Judge(in);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_GT(j->correction.width_change_m, 0.0);
  EXPECT_GT(j->correction.shift_m.norm(), 0.019);
  EXPECT_THAT(j->rationale, ::testing::StartsWith("execution outcome: closed on nothing; "));
  EXPECT_THAT(j->rationale, HasSubstr("on nothing"));
}

TEST(JudgerOutcome, ARemovedTargetIsExplainedByTheOutcome) {
  const Scene before = MakeScene({Banana({0.3, 0.0}, 0.0), Block({0.3, -0.15}, 0.3)});
  const Scene after = MakeScene({Block({0.3, -0.15}, 0.3)});
  JudgeInput in;
  in.before = &before;
  in.after = &after;
  in.decision = GraspOn(before, 0.0);
  in.final_opening_m = 0.033;
  in.execution_outcome = ExecutionOutcome::kSlippedInLift;
  auto j = Judge(in);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kObjectRemoved);
  EXPECT_THAT(j->rationale, HasSubstr("slipped out of the jaws on the way"));
  EXPECT_THAT(j->rationale, ::testing::Not(HasSubstr("may hold it")));
  in.execution_outcome = ExecutionOutcome::kReleaseBlocked;
  j = Judge(in);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->verdict, Verdict::kObjectRemoved);
  EXPECT_EQ(j->execution_outcome, ExecutionOutcome::kReleaseBlocked);
  EXPECT_THAT(j->rationale, HasSubstr("the release was blocked, so the gripper may still hold it"));
}

TEST_F(VlmJudgerTest, ThePromptCarriesTheExecutionOutcome) {
  server_.Push({200, ChatEnvelope("{\"verdict\": \"ADJUSTMENT_NEEDED\", \"rationale\": "
                                  "\"dropped\"}")});
  input_.execution_outcome = ExecutionOutcome::kSlippedInTransport;
  vlm::ChatClient client(cfg_);
  auto j = JudgeWithVlm(input_, {}, client, {});
  ASSERT_TRUE(j.ok()) << j.status();
  EXPECT_EQ(j->execution_outcome, ExecutionOutcome::kSlippedInTransport);
  const auto reqs = server_.requests();
  ASSERT_EQ(reqs.size(), 1u);
  EXPECT_THAT(reqs[0].body, HasSubstr("execution outcome: slipped in transport"));
}

}  // namespace
}  // namespace clasp::judger
