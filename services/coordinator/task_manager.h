#pragma once
// Task management on top of the closed loop: submission with validation, idempotency and
// per-client limits; one task at a time per robot (a FIFO queue per robot), many robots at once
// on a bounded worker pool; cancellation; event streaming (replay + live); durability in
// SQLite. Pure C++ — the gRPC adapter maps each method onto one RPC.
//
// Durability: every task and event is written through to `<data_dir>/coordinator.db`. On
// Create(), QUEUED tasks are queued again in submission order. A task found RUNNING (the process
// died or was shut down mid-task) resumes when its robot's world survived the restart
// (RobotStages::world_kept_across_restart): it goes to the front of its robot's queue, and when
// its turn comes the arm is read — asleep at its sleep pose with nothing in the gripper, it
// resumes from a new observation without its scene setup (the world is as the interrupted run
// left it), with the attempts it began still spent (LoopOptions::first_attempt); otherwise it
// FAILS with reason "interrupted by restart; not resumed: <why>". A `task_resumed` event says
// which. A half-executed grasp is never continued: the loop starts again from perception.
//
// Memory: queued and running tasks are held in memory, and at most
// max_finished_tasks_in_memory finished ones (with their events; the most recently finished).
// Older finished tasks are read back from the store by Get, Watch, WaitUntilDone, Cancel and
// List, so memory depends on the configuration, not on uptime. There is no store-less mode: a
// data_dir is required.

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/coordinator/cancel.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/stages.h"
#include "services/coordinator/task_event.h"
#include "services/coordinator/task_store.h"
#include "services/coordinator/worker_pool.h"

namespace clasp::coordinator {

// Bounds on a client's strings, in bytes. Submit refuses longer ones (nothing that long is
// stored); the RPC edge checks the same bounds before anything else.
inline constexpr int kMaxClientIdBytes = 128;
inline constexpr int kMaxIdempotencyKeyBytes = 128;
inline constexpr int kMaxRobotNameBytes = 128;

// Most tasks one List() call returns (the newest ones): a reply stays well under gRPC's 4 MiB
// default receive limit (a task is at most ~1 KB on the wire) whatever the store holds.
inline constexpr int kMaxListedTasks = 1000;

// A client's string as error messages show it: single-quoted, at most its first 32 bytes
// (then "...(N bytes)"), bytes outside printable ASCII hex-escaped. Errors never echo more, so
// a huge id cannot blow up the status (gRPC carries the message in a size-limited header).
std::string QuoteForMessage(std::string_view s);

// The store is pruned of old finished tasks once per this many finished tasks (a batch of
// deletes instead of one each; TaskManagerOptions::max_finished_tasks_stored).
inline constexpr int kPruneEveryFinished = 64;

struct TaskManagerOptions {
  std::string data_dir;            // required: where coordinator.db lives
  int worker_threads = 4;          // tasks running at once (across robots), >= 1
  int stage_threads = 4;           // ASYNC background pool shared by all tasks, >= 1
  int max_queued_per_client = 16;  // QUEUED tasks one client_id may have, >= 1
  // QUEUED tasks across all clients, >= 1: client ids are the clients' to choose, so the
  // per-client bound alone does not bound the queues.
  int max_queued_tasks = 1000;
  // Finished tasks (and their events) kept in memory, the most recently finished, >= 0;
  // older ones are read from the store. Each costs its events: ~30 KB in the soak (~31 events).
  int max_finished_tasks_in_memory = 1000;
  // Finished tasks kept in the store (coordinator.db), the newest by submission; older ones
  // (with their events) are deleted, a batch every kPruneEveryFinished finished tasks, so the
  // store holds at most this many plus that batch. 0 = keep every task. Otherwise
  // >= max_finished_tasks_in_memory. ~17 KB of disk a task with its events (the soak).
  int64_t max_finished_tasks_stored = 10000;
  int max_attempts_limit = 10;     // upper bound accepted for TaskSpec::max_attempts
  int max_instruction_chars = 500;  // bytes of TaskSpec::instruction
  int max_objects = 30;  // sort-the-table bound (LoopOptions::max_objects)
  StageTimeouts timeouts;
  RetryPolicy retry;
  // Where every task's attempt frames are kept for GetTaskArtifacts (LoopOptions::artifacts);
  // may be null (nothing kept).
  std::shared_ptr<AttemptRecorder> artifacts;
};

// What a TaskManager holds in memory right now (Footprint()): each count is bounded by the
// options, whatever the uptime.
struct TaskManagerFootprint {
  int tasks_in_memory = 0;           // queued + running + finished_tasks_in_memory
  int finished_tasks_in_memory = 0;  // <= max_finished_tasks_in_memory (unless the disk fails)
  int queued_tasks = 0;              // <= max_queued_tasks
  int64_t events_in_memory = 0;      // events of the tasks in memory
};

class TaskManager {
 public:
  // Opens the store, recovers earlier tasks (see the file comment) and starts the workers.
  // INVALID_ARGUMENT for an empty data_dir, no robots, duplicate robot names, incomplete stages
  // or non-positive limits; INTERNAL when the store cannot be opened.
  static absl::StatusOr<std::unique_ptr<TaskManager>> Create(TaskManagerOptions options,
                                                             std::vector<RobotStages> robots);
  // Shutdown().
  ~TaskManager();
  TaskManager(const TaskManager&) = delete;
  TaskManager& operator=(const TaskManager&) = delete;

