// End to end over localhost with every service as its own process: a grasp task submitted
// in plain language runs the closed loop in the simulator and ends with the object in its
// zone, as the simulator's ground truth scores it.

#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/coordinator_client.h"
#include "tests/integration/sim_ground_truth.h"
#include "tests/integration/stack_processes.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::EventLog;
using ::clasp::testing::Place;
using ::clasp::testing::RunToEnd;
using ::clasp::testing::Service;
using ::clasp::testing::StackProcesses;
using ::clasp::testing::TestChannel;
using ::testing::HasSubstr;

// The simulator's ground truth for one object of the coordinator's robot sim-0, which owns
// the simulator's first session.
v1::ScorePlacementResponse Score(StackProcesses& stack, int object_id) {
  return testing::ScoreObject(stack.port(Service::kSimulator), "session-1", object_id);
}

TEST(ClosedLoopE2eTest, PutsTheNamedObjectInItsZone) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.port(Service::kCoordinator)));

  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  req.set_max_attempts(3);
  auto* spec = req.mutable_robot()->mutable_sim_spec();
  *spec->add_objects() = Place("cuboid", 0.30, 0.05, 0.4);
  *spec->add_objects() = Place("ball", 0.25, -0.10, 0.0);
  std::vector<v1::TaskEvent> events;
  const std::optional<v1::Task> task = RunToEnd(*stub, req, &events);
  ASSERT_TRUE(task.has_value()) << stack.Output();
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n" << EventLog(events);
  EXPECT_GE(events.size(), 6u);

  // The simulator's ground truth agrees: the cuboid (object 1) is in the blocks zone.
  const v1::ScorePlacementResponse score = Score(stack, 1);
  EXPECT_TRUE(score.in_correct_zone()) << "IoU " << score.iou() << "\n" << EventLog(events);
  EXPECT_GT(score.iou(), 0.0);
}

// What must not depend on the policy: every grasp executed (decision and zone), every
// placement check, every object's outcome and the task's end. Timing, speculative work and
// the events that report it may differ.
std::vector<std::string> PolicyIndependentSteps(const std::vector<v1::TaskEvent>& events) {
  std::vector<std::string> steps;
  for (const v1::TaskEvent& e : events) {
    if (e.speculative()) continue;
    if (e.stage() == "execute") {
      steps.push_back(absl::StrCat("execute #", e.object_index(), ".", e.attempt(), " ",
                                   e.inputs(), " ", e.decision()));
    } else if (e.stage() == "placement_check" || e.stage() == "object_finished" ||
               e.stage() == "task_finished") {
      steps.push_back(absl::StrCat(e.stage(), " #", e.object_index(), ".", e.attempt(), " ",
                                   e.decision()));
    }
  }
  return steps;
}

TEST(ClosedLoopE2eTest, AsyncAndStreamingReachTheSameDecisions) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.port(Service::kCoordinator)));
  // A sort-the-table task on three objects: ASYNC plans the next object while the current one
  // is carried, so this exercises every overlap the policy has.
  v1::SubmitTaskRequest req;
  req.set_instruction("put every object in its zone");
  auto* spec = req.mutable_robot()->mutable_sim_spec();
  *spec->add_objects() = Place("banana", 0.24, 0.08, 0.3);
  *spec->add_objects() = Place("cuboid", 0.34, -0.02, 1.0);
  *spec->add_objects() = Place("duck", 0.22, -0.12, 0.0);
  std::vector<std::vector<std::string>> steps;
  for (v1::Policy policy : {v1::POLICY_STREAMING, v1::POLICY_ASYNC}) {
    req.set_policy(policy);
    std::vector<v1::TaskEvent> events;
    const std::optional<v1::Task> task = RunToEnd(*stub, req, &events);
    ASSERT_TRUE(task.has_value()) << stack.Output();
    EXPECT_TRUE(testing::IsFinal(task->state())) << EventLog(events);
    EXPECT_EQ(task->objects_total(), 3) << EventLog(events);
    steps.push_back(PolicyIndependentSteps(events));
    EXPECT_GE(steps.back().size(), 7u) << EventLog(events);
  }
  EXPECT_EQ(steps[0], steps[1]);
}

