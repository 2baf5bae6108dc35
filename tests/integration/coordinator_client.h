#pragma once
// Test helpers for driving the coordinator over gRPC: run a task to its end, watch until an
// event, wait for a final state, and summarise events for failure messages.

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"

namespace clasp::testing {

inline bool IsFinal(v1::TaskState state) {
  return state == v1::TASK_STATE_SUCCEEDED || state == v1::TASK_STATE_FAILED ||
         state == v1::TASK_STATE_CANCELLED;
}

// One line per event: sequence, stage, attempt, decision, status and message.
inline std::string EventLog(const std::vector<v1::TaskEvent>& events) {
  std::string log;
  for (const v1::TaskEvent& e : events) {
    absl::StrAppend(&log, e.sequence(), " ", e.stage(), " #", e.object_index(), ".", e.attempt(),
                    e.speculative() ? " (speculative)" : "", " ", e.decision(),
                    e.status_code() != 0 ? absl::StrCat(" code=", e.status_code()) : "", " ",
                    e.message(), "\n");
  }
  return log;
}

inline std::optional<v1::Task> GetTask(v1::CoordinatorService::Stub& stub,
                                       const std::string& task_id) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::GetTaskRequest req;
  req.set_task_id(task_id);
  v1::Task task;
  if (!stub.GetTask(&ctx, req, &task).ok()) return std::nullopt;
  return task;
}

// Submits through RunTask, collects every event, and returns the final task (nullopt if the
// stream or GetTask failed).
inline std::optional<v1::Task> RunToEnd(v1::CoordinatorService::Stub& stub,
                                        const v1::SubmitTaskRequest& req,
                                        std::vector<v1::TaskEvent>* events) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(5));
  auto reader = stub.RunTask(&ctx, req);
  v1::TaskEvent e;
  std::string task_id;
  while (reader->Read(&e)) {
    task_id = e.task_id();
    events->push_back(e);
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok() || task_id.empty()) {
    ADD_FAILURE() << "RunTask: code " << status.error_code() << " " << status.error_message();
    return std::nullopt;
  }
  return GetTask(stub, task_id);
}

inline std::optional<std::string> Submit(v1::CoordinatorService::Stub& stub,
                                         const v1::SubmitTaskRequest& req,
                                         grpc::Status* status = nullptr) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::SubmitTaskResponse resp;
  const grpc::Status s = stub.SubmitTask(&ctx, req, &resp);
  if (status != nullptr) *status = s;
  if (!s.ok()) return std::nullopt;
  return resp.task_id();
}

// Follows WatchTask from the first event until `stop_at` returns true for an event (true) or
// the stream ends or `timeout` passes (false). Every event seen is appended to `events`.
inline bool WatchUntil(v1::CoordinatorService::Stub& stub, const std::string& task_id,
                       const std::function<bool(const v1::TaskEvent&)>& stop_at,
                       absl::Duration timeout, std::vector<v1::TaskEvent>* events) {
  grpc::ClientContext ctx;
  ctx.set_deadline(absl::ToChronoTime(absl::Now() + timeout));
  v1::WatchTaskRequest req;
  req.set_task_id(task_id);
  auto reader = stub.WatchTask(&ctx, req);
  v1::TaskEvent e;
  while (reader->Read(&e)) {
    events->push_back(e);
    if (stop_at(e)) {
      ctx.TryCancel();
      reader->Finish();
      return true;
    }
  }
  reader->Finish();
  return false;
}

// Polls GetTask until the task is in a final state; nullopt on timeout or if it is unknown.
inline std::optional<v1::Task> WaitForEnd(v1::CoordinatorService::Stub& stub,
                                          const std::string& task_id, absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    std::optional<v1::Task> task = GetTask(stub, task_id);
    if (task && IsFinal(task->state())) return task;
    absl::SleepFor(absl::Milliseconds(100));
  }
  return std::nullopt;
}

}  // namespace clasp::testing
