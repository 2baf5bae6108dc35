// Finished tasks that have left the coordinator's memory (TaskManagerOptions::
// max_finished_tasks_in_memory) still answer every RPC from the store: GetTask, WatchTask (the
// stored events replayed), GetTaskArtifacts (its summary's event list), CancelTask and
// ListTasks (the newest page_size tasks), over a real localhost server.

#include <unistd.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "services/common/grpc/server.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/task_manager.h"
#include "tests/coordinator/fake_stages.h"
#include "tests/status_matchers.h"
#include "tests/test_server_options.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using fakes::FakeObject;
using fakes::FakeWorld;
using ::testing::HasSubstr;

constexpr int kTasks = 20;
constexpr int kInMemory = 3;

// A fresh, empty directory under the test's temp dir.
std::string FreshDir(const char* name) {
  const std::string dir = absl::StrCat(::testing::TempDir(), "/", name, "_", getpid(), "_",
                                       absl::ToUnixNanos(absl::Now()));
  std::filesystem::remove_all(dir);
  return dir;
}

// A table with one hammer, outside the tools zone.
std::shared_ptr<FakeWorld> HammerWorld() {
  FakeObject hammer;
  hammer.id = 1;
  hammer.object_class = ObjectClass::kHammer;
  hammer.p_B = Eigen::Vector2d(0.30, -0.10);
  return std::make_shared<FakeWorld>(std::vector<FakeObject>{hammer}, fakes::DefaultZones(),
                                     fakes::FakeLatencies{});
}