TEST(ClosedLoopE2eTest, SortsAFiveObjectTable) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.port(Service::kCoordinator)));
  v1::SubmitTaskRequest req;
  req.set_instruction("put every object in its zone");
  auto* spec = req.mutable_robot()->mutable_sim_spec();
  *spec->add_objects() = Place("banana", 0.20, 0.12, 0.3);     // toys
  *spec->add_objects() = Place("duck", 0.20, -0.12, 0.0);      // toys
  *spec->add_objects() = Place("cuboid", 0.36, 0.12, 1.0);     // blocks
  *spec->add_objects() = Place("cylinder", 0.36, -0.12, 0.0);  // blocks
  *spec->add_objects() = Place("ball", 0.28, 0.0, 0.0);        // toys
  const std::optional<std::string> id = testing::Submit(*stub, req);
  ASSERT_TRUE(id.has_value());
  std::vector<v1::TaskEvent> events;
  testing::WatchUntil(*stub, *id, [](const v1::TaskEvent&) { return false; }, absl::Minutes(5),
                      &events);
  const std::optional<v1::Task> task = testing::GetTask(*stub, *id);
  ASSERT_TRUE(task.has_value()) << stack.Output();
  ASSERT_TRUE(testing::IsFinal(task->state())) << EventLog(events);
  // Every object is one track of the coordinator's table model.
  EXPECT_EQ(task->objects_total(), 5) << EventLog(events);
  // The simulator's ground truth at the end. Measured (session 8): 5/5 in their zones, the
  // task SUCCEEDED with 5 placed. Before the controller's scene clearance the ball, placed in
  // the blocks zone, was pushed out of reach when the cuboid was put beside it (the table
  // model's final observation then failed the task), and the duck's track was lost where it
  // merged with the banana in the view.
  int in_zone = 0;
  std::string scores;
  for (int id = 1; id <= 5; ++id) {
    const v1::ScorePlacementResponse score = Score(stack, id);
    in_zone += score.in_correct_zone() ? 1 : 0;
    absl::StrAppend(&scores, "object ", id, ": ", score.ShortDebugString(), "\n");
  }
  EXPECT_EQ(in_zone, 5) << scores << EventLog(events);
  // The task's counts are the world's.
  EXPECT_EQ(task->objects_placed(), in_zone) << scores << EventLog(events);
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << scores << EventLog(events);
}

TEST(ClosedLoopE2eTest, BadSubmissionsAreRejectedNamingTheField) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.port(Service::kCoordinator)));
  auto submit = [&](const v1::SubmitTaskRequest& req) {
    grpc::ClientContext ctx;
    v1::SubmitTaskResponse resp;
    return stub->SubmitTask(&ctx, req, &resp);
  };
  v1::SubmitTaskRequest empty;
  grpc::Status s = submit(empty);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("instruction"));

  v1::SubmitTaskRequest unknown_robot;
  unknown_robot.set_instruction("put the duck in the toys zone");
  unknown_robot.mutable_robot()->set_name("no-such-robot");
  s = submit(unknown_robot);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("robot"));

  v1::SubmitTaskRequest bad_label;
  bad_label.set_instruction("put the duck in the toys zone");
  bad_label.mutable_robot()->mutable_sim_spec()->add_objects()->set_label("unicorn");
  s = submit(bad_label);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("robot.sim_spec.objects[0].label"));

  v1::SubmitTaskRequest overlong;
  overlong.set_instruction("put the duck in the toys zone " + std::string(500, 'x'));
  s = submit(overlong);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("instruction"));

  for (int attempts : {0, -1}) {
    v1::SubmitTaskRequest bad_attempts;
    bad_attempts.set_instruction("put the duck in the toys zone");
    bad_attempts.set_max_attempts(attempts);
    s = submit(bad_attempts);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << attempts;
    EXPECT_THAT(s.error_message(), HasSubstr("max_attempts"));
  }

  v1::SubmitTaskRequest too_many;
  too_many.set_instruction("put the duck in the toys zone");
  too_many.set_max_attempts(11);
  s = submit(too_many);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("max_attempts"));

  grpc::ClientContext ctx;
  v1::GetTaskRequest get;
  get.set_task_id("no-such-task");
  v1::Task t;
  EXPECT_EQ(stub->GetTask(&ctx, get, &t).error_code(), grpc::StatusCode::NOT_FOUND);
  grpc::ClientContext cancel_ctx;
  v1::CancelTaskRequest cancel;
  cancel.set_task_id("no-such-task");
  EXPECT_EQ(stub->CancelTask(&cancel_ctx, cancel, &t).error_code(), grpc::StatusCode::NOT_FOUND);

  // None of it created a task.
  grpc::ClientContext list_ctx;
  v1::ListTasksResponse listed;
  ASSERT_TRUE(stub->ListTasks(&list_ctx, v1::ListTasksRequest(), &listed).ok());
  EXPECT_EQ(listed.tasks_size(), 0);
}

}  // namespace
}  // namespace clasp
