#pragma once
// Durable task and event storage: one SQLite database (WAL mode) in a data directory. The task
// manager writes through every state change and event, and reloads them on restart.

#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/task_event.h"

struct sqlite3;
struct sqlite3_stmt;

namespace clasp::coordinator {

// What a client asks for.
struct TaskSpec {
  std::string instruction;  // natural language, 1..500 characters
  int max_attempts = 3;     // Algorithm 1's M, 1..10 by default limits
  Policy policy = Policy::kAsync;
  std::string robot;            // a robot the manager knows
  std::string client_id;        // for per-client limits; may be empty ("anonymous")
  std::string idempotency_key;  // optional; same (client_id, key) gives the same task
  absl::Time deadline = absl::InfiniteFuture();  // whole task, absolute
  // Robot-specific setup applied when the task starts (a simulated robot's scene, as the
  // serialized clasp.v1.RobotSpec); empty = none. Opaque to the manager.
  std::string setup;
};

struct TaskRecord {
  std::string id;
  int64_t submit_order = 0;  // increasing in submission order (also across restarts)
  TaskSpec spec;
  TaskState state = TaskState::kQueued;
  std::string reason;  // why it ended (or "" while queued/running)
  absl::Time created = absl::InfinitePast();
  absl::Time started = absl::InfinitePast();
  absl::Time finished = absl::InfinitePast();
  int objects_placed = 0;
  int objects_total = 0;
  int attempts = 0;
  int64_t last_sequence = 0;  // highest event sequence stored for the task
};

class TaskStore {
 public:
  // Opens (creating if needed) `<data_dir>/coordinator.db`, creating data_dir itself too.
  // INVALID_ARGUMENT for an empty data_dir; INTERNAL when SQLite cannot open or migrate it.
  static absl::StatusOr<std::unique_ptr<TaskStore>> Open(const std::string& data_dir);
  ~TaskStore();
  TaskStore(const TaskStore&) = delete;
  TaskStore& operator=(const TaskStore&) = delete;

  // Adds a task. ALREADY_EXISTS when the id, or a non-empty (client_id, idempotency_key), is
  // taken. The record's last_sequence is ignored.
  absl::Status Insert(const TaskRecord& record);
  // Rewrites the mutable fields (state, reason, times, counters). NOT_FOUND for an unknown id.
  absl::Status Update(const TaskRecord& record);
  // Stores one event (its task_id and sequence set). ALREADY_EXISTS for a repeated sequence.
  absl::Status AppendEvent(const TaskEvent& event);

  // Every task, in submission order, with last_sequence filled in. Reads the whole table:
  // for tools and tests; the task manager reads only what it needs (below).
  absl::StatusOr<std::vector<TaskRecord>> LoadTasks() const;
  // The QUEUED and RUNNING tasks, in submission order, with last_sequence filled in (what a
  // restart must act on; finished tasks stay on disk).
  absl::StatusOr<std::vector<TaskRecord>> LoadUnfinishedTasks() const;
  // One task, with last_sequence filled in. NOT_FOUND naming task_id when it is not stored.
  absl::StatusOr<TaskRecord> LoadTask(const std::string& task_id) const;
  // The newest `limit` (>= 1) tasks, only those in `state` if given, in submission order
  // (oldest of them first), with last_sequence filled in. INVALID_ARGUMENT for limit < 1.
  absl::StatusOr<std::vector<TaskRecord>> LoadNewestTasks(std::optional<TaskState> state,
                                                          int limit) const;
  // The highest submit_order stored, 0 when there is no task.
  absl::StatusOr<int64_t> MaxSubmitOrder() const;
  // The task's events with sequence >= from_sequence, in order.
  absl::StatusOr<std::vector<TaskEvent>> LoadEvents(const std::string& task_id,
                                                    int64_t from_sequence) const;
  // Deletes every finished (SUCCEEDED, FAILED, CANCELLED) task but the newest `keep` (>= 0,
  // by submission order), with its events, in one transaction; QUEUED and RUNNING tasks stay.
  // Returns how many tasks went. Their ids then answer NOT_FOUND, and their idempotency keys
  // are free again. SQLite reuses the freed pages, so the file stops growing.
  absl::StatusOr<int64_t> PruneFinishedTasks(int64_t keep);
  // The task id holding (client_id, key), if any.
  absl::StatusOr<std::optional<std::string>> FindByIdempotencyKey(const std::string& client_id,
                                                                  const std::string& key) const;

  const std::string& path() const { return path_; }

 private:
  TaskStore(sqlite3* db, std::string path) : db_(db), path_(std::move(path)) {}
  absl::Status Exec(const char* sql) const;
  // Runs a SELECT of kTaskColumns (`sql` starts after the column list: "FROM tasks ...") with
  // integer/text parameters bound by `bind`, and reads every row. mu_ held.
  absl::StatusOr<std::vector<TaskRecord>> SelectTasksLocked(
      const std::string& sql, const std::function<void(sqlite3_stmt*)>& bind) const;

  mutable std::mutex mu_;
  sqlite3* db_;
  std::string path_;
};

}  // namespace clasp::coordinator
