// Issue 11: the executor names what each motion came to from the arm's own signals (finger
// gap, squeeze sensing, guard stops): completed, closed on nothing, slipped in lift or
// transport, release blocked, motion stopped. Scripted signals and a fake arm.

#include <atomic>
#include <map>
#include <optional>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/cell/cell.h"
#include "services/controller/executor.h"
#include "services/controller/motion_controller.h"
#include "tests/controller/fake_arm.h"
#include "tests/controller/planner_fixtures.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::controller::testing::FakeArm;
using ::clasp::controller::testing::TestCommand;
using ::clasp::controller::testing::TestConfig;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr absl::Duration kPeriod = absl::Milliseconds(200);
constexpr double kFingerMin = 0.015;  // robot::Wx250s().gripper.finger_min_m

ExecutorOptions BackendPaced() {
  ExecutorOptions o;
  o.pacing = ExecutorOptions::Pacing::kBackend;
  return o;
}

FakeArm::Options ArmOptions() {
  FakeArm::Options o;
  o.control_period = kPeriod;
  return o;
}

// Finished reports, in order.
struct Recorder {
  std::vector<PhaseReport> finished;
  PhaseCallback callback(std::function<void(const PhaseReport&)> also = {}) {
    return [this, also](const PhaseReport& r) {
      if (r.event == PhaseReport::Event::kFinished) finished.push_back(r);
      if (also) also(r);
    };
  }
  std::vector<PhaseKind> kinds() const {
    std::vector<PhaseKind> out;
    for (const PhaseReport& r : finished) out.push_back(r.kind);
    return out;
  }
  const PhaseReport* Find(PhaseKind kind) const {
    for (const PhaseReport& r : finished) {
      if (r.kind == kind) return &r;
    }
    return nullptr;
  }
};

MotionPlan Plan(const FakeArm& arm) {
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(kPeriod));
  EXPECT_THAT(plan, IsOk());
  return *std::move(plan);
}

TEST(SlipThresholdTest, DerivedFromThePadsSqueezeCompliance) {
  // 20 N on a 2e4 N/m pad compresses it 1 mm; twice that for the load's swing.
  const cell::Cell& cell = cell::DefaultCell();
  EXPECT_DOUBLE_EQ(DefaultSlipClosure_m(),
                   2.0 * cell.gripper.max_squeeze_force_n / cell.contact.pad_stiffness_n_m);
  EXPECT_NEAR(DefaultSlipClosure_m(), 0.002, 1e-12);
  ExecutorOptions o;
  EXPECT_DOUBLE_EQ(o.slip_closure_m, DefaultSlipClosure_m());
  o.slip_closure_m = 0.0;
  EXPECT_THAT(ValidateExecutorOptions(o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("slip_closure_m")));
}

