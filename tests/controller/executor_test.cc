#include "services/controller/executor.h"

#include <atomic>
#include <map>
#include <optional>
#include <string>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/kinematics.h"
#include "services/controller/motion_controller.h"
#include "tests/controller/fake_arm.h"
#include "tests/controller/planner_fixtures.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::controller::testing::FakeArm;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using robot::JointVector;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

using ::clasp::controller::testing::TestCommand;
using ::clasp::controller::testing::TestConfig;
using ::clasp::controller::testing::TestZones;

FakeArm::Options ArmOptions(absl::Duration period) {
  FakeArm::Options o;
  o.control_period = period;
  return o;
}

ExecutorOptions BackendPaced() {
  ExecutorOptions o;
  o.pacing = ExecutorOptions::Pacing::kBackend;
  return o;
}

// Collects phase reports (the callback runs on the Run thread).
struct Recorder {
  std::vector<PhaseReport> reports;
  PhaseCallback callback() {
    return [this](const PhaseReport& r) { reports.push_back(r); };
  }
  std::vector<PhaseKind> finished() const {
    std::vector<PhaseKind> out;
    for (const PhaseReport& r : reports) {
      if (r.event == PhaseReport::Event::kFinished) out.push_back(r.kind);
    }
    return out;
  }
};

TEST(ExecutorTest, RunsTheWholeGraspAndPlaceWithOrderedCompleteReports) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(0.04);
  const PlannerConfig config = TestConfig(period);
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, config);
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan, rec.callback());
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  EXPECT_TRUE(result->object_grasped);
  EXPECT_TRUE(result->object_held_at_release);
  EXPECT_NEAR(result->grasp_finger_position_m, 0.02, 1e-9);
  // Every phase: started then finished, in plan order, all successful and settled.
  ASSERT_EQ(rec.reports.size(), 2 * plan->phases.size());
  for (size_t i = 0; i < plan->phases.size(); ++i) {
    const PhaseReport& start = rec.reports[2 * i];
    const PhaseReport& end = rec.reports[2 * i + 1];
    EXPECT_EQ(start.event, PhaseReport::Event::kStarted);
    EXPECT_EQ(end.event, PhaseReport::Event::kFinished);
    EXPECT_EQ(start.kind, plan->phases[i].kind);
    EXPECT_EQ(end.kind, plan->phases[i].kind);
    EXPECT_EQ(start.phase_index, static_cast<int>(i));
    EXPECT_TRUE(end.success) << PhaseName(end.kind) << ": " << end.detail;
    EXPECT_GE(end.cycles, 1);
    // Joint states: the phase ends where it was planned to.
    EXPECT_LT((end.state.position_rad - plan->phases[i].q_end_rad).cwiseAbs().maxCoeff(), 1e-9);
    if (!plan->phases[i].is_gripper_phase()) {
      EXPECT_TRUE(end.settled);
      EXPECT_EQ(end.cycles, static_cast<int>(plan->phases[i].goals.size()));
    }
  }
  EXPECT_TRUE(rec.reports[7].object_grasped);  // CLOSE finished
  EXPECT_THAT(rec.reports[7].detail, HasSubstr("holding"));
  // Every planned goal went out, in order, plus the gripper cycles.
  const std::vector<ArmGoal> goals = arm.goals();
  EXPECT_EQ(static_cast<int>(goals.size()), result->cycles);
  int gripper_cycles = 0;
  for (const PhaseReport& r : rec.reports) {
    if (r.event == PhaseReport::Event::kFinished &&
        (r.kind == PhaseKind::kOpen || r.kind == PhaseKind::kClose ||
         r.kind == PhaseKind::kRelease)) {
      gripper_cycles += r.cycles;
    }
  }
  EXPECT_EQ(result->cycles, plan->num_goals() + gripper_cycles);
  EXPECT_LT(result->cycles, 120);  // the paper's step budget at 5 Hz
  EXPECT_LT((arm.state().position_rad - robot::Wx250s().sleep_pose_rad).norm(), 1e-12);
  EXPECT_EQ(arm.halt_count(), 0);
}

