// The coordinator under stress, over localhost with every service as its own process:
// cancelling a task mid-motion stops the arm; a coordinator killed mid-task loses no task;
// a downstream service killed mid-task is ridden out (or fails the task with a reason, never
// a hang); idempotent resubmission; a flood of submissions beyond the per-client limit.

#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "services/common/robot/wx250s.h"
#include "tests/integration/coordinator_client.h"
#include "tests/integration/sim_ground_truth.h"
#include "tests/integration/stack_processes.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::EventLog;
using ::clasp::testing::Service;
using ::clasp::testing::StackProcesses;
using ::clasp::testing::Submit;
using ::clasp::testing::TestChannel;
using ::clasp::testing::WaitForEnd;
using ::clasp::testing::WatchUntil;
using ::testing::HasSubstr;

// The simulated arm paced in wall time: a grasp-and-place takes seconds, long enough to act
// in the middle of it.
const StackProcesses::ExtraFlags kRealTimeArm = {{Service::kController, {"--sim_real_time"}}};

v1::SubmitTaskRequest PickTask(const std::string& client_id = "") {
  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  req.set_client_id(client_id);
  auto* spec = req.mutable_robot()->mutable_sim_spec();
  auto* cuboid = spec->add_objects();
  cuboid->set_label("cuboid");
  cuboid->set_x_m(0.30);
  cuboid->set_y_m(0.05);
  cuboid->set_yaw_rad(0.4);
  return req;
}

bool IsMotion(const v1::TaskEvent& e, const std::string& phase) {
  return e.stage() == "motion_phase" && e.decision() == phase;
}

std::unique_ptr<v1::CoordinatorService::Stub> CoordinatorStub(StackProcesses& stack) {
  return v1::CoordinatorService::NewStub(TestChannel(stack.port(Service::kCoordinator)));
}

std::vector<double> ArmJoints(StackProcesses& stack) {
  auto controller = v1::ControllerService::NewStub(TestChannel(stack.port(Service::kController)));
  grpc::ClientContext ctx;
  v1::GetJointStateRequest req;
  req.set_sim_session_id("session-1");  // robot sim-0's session
  v1::GetJointStateResponse resp;
  EXPECT_TRUE(controller->GetJointState(&ctx, req, &resp).ok());
  return {resp.joint_state().position_rad().begin(), resp.joint_state().position_rad().end()};
}

double MaxDifference(const std::vector<double>& a, const std::vector<double>& b) {
  double d = a.size() == b.size() ? 0.0 : INFINITY;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) d = std::max(d, std::abs(a[i] - b[i]));
  return d;
}

TEST(CoordinatorResilienceE2eTest, CancelMidTaskStopsTheArmWhereItIs) {
  StackProcesses stack(kRealTimeArm);
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = CoordinatorStub(stack);
  const std::optional<std::string> id = Submit(*stub, PickTask());
  ASSERT_TRUE(id.has_value());
  std::vector<v1::TaskEvent> events;
  // The lift has finished: the cuboid is in the air, on its way to the zone.
  ASSERT_TRUE(WatchUntil(*stub, *id, [](const v1::TaskEvent& e) { return IsMotion(e, "lift"); },
                         absl::Seconds(60), &events))
      << EventLog(events) << stack.Output();
  grpc::ClientContext ctx;
  v1::CancelTaskRequest cancel;
  cancel.set_task_id(*id);
  v1::Task after_cancel;
  const absl::Time cancelled_at = absl::Now();
  ASSERT_TRUE(stub->CancelTask(&ctx, cancel, &after_cancel).ok());

  const std::optional<v1::Task> task = WaitForEnd(*stub, *id, absl::Seconds(10));
  ASSERT_TRUE(task.has_value());
  EXPECT_EQ(task->state(), v1::TASK_STATE_CANCELLED);
  EXPECT_LT(absl::Now() - cancelled_at, absl::Seconds(3));

  // The arm halted mid-transport and stays there: not at the sleep pose, not moving.
  const std::vector<double> q1 = ArmJoints(stack);
  absl::SleepFor(absl::Milliseconds(800));
  const std::vector<double> q2 = ArmJoints(stack);
  ASSERT_EQ(q1.size(), 6u);
  EXPECT_LT(MaxDifference(q1, q2), 1e-3);
  const robot::JointVector& pose = robot::Wx250s().sleep_pose_rad;
  const std::vector<double> sleep(pose.data(), pose.data() + pose.size());
  EXPECT_GT(MaxDifference(q1, sleep), 0.1) << "the arm went on to its sleep pose";

  // The stream tells the same story: no motion phase finished after the cancel, no sleep.
  events.clear();
  WatchUntil(*stub, *id, [](const v1::TaskEvent&) { return false; }, absl::Seconds(10), &events);
  for (const v1::TaskEvent& e : events) {
    EXPECT_FALSE(IsMotion(e, "sleep") || e.stage() == "sleep") << EventLog(events);
  }
}

