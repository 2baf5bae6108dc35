// Services started before their dependencies (podman-compose does not wait for
// `condition: service_healthy`; Kubernetes starts pods in any order): the coordinator and
// the controller come up first, serve their own health and keep running while the
// simulator, perception, reasoner and judger are down, and a task succeeds once those start.

#include <memory>
#include <optional>
#include <vector>

#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/coordinator_client.h"
#include "tests/integration/stack_processes.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::EventLog;
using ::clasp::testing::RunToEnd;
using ::clasp::testing::Service;
using ::clasp::testing::StackProcesses;
using ::clasp::testing::TestChannel;
using ::clasp::testing::WaitForServing;

constexpr Service kStages[] = {Service::kSimulator, Service::kPerception, Service::kReasoner,
                               Service::kJudger};

TEST(LateDependencyE2eTest, DependentsStartedFirstWorkOnceTheirDependenciesComeUp) {
  StackProcesses stack;
  // Restart from nothing: only the two dependents, the stages they call all down.
  for (Service s : kStages) stack.Kill(s);
  stack.Kill(Service::kController);
  stack.Kill(Service::kCoordinator);
  stack.Start(Service::kCoordinator);
  stack.Start(Service::kController);
  const int coordinator_port = stack.port(Service::kCoordinator);
  const int controller_port = stack.port(Service::kController);
  ASSERT_TRUE(WaitForServing(coordinator_port, "", absl::Seconds(20))) << stack.Output();
  ASSERT_TRUE(WaitForServing(controller_port, "", absl::Seconds(20))) << stack.Output();

  // Several of the coordinator's session attempts (every 0.5 s) fail meanwhile; it answers
  // UNAVAILABLE ("starting") and stays up, as does the controller.
  absl::SleepFor(absl::Seconds(4));
  auto stub = v1::CoordinatorService::NewStub(TestChannel(coordinator_port));
  {
    grpc::ClientContext ctx;
    v1::ListTasksRequest req;
    v1::ListTasksResponse resp;
    EXPECT_EQ(stub->ListTasks(&ctx, req, &resp).error_code(), grpc::StatusCode::UNAVAILABLE);
  }
  EXPECT_TRUE(WaitForServing(coordinator_port, "", absl::Seconds(2))) << stack.Output();
  EXPECT_TRUE(WaitForServing(controller_port, "", absl::Seconds(2))) << stack.Output();

  // The dependencies come up late; the stack then runs a task end to end.
  for (Service s : kStages) stack.Start(s);
  ASSERT_TRUE(stack.AllServing(absl::Seconds(60))) << stack.Output();
  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  auto* cuboid = req.mutable_robot()->mutable_sim_spec()->add_objects();
  cuboid->set_label("cuboid");
  cuboid->set_x_m(0.30);
  cuboid->set_y_m(0.05);
  cuboid->set_yaw_rad(0.4);
  std::vector<v1::TaskEvent> events;
  const std::optional<v1::Task> task = RunToEnd(*stub, req, &events);
  ASSERT_TRUE(task.has_value()) << stack.Output();
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n" << EventLog(events);
}

}  // namespace
}  // namespace clasp