TEST(ExecutorTest, ClosingOnNothingLiftsAndGoesToSleep) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(std::nullopt);
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan, rec.callback());
  ASSERT_THAT(result, IsOk());
  EXPECT_FALSE(result->completed);
  EXPECT_FALSE(result->object_grasped);
  EXPECT_NEAR(result->grasp_finger_position_m, 0.015, 1e-9);
  EXPECT_THAT(rec.finished(),
              ElementsAre(PhaseKind::kOpen, PhaseKind::kPreGrasp, PhaseKind::kDescend,
                          PhaseKind::kClose, PhaseKind::kLift, PhaseKind::kSleep));
  EXPECT_FALSE(rec.reports[7].success);
  EXPECT_THAT(rec.reports[7].detail, HasSubstr("closed on nothing"));
  EXPECT_LT((arm.state().position_rad - robot::Wx250s().sleep_pose_rad).norm(), 1e-12);
}

TEST(ExecutorTest, DetectsAnObjectDroppedBeforeRelease) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(0.05);
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm, BackendPaced());
  // Drop during TRANSPORT.
  PhaseCallback cb = [&](const PhaseReport& r) {
    if (r.kind == PhaseKind::kTransport && r.event == PhaseReport::Event::kStarted) {
      arm.DropObjectAfterGoals(1);
    }
  };
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan, cb);
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->object_grasped);
  EXPECT_NEAR(result->grasp_finger_position_m, 0.025, 1e-9);
  EXPECT_FALSE(result->object_held_at_release);
  EXPECT_TRUE(result->completed);
}

TEST(ExecutorTest, StopFromAnotherThreadHaltsImmediately) {
  const absl::Duration period = absl::Milliseconds(50);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(0.04);
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm);  // real-time pacing
  Recorder rec;
  absl::StatusOr<ExecutionResult> result;
  std::thread runner([&] { result = executor.Run(*plan, rec.callback()); });
  ASSERT_TRUE(arm.WaitForGoals(15, absl::Seconds(10)));
  EXPECT_TRUE(executor.running());
  const absl::Time stop_at = absl::Now();
  EXPECT_THAT(executor.Stop(), IsOk());
  const absl::Time stop_returned = absl::Now();
  runner.join();
  EXPECT_THAT(result, StatusIs(absl::StatusCode::kAborted, HasSubstr("stopped during")));
  ASSERT_EQ(arm.halt_count(), 1);
  // Halted within one control period of the request, and no goal after the halt.
  EXPECT_LT(arm.halt_times()[0] - stop_at, period);
  EXPECT_LT(stop_returned - stop_at, period);
  EXPECT_EQ(arm.goals_at_halt()[0], arm.num_goals());
  // Halted where the last goal put it, at rest, mid-plan (not at the plan's end).
  EXPECT_EQ(arm.state().position_rad, arm.goals().back().position_rad);
  EXPECT_EQ(arm.state().velocity_rad_s, JointVector::Zero());
  EXPECT_GT((arm.state().position_rad - robot::Wx250s().sleep_pose_rad).norm(), 0.1);
  EXPECT_GE(arm.num_goals(), 15);
  EXPECT_LT(arm.num_goals(), 15 + 3);
  // The last report is a failed finish of the interrupted phase.
  ASSERT_FALSE(rec.reports.empty());
  EXPECT_EQ(rec.reports.back().event, PhaseReport::Event::kFinished);
  EXPECT_FALSE(rec.reports.back().success);
  EXPECT_THAT(rec.reports.back().detail, HasSubstr("stopped"));
  EXPECT_FALSE(executor.running());
  // A stop while idle still halts.
  EXPECT_THAT(executor.Stop(), IsOk());
  EXPECT_EQ(arm.halt_count(), 2);
}