TEST(CoordinatorResilienceE2eTest, CoordinatorKilledMidTaskLosesNoTask) {
  StackProcesses stack(kRealTimeArm);
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = CoordinatorStub(stack);
  const std::optional<std::string> running = Submit(*stub, PickTask());
  const std::optional<std::string> queued = Submit(*stub, PickTask());  // same robot: waits
  ASSERT_TRUE(running && queued);
  std::vector<v1::TaskEvent> events;
  ASSERT_TRUE(WatchUntil(*stub, *running,
                         [](const v1::TaskEvent& e) { return IsMotion(e, "lift"); },
                         absl::Seconds(60), &events))
      << EventLog(events) << stack.Output();

  stack.Kill(Service::kCoordinator);
  stack.Start(Service::kCoordinator);
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  stub = CoordinatorStub(stack);

  // The interrupted task ended with the reason (the arm stopped mid-lift cannot resume), its
  // events kept; the queued one ran.
  const std::optional<v1::Task> interrupted = WaitForEnd(*stub, *running, absl::Seconds(30));
  ASSERT_TRUE(interrupted.has_value());
  EXPECT_EQ(interrupted->state(), v1::TASK_STATE_FAILED);
  EXPECT_THAT(interrupted->reason(),
              HasSubstr("interrupted by restart; not resumed: the arm is not asleep"));
  std::vector<v1::TaskEvent> kept;
  WatchUntil(*stub, *running, [](const v1::TaskEvent&) { return false; }, absl::Seconds(10),
             &kept);
  EXPECT_GE(kept.size(), events.size()) << EventLog(kept);

  const std::optional<v1::Task> next = WaitForEnd(*stub, *queued, absl::Seconds(120));
  ASSERT_TRUE(next.has_value()) << stack.Output();
  EXPECT_EQ(next->state(), v1::TASK_STATE_SUCCEEDED) << next->reason();
}

TEST(CoordinatorResilienceE2eTest, CoordinatorKilledWhileTheArmSleepsResumesTheTask) {
  // Every reasoner call takes 3 s (a modelled VLM latency): the kill lands while the first
  // decision is being made, the arm asleep.
  StackProcesses stack({{Service::kCoordinator, {"--modelled_vlm_latency_s=3,3"}}});
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = CoordinatorStub(stack);
  const std::optional<std::string> id = Submit(*stub, PickTask());
  ASSERT_TRUE(id.has_value());
  std::vector<v1::TaskEvent> before;
  ASSERT_TRUE(WatchUntil(
      *stub, *id, [](const v1::TaskEvent& e) { return e.stage() == "perceive"; }, absl::Seconds(60),
      &before))
      << EventLog(before) << stack.Output();

  stack.Kill(Service::kCoordinator);
  stack.Start(Service::kCoordinator);
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  stub = CoordinatorStub(stack);

  const std::optional<v1::Task> task = WaitForEnd(*stub, *id, absl::Seconds(120));
  ASSERT_TRUE(task.has_value()) << stack.Output();
  std::vector<v1::TaskEvent> events;
  WatchUntil(
      *stub, *id, [](const v1::TaskEvent&) { return false; }, absl::Seconds(10), &events);
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n" << EventLog(events);
  int resumed = 0;
  int executed = 0;
  for (const v1::TaskEvent& e : events) {
    resumed += e.stage() == "task_resumed" && e.decision() == "resumed";
    executed += e.stage() == "execute";
  }
  EXPECT_EQ(resumed, 1) << EventLog(events);
  EXPECT_EQ(executed, 1) << EventLog(events);
  // The world the interrupted run left (not a new scene) holds the cuboid in its zone.
  const v1::ScorePlacementResponse score =
      testing::ScoreObject(stack.port(Service::kSimulator), "session-1", 1);
  EXPECT_TRUE(score.in_correct_zone()) << "IoU " << score.iou() << "\n" << EventLog(events);
}

TEST(CoordinatorResilienceE2eTest, DownstreamRestartMidTaskIsRiddenOut) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = CoordinatorStub(stack);
  const std::optional<std::string> id = Submit(*stub, PickTask());
  ASSERT_TRUE(id.has_value());
  std::vector<v1::TaskEvent> events;
  // Perception is down while the arm moves and when the loop next needs it (the after-image).
  ASSERT_TRUE(WatchUntil(*stub, *id, [](const v1::TaskEvent& e) { return e.stage() == "reason"; },
                         absl::Seconds(60), &events));
  stack.Kill(Service::kPerception);
  absl::SleepFor(absl::Milliseconds(700));
  stack.Start(Service::kPerception);
  const std::optional<v1::Task> task = WaitForEnd(*stub, *id, absl::Seconds(60));
  ASSERT_TRUE(task.has_value()) << stack.Output();
  events.clear();
  WatchUntil(*stub, *id, [](const v1::TaskEvent&) { return false; }, absl::Seconds(10), &events);
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n"
                                                     << EventLog(events);
}