// The decision on scripted signals, one phase at a time.
TEST(DecidePhaseOutcomeTest, NamesEachOutcomeFromTheSignals) {
  ExecutorOptions o;  // empty_grasp_margin_m 3 mm, slip_closure_m 2 mm
  const double close_f = 0.025;
  auto signals = [](PhaseKind kind, double min_f, double end_f) {
    PhaseSignals s;
    s.kind = kind;
    s.min_finger_position_m = min_f;
    s.end_finger_position_m = end_f;
    return s;
  };
  // CLOSE: at the stop (within the margin) grasped nothing; apart grasped something.
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kClose, 0.0155, 0.0155), false, 0.0, o),
            ExecutionOutcome::kClosedOnNothing);
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kClose, 0.020, 0.020), false, 0.0, o),
            ExecutionOutcome::kCompleted);
  // LIFT / TRANSPORT: closing within the pads' compliance is a steady grip.
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kLift, 0.0235, 0.024), true, close_f, o),
            ExecutionOutcome::kCompleted);
  // ... 3 mm further is a slip (the object turned or slid between the pads).
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kLift, 0.022, 0.022), true, close_f, o),
            ExecutionOutcome::kSlippedInLift);
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kTransport, 0.022, 0.022), true, close_f, o),
            ExecutionOutcome::kSlippedInTransport);
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kPlaceDescend, 0.022, 0.022), true, close_f, o),
            ExecutionOutcome::kSlippedInTransport);
  // ... and so is reaching the stop, even from a narrow grip (a 1.5 mm closure).
  ExecutorOptions fine = o;
  fine.empty_grasp_margin_m = 0.001;
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kTransport, 0.0158, 0.0158), true, 0.0173, fine),
            ExecutionOutcome::kSlippedInTransport);
  // The real arm's current sensing says closed empty.
  PhaseSignals sensed = signals(PhaseKind::kTransport, 0.0245, 0.0245);
  sensed.sensed_closed_empty = true;
  EXPECT_EQ(DecidePhaseOutcome(sensed, true, close_f, o), ExecutionOutcome::kSlippedInTransport);
  // Nothing held (an empty grasp, or a slip already reported): no slip check.
  EXPECT_EQ(DecidePhaseOutcome(signals(PhaseKind::kLift, kFingerMin, kFingerMin), false, 0.0, o),
            ExecutionOutcome::kCompleted);
  // Phases that neither lift nor carry are not checked for slip.
  EXPECT_EQ(
      DecidePhaseOutcome(signals(PhaseKind::kRetreat, kFingerMin, kFingerMin), true, close_f, o),
      ExecutionOutcome::kCompleted);
  // RELEASE: blocked unless the fingers arrived fully open.
  PhaseSignals release = signals(PhaseKind::kRelease, 0.025, 0.027);
  EXPECT_EQ(DecidePhaseOutcome(release, false, close_f, o), ExecutionOutcome::kReleaseBlocked);
  release.gripper_arrived = true;
  EXPECT_EQ(DecidePhaseOutcome(release, false, close_f, o), ExecutionOutcome::kCompleted);
  // A phase that did not finish: the guard's stop, else a failed motion.
  PhaseSignals cut = signals(PhaseKind::kTransport, 0.025, 0.025);
  cut.finished = false;
  EXPECT_EQ(DecidePhaseOutcome(cut, true, close_f, o), ExecutionOutcome::kMotionFailed);
  cut.guard_stopped = true;
  EXPECT_EQ(DecidePhaseOutcome(cut, true, close_f, o), ExecutionOutcome::kMotionStopped);
}

TEST(ExecutorOutcomeTest, AFullRunIsCompletedInEveryReport) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(0.04);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result = executor.Run(Plan(arm), rec.callback());
  ASSERT_THAT(result, IsOk());
  EXPECT_EQ(result->outcome, ExecutionOutcome::kCompleted);
  EXPECT_EQ(result->outcome_phase, PhaseKind::kUnspecified);
  EXPECT_TRUE(result->outcome_detail.empty());
  for (const PhaseReport& r : rec.finished) {
    EXPECT_TRUE(r.success) << PhaseName(r.kind) << ": " << r.detail;
    EXPECT_EQ(r.outcome, ExecutionOutcome::kCompleted) << PhaseName(r.kind);
  }
  // From CLOSE on, every report carries where CLOSE left the fingers.
  const PhaseReport* transport = rec.Find(PhaseKind::kTransport);
  ASSERT_NE(transport, nullptr);
  EXPECT_NEAR(transport->close_finger_position_m, 0.02, 1e-9);
}

TEST(ExecutorOutcomeTest, ClosingOnNothingIsNamedAtClose) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(std::nullopt);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result = executor.Run(Plan(arm), rec.callback());
  ASSERT_THAT(result, IsOk());
  EXPECT_EQ(result->outcome, ExecutionOutcome::kClosedOnNothing);
  EXPECT_EQ(result->outcome_phase, PhaseKind::kClose);
  EXPECT_THAT(result->outcome_detail, HasSubstr("CLOSE: closed on nothing"));
  // The recovery LIFT and SLEEP carry it on; no slip is claimed for an empty grasp.
  EXPECT_THAT(rec.kinds(), ElementsAre(PhaseKind::kOpen, PhaseKind::kPreGrasp, PhaseKind::kDescend,
                                       PhaseKind::kClose, PhaseKind::kLift, PhaseKind::kSleep));
  EXPECT_TRUE(rec.Find(PhaseKind::kLift)->success);
  EXPECT_EQ(rec.finished.back().outcome, ExecutionOutcome::kClosedOnNothing);
}