TEST(ExecutorTest, CancelFlagHaltsAndReturnsCancelled) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(0.04);
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm, BackendPaced());
  std::atomic<bool> cancel{false};
  Recorder rec;
  int goals_before_cancel = -1;
  PhaseCallback cb = [&](const PhaseReport& r) {
    rec.reports.push_back(r);
    if (r.kind == PhaseKind::kTransport && r.event == PhaseReport::Event::kStarted) {
      goals_before_cancel = arm.num_goals();
      cancel = true;
    }
  };
  RunControl control;
  control.cancel = &cancel;
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan, cb, control);
  EXPECT_THAT(result, StatusIs(absl::StatusCode::kCancelled, HasSubstr("TRANSPORT")));
  EXPECT_EQ(arm.halt_count(), 1);
  EXPECT_EQ(arm.num_goals(), goals_before_cancel);  // nothing sent after the cancel
  EXPECT_EQ(rec.reports.back().kind, PhaseKind::kTransport);
  EXPECT_FALSE(rec.reports.back().success);
}

TEST(ExecutorTest, CancelFromAnotherThreadInterruptsTheWait) {
  const absl::Duration period = absl::Milliseconds(500);
  FakeArm arm(ArmOptions(period));
  JointVector q1 = arm.state().position_rad;
  q1[robot::kWaist] += 1.0;
  absl::StatusOr<MotionPlan> plan =
      PlanMoveToJoints(q1, arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm);
  std::atomic<bool> cancel{false};
  RunControl control;
  control.cancel = &cancel;
  absl::StatusOr<ExecutionResult> result;
  std::thread runner([&] { result = executor.Run(*plan, {}, control); });
  ASSERT_TRUE(arm.WaitForGoals(1, absl::Seconds(10)));
  const absl::Time t0 = absl::Now();
  cancel = true;
  runner.join();
  EXPECT_LT(absl::Now() - t0, period / 2);  // not a whole control period
  EXPECT_THAT(result, StatusIs(absl::StatusCode::kCancelled, HasSubstr("MOVE")));
  EXPECT_EQ(arm.halt_count(), 1);
  EXPECT_EQ(arm.goals_at_halt()[0], arm.num_goals());
}

TEST(ExecutorTest, EmptyGraspCanCarryOnWithTheWholePlan) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  ExecutorOptions options = BackendPaced();
  options.abort_on_empty_grasp = false;
  Executor executor(&arm, options);
  Recorder rec;
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan, rec.callback());
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  EXPECT_FALSE(result->object_grasped);
  EXPECT_FALSE(result->object_held_at_release);
  EXPECT_EQ(rec.finished().size(), plan->phases.size());
}

TEST(ExecutorTest, DeadlineRefusesUpFrontOrHaltsMidPlan) {
  const absl::Duration period = absl::Milliseconds(10);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(0.04);
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  RunControl control;
  control.deadline = absl::Now() + absl::Milliseconds(100);
  {
    Executor executor(&arm);
    EXPECT_THAT(executor.Run(*plan, {}, control),
                StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("the plan needs")));
    EXPECT_EQ(arm.num_goals(), 0);
  }
  ExecutorOptions options;
  options.refuse_if_deadline_too_short = false;
  Executor executor(&arm, options);
  control.deadline = absl::Now() + absl::Milliseconds(100);
  EXPECT_THAT(executor.Run(*plan, {}, control),
              StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("deadline passed")));
  EXPECT_EQ(arm.halt_count(), 1);
  EXPECT_GT(arm.num_goals(), 0);
  EXPECT_LT(arm.num_goals(), plan->num_goals());
}

TEST(ExecutorTest, RealTimePacingSendsOneGoalPerPeriod) {
  const absl::Duration period = absl::Milliseconds(10);
  FakeArm arm(ArmOptions(period));
  JointVector q1 = arm.state().position_rad;
  q1[robot::kWaist] += 0.6;
  absl::StatusOr<MotionPlan> plan =
      PlanMoveToJoints(q1, arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm);
  const absl::Time t0 = absl::Now();
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan);
  const absl::Duration took = absl::Now() - t0;
  ASSERT_THAT(result, IsOk());
  const int n = plan->num_goals();
  EXPECT_EQ(arm.num_goals(), n);
  EXPECT_GE(took, period * (n - 1));
  EXPECT_LT(took, period * n + absl::Milliseconds(500));  // generous on a loaded machine
}