TEST(CoordinatorRetention, EvictedTasksAnswerEveryRpcFromTheStore) {
  const std::string dir = FreshDir("coord_retention");
  auto world = HammerWorld();
  TaskManagerOptions options;
  options.data_dir = dir;
  options.max_finished_tasks_in_memory = kInMemory;
  absl::StatusOr<std::unique_ptr<TaskManager>> manager =
      TaskManager::Create(options, {world->MakeStages("sim-0")});
  ASSERT_THAT(manager, IsOk());
  CoordinatorServiceImpl service(absl::Minutes(1));
  service.SetManager(manager->get());
  GrpcServer server(clasp::testing::TestServerOptions());
  server.AddService(&service, "clasp.v1.CoordinatorService");
  ASSERT_THAT(server.Start(), IsOk());
  auto stub = v1::CoordinatorService::NewStub(MakeChannel(server.address()));

  std::vector<std::string> ids;
  for (int i = 0; i < kTasks; ++i) {
    grpc::ClientContext context;
    v1::SubmitTaskRequest request;
    request.set_instruction("put the hammer in the tools zone");
    request.mutable_robot()->set_name("sim-0");
    request.set_client_id("retention");
    request.set_idempotency_key(absl::StrCat("key-", i));
    v1::SubmitTaskResponse response;
    ASSERT_TRUE(stub->SubmitTask(&context, request, &response).ok());
    ids.push_back(response.task_id());
    absl::StatusOr<TaskRecord> done = (*manager)->WaitUntilDone(ids.back(), absl::Seconds(10));
    ASSERT_THAT(done, IsOk());
    ASSERT_EQ(done->state, TaskState::kSucceeded) << done->reason;
  }
  ASSERT_EQ((*manager)->Footprint().tasks_in_memory, kInMemory);
  const std::string& first = ids.front();

  // GetTask: the final state, from the store.
  grpc::ClientContext get_context;
  v1::GetTaskRequest get;
  get.set_task_id(first);
  v1::Task task;
  ASSERT_TRUE(stub->GetTask(&get_context, get, &task).ok());
  EXPECT_EQ(task.state(), v1::TASK_STATE_SUCCEEDED);
  EXPECT_EQ(task.reason(), "placed hammer in the tools zone after 1 attempt(s)");
  EXPECT_EQ(task.objects_placed(), 1);
  EXPECT_TRUE(task.has_finished_time());

  // WatchTask: the stored events, in order, the last one carrying the terminal state.
  grpc::ClientContext watch_context;
  watch_context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::WatchTaskRequest watch;
  watch.set_task_id(first);
  auto reader = stub->WatchTask(&watch_context, watch);
  std::vector<v1::TaskEvent> events;
  v1::TaskEvent event;
  while (reader->Read(&event)) events.push_back(event);
  ASSERT_TRUE(reader->Finish().ok());
  ASSERT_GE(events.size(), 10u);
  for (size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].sequence(), static_cast<int64_t>(i + 1));
  }
  EXPECT_EQ(events.front().stage(), "task_started");
  EXPECT_EQ(events.back().stage(), "task_finished");
  EXPECT_EQ(events.back().task_state(), v1::TASK_STATE_SUCCEEDED);

  // GetTaskArtifacts: the summary lists the same events.
  grpc::ClientContext artifacts_context;
  v1::GetTaskArtifactsRequest artifacts_request;
  artifacts_request.set_task_id(first);
  v1::TaskArtifacts artifacts;
  ASSERT_TRUE(stub->GetTaskArtifacts(&artifacts_context, artifacts_request, &artifacts).ok());
  const v1::Artifact* summary = nullptr;
  for (const v1::Artifact& a : artifacts.artifacts()) {
    if (a.name() == "summary.json") summary = &a;
  }
  ASSERT_NE(summary, nullptr);
  const nlohmann::json j = nlohmann::json::parse(summary->content());
  ASSERT_TRUE(j.contains("events"));
  ASSERT_EQ(j["events"].size(), events.size());
  EXPECT_EQ(j["events"].back()["stage"], "task_finished");
  EXPECT_EQ(j["events"].back()["sequence"], static_cast<int64_t>(events.size()));

  // CancelTask: it has ended.
  grpc::ClientContext cancel_context;
  v1::CancelTaskRequest cancel;
  cancel.set_task_id(first);
  v1::Task cancelled;
  const grpc::Status refused = stub->CancelTask(&cancel_context, cancel, &cancelled);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_THAT(refused.error_message(), HasSubstr("already ended: SUCCEEDED"));

  // Its idempotency key still names it.
  grpc::ClientContext again_context;
  v1::SubmitTaskRequest again;
  again.set_instruction("put the hammer in the tools zone");
  again.mutable_robot()->set_name("sim-0");
  again.set_client_id("retention");
  again.set_idempotency_key("key-0");
  v1::SubmitTaskResponse again_response;
  ASSERT_TRUE(stub->SubmitTask(&again_context, again, &again_response).ok());
  EXPECT_EQ(again_response.task_id(), first);
  EXPECT_TRUE(again_response.already_existed());

  // ListTasks: everything (fewer than kMaxListedTasks), or the newest page_size, oldest first.
  const auto list = [&](int page_size) {
    grpc::ClientContext context;
    v1::ListTasksRequest request;
    request.set_page_size(page_size);
    v1::ListTasksResponse response;
    EXPECT_TRUE(stub->ListTasks(&context, request, &response).ok());
    std::vector<std::string> listed;
    for (const v1::Task& t : response.tasks()) listed.push_back(t.task_id());
    return listed;
  };
  EXPECT_EQ(list(0), ids);
  EXPECT_EQ(list(5), std::vector<std::string>(ids.end() - 5, ids.end()));
  EXPECT_EQ(list(kMaxListedTasks + 1), ids);
  server.Shutdown();
}