TEST(ExecutorOutcomeTest, AnObjectThatFallsOutDuringTransportSlipped) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(0.05);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result =
      executor.Run(Plan(arm), rec.callback([&](const PhaseReport& r) {
        if (r.kind == PhaseKind::kTransport && r.event == PhaseReport::Event::kStarted) {
          arm.DropObjectAfterGoals(2);
        }
      }));
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);  // the plan ran to the end
  EXPECT_EQ(result->outcome, ExecutionOutcome::kSlippedInTransport);
  EXPECT_EQ(result->outcome_phase, PhaseKind::kTransport);
  EXPECT_THAT(result->outcome_detail,
              HasSubstr("TRANSPORT: slipped: the object fell out, the fingers closed from "
                        "0.0250 m to their stop (0.0150 m)"));
  const PhaseReport* lift = rec.Find(PhaseKind::kLift);
  const PhaseReport* transport = rec.Find(PhaseKind::kTransport);
  ASSERT_NE(lift, nullptr);
  ASSERT_NE(transport, nullptr);
  EXPECT_TRUE(lift->success);
  EXPECT_EQ(lift->outcome, ExecutionOutcome::kCompleted);
  // A slip is never a success: the phase fails, and every later report keeps the outcome.
  EXPECT_FALSE(transport->success);
  EXPECT_EQ(transport->outcome, ExecutionOutcome::kSlippedInTransport);
  EXPECT_EQ(transport->outcome_phase, PhaseKind::kTransport);
  EXPECT_TRUE(rec.Find(PhaseKind::kPlaceDescend)->success);  // reported once
  EXPECT_EQ(rec.finished.back().kind, PhaseKind::kSleep);
  EXPECT_EQ(rec.finished.back().outcome, ExecutionOutcome::kSlippedInTransport);
}

TEST(ExecutorOutcomeTest, AnObjectLostWhileLiftingTakesTheRecoveryPath) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(0.04);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result =
      executor.Run(Plan(arm), rec.callback([&](const PhaseReport& r) {
        if (r.kind == PhaseKind::kLift && r.event == PhaseReport::Event::kStarted) {
          arm.DropObjectAfterGoals(1);
        }
      }));
  ASSERT_THAT(result, IsOk());
  EXPECT_FALSE(result->completed);
  EXPECT_TRUE(result->object_grasped);
  EXPECT_EQ(result->outcome, ExecutionOutcome::kSlippedInLift);
  EXPECT_EQ(result->outcome_phase, PhaseKind::kLift);
  // Nothing is carried to the zone: LIFT, then the recovery to sleep.
  EXPECT_THAT(rec.kinds(), ElementsAre(PhaseKind::kOpen, PhaseKind::kPreGrasp, PhaseKind::kDescend,
                                       PhaseKind::kClose, PhaseKind::kLift, PhaseKind::kSleep));
  EXPECT_FALSE(rec.Find(PhaseKind::kLift)->success);
  EXPECT_THAT(rec.Find(PhaseKind::kLift)->detail, HasSubstr("slipped: the object fell out"));
}

TEST(ExecutorOutcomeTest, AGripThatClosesInWhileLiftingSlippedButCarriesOn) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(0.05);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  // The object turns in the grip: the pads close 5 mm further onto a narrower section.
  absl::StatusOr<ExecutionResult> result =
      executor.Run(Plan(arm), rec.callback([&](const PhaseReport& r) {
        if (r.kind == PhaseKind::kLift && r.event == PhaseReport::Event::kStarted) {
          arm.SetObjectWidth(0.04);
        }
      }));
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  EXPECT_EQ(result->outcome, ExecutionOutcome::kSlippedInLift);
  EXPECT_THAT(rec.Find(PhaseKind::kLift)->detail,
              HasSubstr("slipped: the fingers closed from 0.0250 m to 0.0200 m"));
  EXPECT_EQ(rec.finished.back().kind, PhaseKind::kSleep);
}