TEST(ExecutorTest, HoldsTheLastGoalUntilALaggingArmSettles) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm::Options o = ArmOptions(period);
  o.tracking_fraction = 0.5;
  FakeArm arm(o);
  JointVector q1 = arm.state().position_rad;
  q1[robot::kWaist] += 0.5;
  absl::StatusOr<MotionPlan> plan =
      PlanMoveToJoints(q1, arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm, BackendPaced());
  Recorder rec;
  absl::StatusOr<ExecutionResult> result = executor.Run(*plan, rec.callback());
  ASSERT_THAT(result, IsOk());
  ASSERT_EQ(rec.reports.size(), 2u);
  EXPECT_TRUE(rec.reports[1].settled);
  EXPECT_GT(rec.reports[1].cycles, plan->num_goals());
  EXPECT_LE(std::abs(arm.state().position_rad[0] - q1[0]), 0.02);
}

TEST(ExecutorTest, RefusesBeforeMovingOnMismatches) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  const PlannerConfig config = TestConfig(period);
  JointVector q1 = arm.state().position_rad;
  q1[0] += 0.3;
  // Planned from somewhere else.
  absl::StatusOr<MotionPlan> elsewhere =
      PlanMoveToJoints(q1, robot::Wx250s().home_pose_rad, config);
  ASSERT_THAT(elsewhere, IsOk());
  Executor executor(&arm, BackendPaced());
  EXPECT_THAT(executor.Run(*elsewhere),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("from the plan's start")));
  // Sampled at another period.
  absl::StatusOr<MotionPlan> fast =
      PlanMoveToJoints(q1, arm.state().position_rad, TestConfig(absl::Milliseconds(10)));
  ASSERT_THAT(fast, IsOk());
  EXPECT_THAT(executor.Run(*fast),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("sampled every 10ms")));
  EXPECT_EQ(arm.num_goals(), 0);
}

TEST(ExecutorTest, ArmErrorsStopTheRunWithThePhase) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  arm.SetObjectWidth(0.04);
  arm.FailWriteAt(4, absl::UnavailableError("bus timeout"));
  absl::StatusOr<MotionPlan> plan =
      PlanGraspAndPlace(TestCommand(), arm.state().position_rad, TestConfig(period));
  ASSERT_THAT(plan, IsOk());
  Executor executor(&arm, BackendPaced());
  EXPECT_THAT(executor.Run(*plan),
              StatusIs(absl::StatusCode::kUnavailable, HasSubstr("bus timeout")));
  EXPECT_EQ(arm.num_goals(), 4);
  EXPECT_EQ(arm.halt_count(), 1);
}

// The guard: what the arm feels stops the run with a named outcome.

ArmContact Contact(std::string link, std::string other, int id, double force_n) {
  ArmContact c;
  c.link = std::move(link);
  c.other = std::move(other);
  c.other_object_id = id;
  c.max_normal_force_n = force_n;
  c.p_BContact = Eigen::Vector3d(0.3, -0.1, 0.05);
  return c;
}

// Index of the first goal of each phase of `plan` when it runs to the end on an ideal arm.
std::map<PhaseKind, int> FirstGoalOfPhase(const MotionPlan& plan, absl::Duration period) {
  FakeArm dry(ArmOptions(period));
  dry.SetObjectWidth(0.04);
  Executor executor(&dry, BackendPaced());
  Recorder rec;
  EXPECT_THAT(executor.Run(plan, rec.callback()), IsOk());
  std::map<PhaseKind, int> first;
  int goals = 0;
  for (const PhaseReport& r : rec.reports) {
    if (r.event != PhaseReport::Event::kFinished) continue;
    first.emplace(r.kind, goals);
    goals += r.cycles;
  }
  return first;
}

// The guard tests run a grasp-and-place plan on a fake arm closing on a 4 cm object.
class ExecutorGuardTest : public ::testing::Test {
 protected:
  void SetUp() override {
    arm_.SetObjectWidth(0.04);
    absl::StatusOr<MotionPlan> plan =
        PlanGraspAndPlace(TestCommand(), arm_.state().position_rad, TestConfig(kPeriod));
    ASSERT_THAT(plan, IsOk());
    plan_ = *std::move(plan);
  }