TEST(CoordinatorResilienceE2eTest, DownstreamGoneFailsTheTaskWithAReason) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  stack.Kill(Service::kReasoner);
  auto stub = CoordinatorStub(stack);
  const absl::Time start = absl::Now();
  const std::optional<std::string> id = Submit(*stub, PickTask());
  ASSERT_TRUE(id.has_value());
  const std::optional<v1::Task> task = WaitForEnd(*stub, *id, absl::Seconds(60));
  ASSERT_TRUE(task.has_value()) << "the task hung";
  EXPECT_EQ(task->state(), v1::TASK_STATE_FAILED);
  EXPECT_THAT(task->reason(), HasSubstr("reasoner"));
  EXPECT_THAT(task->reason(), HasSubstr("unavailable"));
  // Retries are bounded: a few seconds of backoff, not the stage timeout.
  EXPECT_LT(absl::Now() - start, absl::Seconds(20));
}

TEST(CoordinatorResilienceE2eTest, IdempotentResubmissionReturnsTheSameTask) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = CoordinatorStub(stack);
  v1::SubmitTaskRequest req = PickTask("client-a");
  req.set_idempotency_key("order-17");
  const std::optional<std::string> first = Submit(*stub, req);
  const std::optional<std::string> again = Submit(*stub, req);
  ASSERT_TRUE(first && again);
  EXPECT_EQ(*first, *again);
  // Another client may use the same key for its own task.
  v1::SubmitTaskRequest other = PickTask("client-b");
  other.set_idempotency_key("order-17");
  const std::optional<std::string> other_id = Submit(*stub, other);
  ASSERT_TRUE(other_id.has_value());
  EXPECT_NE(*other_id, *first);
  // The same key for a different task is a conflict, not a silent match.
  v1::SubmitTaskRequest changed = req;
  changed.set_instruction("put the cuboid in the toys zone");
  grpc::Status status;
  EXPECT_FALSE(Submit(*stub, changed, &status).has_value());
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ALREADY_EXISTS);

  grpc::ClientContext ctx;
  v1::ListTasksResponse listed;
  ASSERT_TRUE(stub->ListTasks(&ctx, v1::ListTasksRequest(), &listed).ok());
  EXPECT_EQ(listed.tasks_size(), 2);
  const std::optional<v1::Task> done = WaitForEnd(*stub, *first, absl::Seconds(120));
  ASSERT_TRUE(done.has_value());
  EXPECT_EQ(done->state(), v1::TASK_STATE_SUCCEEDED) << done->reason();
}

TEST(CoordinatorResilienceE2eTest, FloodBeyondTheClientLimitIsRefusedWithoutHarm) {
  StackProcesses::ExtraFlags flags = kRealTimeArm;
  flags[Service::kCoordinator] = {"--max_queued_per_client=3"};
  StackProcesses stack(flags);
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = CoordinatorStub(stack);
  const std::optional<std::string> running = Submit(*stub, PickTask("flooder"));
  ASSERT_TRUE(running.has_value());
  std::vector<v1::TaskEvent> events;
  ASSERT_TRUE(WatchUntil(*stub, *running,
                         [](const v1::TaskEvent& e) { return e.stage() == "task_started"; },
                         absl::Seconds(30), &events));
  int accepted = 0;
  int exhausted = 0;
  std::vector<std::string> queued;
  for (int i = 0; i < 20; ++i) {
    grpc::Status status;
    if (std::optional<std::string> id = Submit(*stub, PickTask("flooder"), &status)) {
      ++accepted;
      queued.push_back(*id);
    } else {
      EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << status.error_message();
      ++exhausted;
    }
  }
  EXPECT_EQ(accepted, 3);
  EXPECT_EQ(exhausted, 17);
  // Another client is not affected by the flooder's limit.
  const std::optional<std::string> polite = Submit(*stub, PickTask("polite"));
  EXPECT_TRUE(polite.has_value());
  // Nor is the running task.
  for (const std::string& id : queued) {
    grpc::ClientContext ctx;
    v1::CancelTaskRequest cancel;
    cancel.set_task_id(id);
    v1::Task t;
    EXPECT_TRUE(stub->CancelTask(&ctx, cancel, &t).ok());
  }
  if (polite) {
    grpc::ClientContext ctx;
    v1::CancelTaskRequest cancel;
    cancel.set_task_id(*polite);
    v1::Task t;
    EXPECT_TRUE(stub->CancelTask(&ctx, cancel, &t).ok());
  }
  const std::optional<v1::Task> task = WaitForEnd(*stub, *running, absl::Seconds(120));
  ASSERT_TRUE(task.has_value());
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason();
}

}  // namespace
}  // namespace clasp
