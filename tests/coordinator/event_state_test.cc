// The task state streamed with every event is the state the task had when the event was
// recorded: task_finished always carries the terminal state (issue 19: it carried RUNNING in
// ~10 % of tasks, read by a separate lookup that raced the task's end). 1,000 tasks over a
// real localhost server, streamed by RunTask and by WatchTask, some cancelled on the way.

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/task_manager.h"
#include "tests/coordinator/fake_stages.h"
#include "tests/status_matchers.h"
#include "tests/test_server_options.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::IsOk;
using fakes::FakeObject;
using fakes::FakeWorld;

constexpr int kTasks = 1000;
constexpr int kRobots = 4;

bool Terminal(v1::TaskState s) {
  return s == v1::TASK_STATE_SUCCEEDED || s == v1::TASK_STATE_FAILED ||
         s == v1::TASK_STATE_CANCELLED;
}

// One task's stream as the client saw it.
struct Streamed {
  std::string task_id;
  std::vector<v1::TaskEvent> events;
  grpc::Status status;
  v1::TaskState get_state = v1::TASK_STATE_UNSPECIFIED;  // GetTask's, after the stream ended
};

TEST(CoordinatorEventState, TaskFinishedCarriesTheTerminalStateIn1000Of1000) {
  const std::string dir = absl::StrCat(::testing::TempDir(), "/coord_event_state_", getpid(), "_",
                                       absl::ToUnixNanos(absl::Now()));
  std::filesystem::remove_all(dir);
  // A world per robot, every stage instant: the race is between the loop's last event and
  // the task's end, which no latency hides.
  std::vector<std::shared_ptr<FakeWorld>> worlds;
  std::vector<RobotStages> robots;
  for (int r = 0; r < kRobots; ++r) {
    FakeObject hammer;
    hammer.id = 1;
    hammer.object_class = ObjectClass::kHammer;
    hammer.p_B = Eigen::Vector2d(0.30, -0.10);
    worlds.push_back(std::make_shared<FakeWorld>(std::vector<FakeObject>{hammer},
                                                 fakes::DefaultZones(), fakes::FakeLatencies{}));
    robots.push_back(worlds.back()->MakeStages(absl::StrCat("sim-", r)));
  }
  TaskManagerOptions options;
  options.data_dir = dir;
  options.worker_threads = kRobots;
  options.stage_threads = 2;
  absl::StatusOr<std::unique_ptr<TaskManager>> manager =
      TaskManager::Create(options, std::move(robots));
  ASSERT_THAT(manager, IsOk());
  CoordinatorServiceImpl service(absl::Minutes(1));
  service.SetManager(manager->get());
  GrpcServer server(clasp::testing::TestServerOptions());
  server.AddService(&service, "clasp.v1.CoordinatorService");
  ASSERT_THAT(server.Start(), IsOk());
  auto stub = v1::CoordinatorService::NewStub(MakeChannel(server.address()));

  // Per robot, one task after another: RunTask for even tasks, SubmitTask + WatchTask for odd
  // ones; every seventh is cancelled right after submission (queued or running by then), and
  // every fifth asks for a class that is not on the table (FAILED).
  std::vector<Streamed> streamed(kTasks);
  const absl::Time start = absl::Now();
  std::vector<std::thread> clients;
  for (int r = 0; r < kRobots; ++r) {
    clients.emplace_back([&, r] {
      for (int i = r; i < kTasks; i += kRobots) {
        Streamed& out = streamed[i];
        v1::SubmitTaskRequest request;
        request.set_instruction(i % 5 == 4 ? "put the banana in the toys zone"
                                           : "put the hammer in the tools zone");
        request.set_policy(i % 3 == 0 ? v1::POLICY_STREAMING : v1::POLICY_ASYNC);
        request.mutable_robot()->set_name(absl::StrCat("sim-", r));
        request.set_client_id(absl::StrCat("client-", r));
        std::unique_ptr<grpc::ClientReader<v1::TaskEvent>> reader;
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
        if (i % 2 == 0 && i % 7 != 6) {
          reader = stub->RunTask(&context, request);
        } else {
          grpc::ClientContext submit_context;
          v1::SubmitTaskResponse submitted;
          out.status = stub->SubmitTask(&submit_context, request, &submitted);
          if (!out.status.ok()) continue;
          out.task_id = submitted.task_id();
          if (i % 7 == 6) {
            grpc::ClientContext cancel_context;
            v1::CancelTaskRequest cancel;
            cancel.set_task_id(out.task_id);
            v1::Task cancelled;
            // FAILED_PRECONDITION if it already ended: still a valid end to check.
            (void)stub->CancelTask(&cancel_context, cancel, &cancelled);
          }
          v1::WatchTaskRequest watch;
          watch.set_task_id(out.task_id);
          reader = stub->WatchTask(&context, watch);
        }
        v1::TaskEvent event;
        while (reader->Read(&event)) out.events.push_back(event);
        out.status = reader->Finish();
        if (out.task_id.empty() && !out.events.empty()) out.task_id = out.events.front().task_id();
        grpc::ClientContext get_context;
        v1::GetTaskRequest get;
        get.set_task_id(out.task_id);
        v1::Task task;
        if (stub->GetTask(&get_context, get, &task).ok()) out.get_state = task.state();
      }
    });
  }
  for (std::thread& t : clients) t.join();
  const double elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);

  int terminal = 0, same_as_get = 0, succeeded = 0, failed = 0, cancelled = 0;
  for (int i = 0; i < kTasks; ++i) {
    const Streamed& s = streamed[i];
    ASSERT_TRUE(s.status.ok()) << "task " << i << ": " << s.status.error_message();
    ASSERT_FALSE(s.events.empty()) << "task " << i;
    const v1::TaskEvent& last = s.events.back();
    ASSERT_EQ(last.stage(), "task_finished") << "task " << i;
    // Exactly one task_finished, and every event before it recorded while the task ran.
    for (size_t k = 0; k + 1 < s.events.size(); ++k) {
      EXPECT_NE(s.events[k].stage(), "task_finished") << "task " << i << " event " << k;
      EXPECT_EQ(s.events[k].task_state(), v1::TASK_STATE_RUNNING)
          << "task " << i << " event " << s.events[k].stage();
    }
    terminal += Terminal(last.task_state());
    same_as_get += last.task_state() == s.get_state;
    succeeded += last.task_state() == v1::TASK_STATE_SUCCEEDED;
    failed += last.task_state() == v1::TASK_STATE_FAILED;
    cancelled += last.task_state() == v1::TASK_STATE_CANCELLED;
    EXPECT_TRUE(Terminal(last.task_state()))
        << "task " << i << " " << s.task_id << ": " << v1::TaskState_Name(last.task_state());
    EXPECT_EQ(last.task_state(), s.get_state) << "task " << i << " " << s.task_id;
  }
  std::printf("%d tasks in %.2f s: task_finished terminal in %d/%d, same as GetTask in %d/%d "
              "(succeeded %d, failed %d, cancelled %d)\n",
              kTasks, elapsed_s, terminal, kTasks, same_as_get, kTasks, succeeded, failed,
              cancelled);
  EXPECT_EQ(terminal, kTasks);
  EXPECT_EQ(same_as_get, kTasks);
  // Each kind of end was exercised.
  EXPECT_GT(succeeded, 0);
  EXPECT_GT(failed, 0);
  EXPECT_GT(cancelled, 0);

  // The same states replay from the store after a restart.
  server.Shutdown();
  (*manager)->Shutdown();
  manager->reset();
  std::vector<RobotStages> again;
  for (int r = 0; r < kRobots; ++r) again.push_back(worlds[r]->MakeStages(absl::StrCat("sim-", r)));
  manager = TaskManager::Create(options, std::move(again));
  ASSERT_THAT(manager, IsOk());
  for (int i = 0; i < kTasks; i += 97) {
    std::vector<TaskEvent> events;
    ASSERT_THAT((*manager)->Watch(streamed[i].task_id, 0,
                                  [&](const TaskEvent& e) {
                                    events.push_back(e);
                                    return true;
                                  }),
                IsOk());
    ASSERT_EQ(events.size(), streamed[i].events.size()) << "task " << i;
    for (size_t k = 0; k < events.size(); ++k) {
      EXPECT_EQ(static_cast<int>(events[k].task_state),
                static_cast<int>(streamed[i].events[k].task_state()))
          << "task " << i << " event " << k;
    }
  }
  (*manager)->Shutdown();
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace clasp::coordinator