  const absl::Duration kPeriod = absl::Milliseconds(200);
  FakeArm arm_{ArmOptions(kPeriod)};
  MotionPlan plan_;
};

TEST_F(ExecutorGuardTest, ContactStopHaltsTheRunAndNamesTheContact) {
  const int hit = FirstGoalOfPhase(plan_, kPeriod).at(PhaseKind::kTransport) + 2;
  FakeArm::Feel feel;
  feel.contacts = {Contact("forearm_roll", "banana", 3, 4.2)};
  feel.contact_stop = true;
  arm_.FeelFromGoal(hit, feel);

  Executor executor(&arm_, BackendPaced());
  Recorder rec;
  EXPECT_THAT(executor.Run(plan_, rec.callback()),
              StatusIs(absl::StatusCode::kAborted,
                       HasSubstr("unexpected contact: forearm_roll touched banana (id 3) with "
                                 "4.2 N during TRANSPORT")));
  // Halted right after the cycle that felt it; nothing written after the halt.
  EXPECT_EQ(arm_.num_goals(), hit + 1);
  ASSERT_EQ(arm_.halt_count(), 1);
  EXPECT_EQ(arm_.goals_at_halt()[0], arm_.num_goals());
  // Every goal was guarded.
  for (const ArmGoal& g : arm_.goals()) EXPECT_TRUE(g.stop_on_contact);
  // The failed TRANSPORT report carries the stop.
  ASSERT_FALSE(rec.reports.empty());
  const PhaseReport& last = rec.reports.back();
  EXPECT_EQ(last.event, PhaseReport::Event::kFinished);
  EXPECT_EQ(last.kind, PhaseKind::kTransport);
  EXPECT_FALSE(last.success);
  ASSERT_TRUE(last.stop.has_value());
  EXPECT_EQ(last.stop->reason, MotionStop::Reason::kUnexpectedContact);
  EXPECT_EQ(last.stop->phase, PhaseKind::kTransport);
  ASSERT_TRUE(last.stop->contact.has_value());
  EXPECT_EQ(last.stop->contact->link, "forearm_roll");
  EXPECT_EQ(last.stop->contact->other_object_id, 3);
  EXPECT_DOUBLE_EQ(last.stop->contact->max_normal_force_n, 4.2);
  EXPECT_TRUE(last.state.contact_stop);
  // Earlier reports carry none.
  for (size_t i = 0; i + 1 < rec.reports.size(); ++i) EXPECT_FALSE(rec.reports[i].stop);
  EXPECT_FALSE(executor.running());
}

TEST_F(ExecutorGuardTest, AStalledJointStopsWithTheTorqueLimit) {
  const int hit = FirstGoalOfPhase(plan_, kPeriod).at(PhaseKind::kDescend) + 1;
  // A backend without contact sensing (the real arm): a stall only.
  FakeArm::Feel feel;
  feel.stalled[robot::kShoulder] = true;
  feel.effort_n_m[robot::kShoulder] = -4.1;
  feel.effort_n_m[robot::kElbow] = 2.0;
  arm_.FeelFromGoal(hit, feel);

  Executor executor(&arm_, BackendPaced());
  Recorder rec;
  EXPECT_THAT(executor.Run(plan_, rec.callback()),
              StatusIs(absl::StatusCode::kAborted,
                       HasSubstr("torque limit: shoulder stalled at 4.1 N·m during DESCEND")));
  EXPECT_EQ(arm_.num_goals(), hit + 1);
  ASSERT_EQ(arm_.halt_count(), 1);
  EXPECT_EQ(arm_.goals_at_halt()[0], arm_.num_goals());
  ASSERT_TRUE(rec.reports.back().stop.has_value());
  EXPECT_EQ(rec.reports.back().stop->reason, MotionStop::Reason::kTorqueLimit);
  EXPECT_EQ(rec.reports.back().stop->joint, robot::kShoulder);
  EXPECT_DOUBLE_EQ(rec.reports.back().stop->effort_n_m, -4.1);
  EXPECT_FALSE(rec.reports.back().stop->contact.has_value());
}