  // Queues a task and returns its id. Same non-empty (client_id, idempotency_key) as an
  // earlier task with the same instruction, robot, policy and max_attempts → that task's id (also
  // across restarts); with a different spec → ALREADY_EXISTS. INVALID_ARGUMENT naming the field
  // for an empty or overlong instruction, a client_id, idempotency_key or robot longer than its
  // bound above (checked first), an unknown robot or policy, max_attempts outside
  // [1, max_attempts_limit] or a deadline already past; RESOURCE_EXHAUSTED when the client
  // already has max_queued_per_client queued tasks, or max_queued_tasks are queued in all;
  // UNAVAILABLE after Shutdown(); the store's error if the idempotency lookup fails.
  absl::StatusOr<std::string> Submit(const TaskSpec& spec);

  // The task's current record, from memory or, for a task finished long ago, the store.
  // NOT_FOUND naming task_id; the store's error (INTERNAL, UNAVAILABLE) if it cannot be read.
  absl::StatusOr<TaskRecord> Get(const std::string& task_id) const;

  // The newest `limit` tasks (<= 0 or above kMaxListedTasks: kMaxListedTasks), optionally only
  // those in `state`, in submission order (oldest of them first); finished tasks no longer in
  // memory come from the store. If the store cannot be read, only the tasks in memory.
  std::vector<TaskRecord> List(std::optional<TaskState> state = std::nullopt,
                               int limit = kMaxListedTasks) const;

  // A queued task becomes CANCELLED at once; a running one stops at its next step (its token
  // is cancelled and the robot's controller Stop() is called) and becomes CANCELLED when the
  // loop returns. NOT_FOUND for an unknown id; FAILED_PRECONDITION if the task already ended.
  absl::Status Cancel(const std::string& task_id);

  // Calls on_event for every event of the task with sequence >= from_sequence: stored ones
  // first, then live ones as they happen, and returns OK once the task has ended and every
  // event was delivered (or on_event returned false). Each event carries the task's state as
  // it was recorded (TaskEvent::task_state); the last one, task_finished, is recorded together
  // with the terminal state, so it carries the state Get() returns from then on. NOT_FOUND for an
  // unknown id, INVALID_ARGUMENT for from_sequence < 0, CANCELLED when `stop` fires first (the
  // caller's stream went away). on_event runs on the calling thread without internal locks held.
  // A finished task no longer in memory replays its stored events (the store's error if they
  // cannot be read).
  absl::Status Watch(const std::string& task_id, int64_t from_sequence,
                     const std::function<bool(const TaskEvent&)>& on_event,
                     const CancelToken& stop = CancelToken()) const;