// An arm whose fingers cannot open past `block_m` while `blocked` is set (an object wedged
// between the pads and the zone's neighbour).
class BlockedOpeningArm : public FakeArm {
 public:
  using FakeArm::FakeArm;
  std::atomic<bool> blocked{false};
  double block_m = 0.026;
  absl::StatusOr<ArmState> ReadState() override {
    absl::StatusOr<ArmState> s = FakeArm::ReadState();
    if (s.ok() && blocked.load() && s->finger_position_m > block_m) {
      s->finger_position_m = block_m;
      s->finger_velocity_m_s = 0.0;
    }
    return s;
  }
};

TEST(ExecutorOutcomeTest, AReleaseThatDoesNotOpenIsBlocked) {
  BlockedOpeningArm arm(ArmOptions());
  arm.SetObjectWidth(0.04);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result =
      executor.Run(Plan(arm), rec.callback([&](const PhaseReport& r) {
        if (r.kind == PhaseKind::kRelease && r.event == PhaseReport::Event::kStarted) {
          arm.blocked = true;
        }
      }));
  ASSERT_THAT(result, IsOk());
  EXPECT_EQ(result->outcome, ExecutionOutcome::kReleaseBlocked);
  EXPECT_EQ(result->outcome_phase, PhaseKind::kRelease);
  const PhaseReport* release = rec.Find(PhaseKind::kRelease);
  ASSERT_NE(release, nullptr);
  EXPECT_FALSE(release->success);
  EXPECT_THAT(release->detail, HasSubstr("blocked: fingers stalled at 0.0260 m"));
  EXPECT_EQ(rec.finished.back().outcome, ExecutionOutcome::kReleaseBlocked);
}

TEST(ExecutorOutcomeTest, TheGuardsStopIsMotionStopped) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(0.04);
  const MotionPlan plan = Plan(arm);
  // Count the goals up to TRANSPORT on a dry run, then hit something two goals into it.
  int transport_first = 0;
  {
    FakeArm dry(ArmOptions());
    dry.SetObjectWidth(0.04);
    Executor dry_run(&dry, BackendPaced());
    Recorder rec;
    ASSERT_THAT(dry_run.Run(plan, rec.callback()), IsOk());
    for (const PhaseReport& r : rec.finished) {
      if (r.kind == PhaseKind::kTransport) break;
      transport_first += r.cycles;
    }
  }
  FakeArm::Feel feel;
  ArmContact c;
  c.link = "forearm_roll";
  c.other = "banana";
  c.other_object_id = 3;
  c.max_normal_force_n = 4.2;
  feel.contacts = {c};
  feel.contact_stop = true;
  arm.FeelFromGoal(transport_first + 2, feel);
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  EXPECT_THAT(executor.Run(plan, rec.callback()),
              StatusIs(absl::StatusCode::kAborted, HasSubstr("unexpected contact")));
  ASSERT_FALSE(rec.finished.empty());
  EXPECT_EQ(rec.finished.back().kind, PhaseKind::kTransport);
  EXPECT_EQ(rec.finished.back().outcome, ExecutionOutcome::kMotionStopped);
  EXPECT_EQ(rec.finished.back().outcome_phase, PhaseKind::kTransport);
}

TEST(ExecutorOutcomeTest, ACancelledRunIsMotionFailed) {
  FakeArm arm(ArmOptions());
  arm.SetObjectWidth(0.04);
  Executor executor(&arm, BackendPaced());
  std::atomic<bool> cancel{false};
  RunControl control;
  control.cancel = &cancel;
  Recorder rec;
  EXPECT_THAT(executor.Run(Plan(arm), rec.callback([&](const PhaseReport& r) {
    if (r.kind == PhaseKind::kLift && r.event == PhaseReport::Event::kStarted) cancel = true;
  }),
                           control),
              StatusIs(absl::StatusCode::kCancelled, HasSubstr("cancelled")));
  ASSERT_FALSE(rec.finished.empty());
  EXPECT_EQ(rec.finished.back().kind, PhaseKind::kLift);
  EXPECT_EQ(rec.finished.back().outcome, ExecutionOutcome::kMotionFailed);
}

}  // namespace
}  // namespace clasp::controller