TEST_F(ExecutorGuardTest, APadTouchingAnotherObjectWhileCarryingStops) {
  const std::map<PhaseKind, int> first = FirstGoalOfPhase(plan_, kPeriod);
  // Both pads hold the cuboid (id 7) from the CLOSE on; during TRANSPORT the left pad runs
  // into the banana (id 9).
  FakeArm::Feel holding;
  holding.contacts = {Contact("finger_left", "cuboid", 7, 3.0),
                      Contact("finger_right", "cuboid", 7, 3.0)};
  arm_.FeelFromGoal(first.at(PhaseKind::kClose), holding);
  FakeArm::Feel bump = holding;
  bump.contacts.push_back(Contact("finger_left", "banana", 9, 1.5));
  const int hit = first.at(PhaseKind::kTransport) + 3;
  arm_.FeelFromGoal(hit, bump);

  Executor executor(&arm_, BackendPaced());
  Recorder rec;
  EXPECT_THAT(executor.Run(plan_, rec.callback()),
              StatusIs(absl::StatusCode::kAborted,
                       HasSubstr("unexpected contact: finger_left touched banana (id 9) with "
                                 "1.5 N during TRANSPORT")));
  EXPECT_EQ(arm_.num_goals(), hit + 1);
  EXPECT_EQ(arm_.halt_count(), 1);
  ASSERT_TRUE(rec.reports.back().stop.has_value());
  EXPECT_EQ(rec.reports.back().stop->contact->other_object_id, 9);
}

TEST_F(ExecutorGuardTest, TheHeldObjectTheTableAndOldTouchesDoNotStop) {
  const std::map<PhaseKind, int> first = FirstGoalOfPhase(plan_, kPeriod);
  // During DESCEND (not guarded for the pads) the right pad brushes a neighbour (id 4) and
  // keeps touching it into the LIFT: not new, so not a stop. The pads hold id 7 from CLOSE on;
  // a pad on the table while placing, and a light graze (below pad_contact_min_force_n) of
  // another object while retreating, are fine too.
  FakeArm::Feel descend;
  descend.contacts = {Contact("finger_right", "triangular", 4, 2.0)};
  arm_.FeelFromGoal(first.at(PhaseKind::kDescend), descend);
  FakeArm::Feel holding;
  holding.contacts = {Contact("finger_left", "cuboid", 7, 3.0),
                      Contact("finger_right", "cuboid", 7, 3.0),
                      Contact("finger_right", "triangular", 4, 2.0)};
  arm_.FeelFromGoal(first.at(PhaseKind::kClose), holding);
  FakeArm::Feel carrying;
  carrying.contacts = {Contact("finger_left", "cuboid", 7, 3.0),
                       Contact("finger_right", "cuboid", 7, 3.0)};
  arm_.FeelFromGoal(first.at(PhaseKind::kLift) + 2, carrying);
  FakeArm::Feel placing = carrying;
  placing.contacts.push_back(Contact("finger_left", "table", 0, 5.0));
  arm_.FeelFromGoal(first.at(PhaseKind::kPlaceDescend), placing);
  FakeArm::Feel graze;
  graze.contacts = {Contact("finger_left", "banana", 9, 0.2)};
  arm_.FeelFromGoal(first.at(PhaseKind::kRetreat), graze);
  arm_.FeelFromGoal(first.at(PhaseKind::kSleep), FakeArm::Feel{});

  Executor executor(&arm_, BackendPaced());
  absl::StatusOr<ExecutionResult> result = executor.Run(plan_);
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  EXPECT_EQ(arm_.halt_count(), 0);
}

TEST_F(ExecutorGuardTest, TheGuardCanBeTurnedOff) {
  FakeArm::Feel feel;
  feel.stalled[robot::kElbow] = true;
  feel.contacts = {Contact("elbow", "table", 0, 9.0)};
  feel.contact_stop = true;  // only reported for guarded goals
  arm_.FeelFromGoal(3, feel);
  ExecutorOptions options = BackendPaced();
  options.guard_motion = false;
  Executor executor(&arm_, options);
  absl::StatusOr<ExecutionResult> result = executor.Run(plan_);
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  for (const ArmGoal& g : arm_.goals()) EXPECT_FALSE(g.stop_on_contact);
  EXPECT_FALSE(result->final_state.contact_stop);
}