  // Blocks until the task has ended; DEADLINE_EXCEEDED after `timeout`, NOT_FOUND if unknown.
  absl::StatusOr<TaskRecord> WaitUntilDone(const std::string& task_id,
                                           absl::Duration timeout) const;

  std::vector<std::string> robot_names() const;

  // What is held in memory now (for monitoring, and for tests of the bounds).
  TaskManagerFootprint Footprint() const;

  // Stops accepting tasks, cancels running ones (controllers stopped) and joins the workers.
  // Queued tasks stay QUEUED and running ones stay RUNNING in the store, exactly as after a
  // crash, so the next Create() re-queues and fails them respectively. Idempotent.
  void Shutdown();

 private:
  struct Entry;
  struct Robot {
    RobotStages stages;
    std::deque<std::string> queue;  // task ids, submission order
    bool busy = false;
  };
  class Sink;

  TaskManager(TaskManagerOptions options, std::unique_ptr<TaskStore> store);
  absl::Status Recover();
  // A task that is not in memory, from the store: NOT_FOUND naming task_id if not stored.
  absl::StatusOr<TaskRecord> LoadStored(const std::string& task_id) const;
  // Replays a stored (finished) task's events from from_sequence; see Watch.
  absl::Status ReplayStored(const std::string& task_id, int64_t from_sequence,
                            const std::function<bool(const TaskEvent&)>& on_event,
                            const CancelToken& stop) const;
  // The task has just ended: it joins the finished tasks in memory, and the oldest finished
  // ones beyond max_finished_tasks_in_memory leave memory. mu_ held.
  void RetireLocked(const std::string& task_id);
  // Every kPruneEveryFinished retirements, deletes the finished tasks beyond
  // max_finished_tasks_stored from the store. mu_ held.
  void PruneStoreLocked();
  // Rewrites a task whose earlier writes failed (record and every event); true when the store
  // then holds all of it. mu_ held.
  bool RepersistLocked(Entry& entry);
  void WorkerLoop();
  // What RunLoopOf learnt that EndTask needs.
  struct TaskRun {
    int earlier_attempts = 0;  // spent before a restart (a resumed task)
    bool setup_ok = true;
  };
  void RunTask(const std::shared_ptr<Entry>& entry, Robot& robot);
  // The resume check (a task interrupted by a restart), the scene setup, then the loop.
  absl::StatusOr<LoopResult> RunLoopOf(Entry& entry, Robot& robot, EventSink& sink, TaskRun& run);
  // Records the task's end: state, reason, counts and its one task_finished event.
  void EndTask(const std::shared_ptr<Entry>& entry, Robot& robot,
               const absl::StatusOr<LoopResult>& result, const TaskRun& run);
  // Assigns the next sequence and the task's current state, keeps, persists and broadcasts an
  // event. mu_ held.
  void AppendEventLocked(Entry& entry, TaskEvent event);
  void PersistLocked(Entry& entry);
  absl::Status ValidateSpec(const TaskSpec& spec) const;

  const TaskManagerOptions options_;
  std::unique_ptr<TaskStore> store_;
  std::unique_ptr<WorkerPool> stage_pool_;

  mutable std::mutex mu_;
  std::condition_variable work_cv_;
  mutable std::condition_variable event_cv_;
  // Queued, running and the most recently finished tasks (see the file comment). Idempotency
  // keys are looked up in the store (its unique index), so no per-key map grows with uptime.
  std::map<std::string, std::shared_ptr<Entry>> tasks_;
  std::deque<std::string> finished_;  // finished task ids in tasks_, oldest end first
  int finished_since_prune_ = 0;      // retirements since the store was last pruned
  std::map<std::string, Robot> robots_;
  int64_t next_order_ = 1;
  bool stopping_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace clasp::coordinator