// The store keeps the newest max_finished_tasks_stored finished tasks (plus at most one
// batch): after 100 tasks with a bound of 10, the first prune (at the 64th finished task) left
// 10 and 36 more finished since. The pruned ones answer NOT_FOUND; a QUEUED or RUNNING task is
// never pruned (TaskStore level, below).
TEST(CoordinatorRetention, TheStoreKeepsOnlyTheNewestFinishedTasks) {
  const std::string dir = FreshDir("coord_store_retention");
  auto world = HammerWorld();
  TaskManagerOptions options;
  options.data_dir = dir;
  options.max_finished_tasks_in_memory = kInMemory;
  options.max_finished_tasks_stored = 10;
  absl::StatusOr<std::unique_ptr<TaskManager>> manager =
      TaskManager::Create(options, {world->MakeStages("sim-0")});
  ASSERT_THAT(manager, IsOk());
  constexpr int kRun = 100;
  std::vector<std::string> ids;
  for (int i = 0; i < kRun; ++i) {
    TaskSpec spec;
    spec.instruction = "put the hammer in the tools zone";
    spec.robot = "sim-0";
    spec.client_id = "store-retention";
    spec.idempotency_key = absl::StrCat("key-", i);
    absl::StatusOr<std::string> id = (*manager)->Submit(spec);
    ASSERT_THAT(id, IsOk());
    ids.push_back(*id);
    ASSERT_THAT((*manager)->WaitUntilDone(*id, absl::Seconds(10)), IsOk());
  }
  EXPECT_THAT((*manager)->Get(ids.front()).status(),
              StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  EXPECT_THAT((*manager)->Get(ids[kPruneEveryFinished - 11]).status(),
              StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  EXPECT_THAT((*manager)->Get(ids[kPruneEveryFinished - 10]), IsOk());
  EXPECT_THAT((*manager)->Get(ids.back()), IsOk());
  (*manager)->Shutdown();
  manager->reset();

  absl::StatusOr<std::unique_ptr<TaskStore>> store = TaskStore::Open(dir);
  ASSERT_THAT(store, IsOk());
  absl::StatusOr<std::vector<TaskRecord>> stored = (*store)->LoadTasks();
  ASSERT_THAT(stored, IsOk());
  ASSERT_EQ(stored->size(), static_cast<size_t>(kRun - (kPruneEveryFinished - 10)));
  EXPECT_EQ(stored->front().id, ids[kPruneEveryFinished - 10]);
  // A pruned task's idempotency key is free again.
  absl::StatusOr<std::optional<std::string>> holder =
      (*store)->FindByIdempotencyKey("store-retention", "key-0");
  ASSERT_THAT(holder, IsOk());
  EXPECT_FALSE(holder->has_value());
  std::filesystem::remove_all(dir);
}

TEST(CoordinatorRetention, PruningKeepsUnfinishedTasksAndRefusesANegativeBound) {
  const std::string dir = FreshDir("coord_store_prune");
  absl::StatusOr<std::unique_ptr<TaskStore>> store = TaskStore::Open(dir);
  ASSERT_THAT(store, IsOk());
  const TaskState states[] = {TaskState::kSucceeded, TaskState::kQueued,    TaskState::kFailed,
                              TaskState::kRunning,   TaskState::kCancelled, TaskState::kSucceeded};
  for (int i = 0; i < 6; ++i) {
    TaskRecord r;
    r.id = absl::StrCat("task-", i);
    r.submit_order = i + 1;
    r.state = states[i];
    ASSERT_THAT((*store)->Insert(r), IsOk());
    TaskEvent e;
    e.task_id = r.id;
    e.sequence = 1;
    ASSERT_THAT((*store)->AppendEvent(e), IsOk());
  }
  EXPECT_THAT((*store)->PruneFinishedTasks(-1),
              StatusIs(absl::StatusCode::kInvalidArgument, ::testing::_));
  absl::StatusOr<int64_t> pruned = (*store)->PruneFinishedTasks(1);
  ASSERT_THAT(pruned, IsOk());
  EXPECT_EQ(*pruned, 3);  // 0, 2 and 4 go; 5 (the newest finished) stays
  absl::StatusOr<std::vector<TaskRecord>> left = (*store)->LoadTasks();
  ASSERT_THAT(left, IsOk());
  std::vector<std::string> ids;
  for (const TaskRecord& r : *left) ids.push_back(r.id);
  EXPECT_EQ(ids, (std::vector<std::string>{"task-1", "task-3", "task-5"}));
  absl::StatusOr<std::vector<TaskEvent>> events = (*store)->LoadEvents("task-0", 0);
  ASSERT_THAT(events, IsOk());
  EXPECT_TRUE(events->empty());
  pruned = (*store)->PruneFinishedTasks(0);
  ASSERT_THAT(pruned, IsOk());
  EXPECT_EQ(*pruned, 1);
  std::filesystem::remove_all(dir);
}

TEST(CoordinatorRetention, AStoreBoundBelowTheMemoryBoundIsRefused) {
  TaskManagerOptions options;
  options.data_dir = ::testing::TempDir();
  options.max_finished_tasks_in_memory = 100;
  options.max_finished_tasks_stored = 99;
  auto world = HammerWorld();
  EXPECT_THAT(TaskManager::Create(options, {world->MakeStages("sim-0")}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("max_finished_tasks_stored must be 0 (no bound) or >= "
                                 "max_finished_tasks_in_memory (100), got 99")));
}

}  // namespace
}  // namespace clasp::coordinator