TEST_F(ExecutorGuardTest, AnUnguardedPhaseIsNeitherGuardedNorStopped) {
  for (Phase& phase : plan_.phases) phase.guarded = false;
  FakeArm::Feel feel;
  feel.stalled[robot::kShoulder] = true;
  feel.contacts = {Contact("wrist_rotate", "duck", 4, 6.0)};
  arm_.FeelFromGoal(2, feel);
  Executor executor(&arm_, BackendPaced());
  absl::StatusOr<ExecutionResult> result = executor.Run(plan_);
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  for (const ArmGoal& g : arm_.goals()) EXPECT_FALSE(g.stop_on_contact);
}

TEST_F(ExecutorGuardTest, CheckMotionGuardNamesWhatTheBackendStoppedOn) {
  ArmState previous;
  previous.contacts = {Contact("wrist_angle", "table", 0, 1.0)};
  ArmState state = previous;
  state.contact_stop = true;
  // Only an old contact: it is still the best name for the stop.
  std::optional<MotionStop> stop = CheckMotionGuard(state, previous, PhaseKind::kMove, {}, 0.5);
  ASSERT_TRUE(stop.has_value());
  EXPECT_EQ(DescribeMotionStop(*stop),
            "unexpected contact: wrist_angle touched table with 1.0 N during MOVE");
  // A new contact wins over an old, stronger one.
  state.contacts.push_back(Contact("elbow", "mug", 5, 0.3));
  state.contacts[0].max_normal_force_n = 8.0;
  stop = CheckMotionGuard(state, previous, PhaseKind::kMove, {}, 0.5);
  ASSERT_TRUE(stop.has_value());
  EXPECT_EQ(stop->contact->link, "elbow");
  // Nothing to name.
  state.contacts.clear();
  stop = CheckMotionGuard(state, previous, PhaseKind::kSleep, {}, 0.5);
  ASSERT_TRUE(stop.has_value());
  EXPECT_EQ(DescribeMotionStop(*stop),
            "unexpected contact: the arm's guard stopped it during SLEEP");
  // A stall while pushing the palm on the table names both.
  state.contact_stop = false;
  state.stalled[robot::kWristAngle] = true;
  state.effort_n_m[robot::kWristAngle] = 3.95;
  state.contacts = {Contact("wrist_rotate", "table", 0, 20.0)};
  stop = CheckMotionGuard(state, previous, PhaseKind::kDescend, {}, 0.5);
  ASSERT_TRUE(stop.has_value());
  EXPECT_EQ(DescribeMotionStop(*stop),
            "torque limit: wrist_angle stalled at 4.0 N·m during DESCEND (wrist_rotate touched "
            "table with 20.0 N)");
  // Pads: only checked in the carrying phases.
  state = ArmState{};
  state.contacts = {Contact("finger_left", "banana", 9, 2.0)};
  EXPECT_FALSE(CheckMotionGuard(state, ArmState{}, PhaseKind::kDescend, {}, 0.5));
  EXPECT_TRUE(CheckMotionGuard(state, ArmState{}, PhaseKind::kLift, {}, 0.5));
  EXPECT_FALSE(CheckMotionGuard(state, ArmState{}, PhaseKind::kLift, {9}, 0.5));
  // The base does not move, and the payload may swing against the wrist: neither is a hit.
  state = ArmState{};
  state.contact_stop = false;
  state.contacts = {Contact("base", "screwdriver", 3, 5.0)};
  EXPECT_FALSE(CheckMotionGuard(state, ArmState{}, PhaseKind::kPlaceDescend, {}, 0.5));
  state.contacts = {Contact("wrist_rotate", "hammer", 1, 9.8)};
  state.contact_stop = true;
  stop = CheckMotionGuard(state, ArmState{}, PhaseKind::kTransport, {1}, 0.5);
  ASSERT_TRUE(stop.has_value());  // the backend stopped: still named, by the only contact
  EXPECT_EQ(stop->contact->link, "wrist_rotate");
  state.contacts.push_back(Contact("elbow", "mug", 5, 0.3));
  stop = CheckMotionGuard(state, ArmState{}, PhaseKind::kTransport, {1}, 0.5);
  ASSERT_TRUE(stop.has_value());
  EXPECT_EQ(stop->contact->link, "elbow");  // the new non-payload contact is the name
  // The held object: the one both pads touch.
  state.contacts = {Contact("finger_left", "cuboid", 7, 2.0),
                    Contact("finger_right", "cuboid", 7, 2.0),
                    Contact("finger_right", "banana", 9, 2.0)};
  EXPECT_THAT(ObjectsBetweenPads(state), ElementsAre(7));
}

// MotionController: refusals outside the envelope send nothing to the arm.
TEST(MotionControllerTest, RefusedCommandsSendNothing) {
  const absl::Duration period = absl::Milliseconds(200);
  FakeArm arm(ArmOptions(period));
  MotionController controller(&arm, TestConfig(absl::Milliseconds(50)), BackendPaced());
  EXPECT_EQ(controller.config().control_period, period);  // follows the arm
  auto refuse = [&](auto mutate, absl::StatusCode code, const std::string& text) {
    GraspPlaceCommand cmd = TestCommand();
    mutate(cmd);
    EXPECT_THAT(controller.ExecuteGraspAndPlace(cmd), StatusIs(code, HasSubstr(text)));
    EXPECT_EQ(arm.num_goals(), 0);
  };
  refuse([](GraspPlaceCommand& c) { c.p_BG.z() = 0.0; }, absl::StatusCode::kFailedPrecondition,
         "minimum");
  refuse([](GraspPlaceCommand& c) { c.p_BG.y() = -0.9; }, absl::StatusCode::kFailedPrecondition,
         "workspace box");
  refuse([](GraspPlaceCommand& c) { c.p_BG.x() = std::nan(""); },
         absl::StatusCode::kInvalidArgument, "p_BG");
  refuse([](GraspPlaceCommand& c) { c.width_m = 0.08; }, absl::StatusCode::kOutOfRange, "width_m");
  refuse([](GraspPlaceCommand& c) { c.zone = "nowhere"; }, absl::StatusCode::kInvalidArgument,
         "unknown zone");
  refuse(
      [](GraspPlaceCommand& c) {
        c.p_BG = {0.60, 0.2, 0.05};
      },
      absl::StatusCode::kOutOfRange, "unreachable");
  JointVector beyond = robot::Wx250s().home_pose_rad;
  beyond[robot::kShoulder] = 2.5;
  EXPECT_THAT(controller.MoveToJoints(beyond),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("joint shoulder")));
  EXPECT_EQ(arm.num_goals(), 0);

  // A valid command then runs, and Sleep brings the arm back.
  arm.SetObjectWidth(0.04);
  GraspPlaceCommand cmd = TestCommand();
  cmd.end_at_sleep = false;
  absl::StatusOr<ExecutionResult> result = controller.ExecuteGraspAndPlace(cmd);
  ASSERT_THAT(result, IsOk());
  EXPECT_TRUE(result->completed);
  EXPECT_GT(arm.num_goals(), 0);
  ASSERT_THAT(controller.Sleep(), IsOk());
  EXPECT_LT((arm.state().position_rad - robot::Wx250s().sleep_pose_rad).norm(), 1e-12);
  Eigen::Isometry3d X_BF = Eigen::Isometry3d::Identity();
  X_BF.linear() = robot::TopDownRotation(0.0);
  X_BF.translation() = Eigen::Vector3d(0.3, 0.0, 0.15);
  ASSERT_THAT(controller.MoveToPose(X_BF), IsOk());
  EXPECT_LT(
      (robot::FingertipPose(arm.state().position_rad).translation() - X_BF.translation()).norm(),
      1e-3);
}

}  // namespace
}  // namespace clasp::controller
