#include "services/coordinator/task_manager.h"

#include <algorithm>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "services/common/status_macros.h"
#include "services/coordinator/coordinator_metrics.h"
#include "services/coordinator/resume.h"

namespace clasp::coordinator {

struct TaskManager::Entry {
  TaskRecord record;
  std::vector<TaskEvent> events;  // every event, sequence 1..n
  CancelToken cancel;
  bool cancel_requested = false;
  // The loop's task_finished event, held back until RunTask has set the terminal state: it is
  // recorded together with that state, so no reader sees a finished task RUNNING.
  std::optional<TaskEvent> pending_finish;
  // A write of the record or of an event failed: the store's copy is incomplete, so the task
  // leaves memory only once RepersistLocked has rewritten it.
  bool store_stale = false;
  // Interrupted by a restart and queued again: RunTask checks the arm before resuming.
  bool resuming = false;
};

// Routes one task's loop events into the manager.
class TaskManager::Sink : public EventSink {
 public:
  Sink(TaskManager* manager, std::shared_ptr<Entry> entry)
      : manager_(manager), entry_(std::move(entry)) {}
  void Emit(TaskEvent event) override {
    std::lock_guard<std::mutex> lock(manager_->mu_);
    if (event.stage == EventStage::kTaskFinished) {
      entry_->pending_finish = std::move(event);
      return;
    }
    manager_->AppendEventLocked(*entry_, std::move(event));
  }

 private:
  TaskManager* manager_;
  std::shared_ptr<Entry> entry_;
};

namespace {

std::string NewTaskId() {
  static std::mt19937_64 rng(std::random_device{}() ^
                             static_cast<uint64_t>(absl::ToUnixNanos(absl::Now())));
  static std::mutex mu;
  std::lock_guard<std::mutex> lock(mu);
  return absl::StrFormat("task-%016x", rng());
}

bool SameSpec(const TaskSpec& a, const TaskSpec& b) {
  return a.instruction == b.instruction && a.robot == b.robot && a.policy == b.policy &&
         a.max_attempts == b.max_attempts;
}

// Length bounds first: nothing longer is stored, looked up or echoed whole.
absl::Status ValidateClientStrings(const TaskSpec& spec) {
  const auto check = [](const char* field, const std::string& value, int limit) {
    if (static_cast<int>(value.size()) <= limit) return absl::OkStatus();
    return absl::InvalidArgumentError(
        absl::StrCat(field, " is ", value.size(), " bytes long (limit ", limit, ")"));
  };
  if (absl::Status s = check("client_id", spec.client_id, kMaxClientIdBytes); !s.ok()) return s;
  if (absl::Status s = check("idempotency_key", spec.idempotency_key, kMaxIdempotencyKeyBytes);
      !s.ok()) {
    return s;
  }
  return check("robot", spec.robot, kMaxRobotNameBytes);
}

absl::Status TaskNotFound(const std::string& task_id) {
  return absl::NotFoundError(absl::StrCat("task_id ", QuoteForMessage(task_id), " not found"));
}

// Events stored before events carried a state: the loop's steps ran while RUNNING; a last
// task_finished is the task's end. `events` must run to the task's last stored event.
void FillMissingStates(const TaskRecord& record, std::vector<TaskEvent>& events) {
  for (TaskEvent& e : events) {
    if (e.task_state != TaskState::kUnspecified) continue;
    const bool last = &e == &events.back() && e.sequence >= record.last_sequence;
    e.task_state = last && e.stage == EventStage::kTaskFinished && IsTerminal(record.state)
                       ? record.state
                       : TaskState::kRunning;
  }
}

// Reads the arm of a task that a restart interrupted and emits its task_resumed event: OK to
// go on, else FAILED_PRECONDITION "interrupted by restart; not resumed: <why>".
absl::Status ResumeOrSayWhyNot(const RobotStages& stages, const AttemptsSoFar& so_far,
                               absl::Time task_deadline, EventSink& sink) {
  TaskEvent e;
  e.stage = EventStage::kTaskResumed;
  e.start = absl::Now();
  const absl::Time deadline = std::min(task_deadline, e.start + absl::Seconds(10));
  const absl::StatusOr<ArmReading> arm = stages.controller->ReadArm(deadline);
  const absl::Status at_rest = arm.ok() ? CheckArmAsleepAndEmpty(*arm) : arm.status();
  e.end = absl::Now();
  e.inputs = absl::StrCat(so_far.attempts, " attempt(s) spent before the restart");
  if (at_rest.ok()) {
    e.decision = "resumed";
    e.message = absl::StrCat(
        "the arm is asleep with nothing held: the loop starts again from a new observation of "
        "the world the interrupted run left (a pick-and-place goes on at attempt ",
        so_far.last_attempt + 1, ")");
  } else {
    e.decision = "not resumed";
    e.code = at_rest.code();
    e.message = std::string(at_rest.message());
  }
  sink.Emit(std::move(e));
  if (at_rest.ok()) return absl::OkStatus();
  return absl::FailedPreconditionError(
      absl::StrCat("interrupted by restart; not resumed: ", at_rest.message()));
}

TaskEvent FinishEvent(const std::string& message) {
  TaskEvent e;
  e.stage = EventStage::kTaskFinished;
  e.start = e.end = absl::Now();
  e.decision = "failed";
  e.message = message;
  return e;
}

}  // namespace

std::string QuoteForMessage(std::string_view s) {
  constexpr size_t kMaxQuotedBytes = 32;
  std::string out = "'";
  for (const char c : s.substr(0, kMaxQuotedBytes)) {
    if (c >= 0x20 && c < 0x7f && c != '\\' && c != '\'') {
      out.push_back(c);
    } else {
      absl::StrAppend(&out, absl::StrFormat("\\x%02x", static_cast<unsigned char>(c)));
    }
  }
  out.push_back('\'');
  if (s.size() > kMaxQuotedBytes) absl::StrAppend(&out, "... (", s.size(), " bytes)");
  return out;
}

absl::StatusOr<std::unique_ptr<TaskManager>> TaskManager::Create(TaskManagerOptions options,
                                                                 std::vector<RobotStages> robots) {
  if (options.data_dir.empty()) return absl::InvalidArgumentError("data_dir is empty");
  if (robots.empty()) return absl::InvalidArgumentError("robots is empty");
  if (options.worker_threads < 1 || options.stage_threads < 1 ||
      options.max_queued_per_client < 1 || options.max_queued_tasks < 1 ||
      options.max_attempts_limit < 1 || options.max_instruction_chars < 1 ||
      options.max_objects < 1) {
    return absl::InvalidArgumentError(
        "worker_threads, stage_threads, max_queued_per_client, max_queued_tasks, "
        "max_attempts_limit, max_instruction_chars and max_objects must all be >= 1");
  }
  if (options.max_finished_tasks_in_memory < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_finished_tasks_in_memory must be >= 0, got ", options.max_finished_tasks_in_memory));
  }
  if (options.max_finished_tasks_stored < 0 ||
      (options.max_finished_tasks_stored > 0 &&
       options.max_finished_tasks_stored < options.max_finished_tasks_in_memory)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_finished_tasks_stored must be 0 (no bound) or >= max_finished_tasks_in_memory (",
        options.max_finished_tasks_in_memory, "), got ", options.max_finished_tasks_stored));
  }
  absl::StatusOr<std::unique_ptr<TaskStore>> store = TaskStore::Open(options.data_dir);
  if (!store.ok()) return store.status();
  std::unique_ptr<TaskManager> m(new TaskManager(std::move(options), std::move(*store)));
  for (RobotStages& r : robots) {
    if (absl::Status s = r.Validate(); !s.ok()) return s;
    if (m->robots_.count(r.robot_name) > 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("robot_name '", r.robot_name, "' is configured twice"));
    }
    const std::string name = r.robot_name;
    m->robots_[name].stages = std::move(r);
  }
  if (absl::Status s = m->Recover(); !s.ok()) return s;
  for (int i = 0; i < m->options_.worker_threads; ++i) {
    m->workers_.emplace_back([mp = m.get()] { mp->WorkerLoop(); });
  }
  return m;
}

TaskManager::TaskManager(TaskManagerOptions options, std::unique_ptr<TaskStore> store)
    : options_(std::move(options)),
      store_(std::move(store)),
      stage_pool_(std::make_unique<WorkerPool>(options_.stage_threads)) {}

TaskManager::~TaskManager() { Shutdown(); }

absl::Status TaskManager::Recover() {
  absl::StatusOr<int64_t> max_order = store_->MaxSubmitOrder();
  if (!max_order.ok()) return max_order.status();
  // Only what a restart acts on is loaded; finished tasks stay on disk until asked for.
  absl::StatusOr<std::vector<TaskRecord>> records = store_->LoadUnfinishedTasks();
  if (!records.ok()) return records.status();
  std::lock_guard<std::mutex> lock(mu_);
  next_order_ = *max_order + 1;
  for (TaskRecord& r : *records) {
    auto entry = std::make_shared<Entry>();
    absl::StatusOr<std::vector<TaskEvent>> events = store_->LoadEvents(r.id, 0);
    if (!events.ok()) return events.status();
    entry->events = std::move(*events);
    FillMissingStates(r, entry->events);
    entry->record = std::move(r);
    TaskRecord& rec = entry->record;
    rec.last_sequence = entry->events.empty() ? 0 : entry->events.back().sequence;
    tasks_[rec.id] = entry;
    auto robot = robots_.find(rec.spec.robot);
    // A task that was running when the process went away resumes (first in its robot's queue)
    // only where its world is the one it left.
    if (rec.state == TaskState::kRunning && robot != robots_.end() &&
        robot->second.stages.world_kept_across_restart) {
      rec.state = TaskState::kQueued;
      entry->resuming = true;
      PersistLocked(*entry);
      robot->second.queue.push_front(rec.id);
      QueuedTasksGauge().Increment();
    } else if (rec.state == TaskState::kRunning) {
      rec.state = TaskState::kFailed;
      rec.reason = robot == robots_.end()
                       ? "interrupted by restart"
                       : "interrupted by restart; not resumed: the robot's world did not "
                         "survive the restart";
      CountTaskFinished(rec.state, TaskEndReason::kInterruptedByRestart);
      rec.finished = absl::Now();
      PersistLocked(*entry);
      AppendEventLocked(*entry, FinishEvent(rec.reason));
      RetireLocked(rec.id);
    } else if (rec.state == TaskState::kQueued) {
      if (robot == robots_.end()) {
        rec.state = TaskState::kFailed;
        rec.reason = absl::StrCat("robot '", rec.spec.robot, "' is no longer configured");
        CountTaskFinished(rec.state, TaskEndReason::kRobotNotConfigured);
        rec.finished = absl::Now();
        PersistLocked(*entry);
        AppendEventLocked(*entry, FinishEvent(rec.reason));
        RetireLocked(rec.id);
      } else {
        robot->second.queue.push_back(rec.id);
        QueuedTasksGauge().Increment();
      }
    }
  }
  return absl::OkStatus();
}

void TaskManager::PersistLocked(Entry& entry) {
  // The in-memory record stays authoritative if the disk write fails; the next update, or the
  // rewrite before the task leaves memory, retries.
  if (!store_->Update(entry.record).ok()) entry.store_stale = true;
}

void TaskManager::AppendEventLocked(Entry& entry, TaskEvent event) {
  event.task_id = entry.record.id;
  event.sequence = ++entry.record.last_sequence;
  event.task_state = entry.record.state;
  if (!store_->AppendEvent(event).ok()) entry.store_stale = true;
  entry.events.push_back(std::move(event));
  event_cv_.notify_all();
}

bool TaskManager::RepersistLocked(Entry& entry) {
  if (!entry.store_stale) return true;
  if (!store_->Update(entry.record).ok()) return false;
  for (const TaskEvent& e : entry.events) {
    const absl::Status s = store_->AppendEvent(e);
    if (!s.ok() && !absl::IsAlreadyExists(s)) return false;
  }
  entry.store_stale = false;
  return true;
}

void TaskManager::RetireLocked(const std::string& task_id) {
  finished_.push_back(task_id);
  PruneStoreLocked();
  // Oldest first. A task whose disk copy is incomplete and cannot be rewritten stays (memory
  // over the bound while the disk fails, rather than a task lost); the others go.
  const size_t bound = static_cast<size_t>(options_.max_finished_tasks_in_memory);
  size_t i = 0;
  while (finished_.size() > bound && i < finished_.size()) {
    auto it = tasks_.find(finished_[i]);
    if (it != tasks_.end() && !RepersistLocked(*it->second)) {
      ++i;
      continue;
    }
    // Watchers still holding the entry finish from it; new readers go to the store.
    if (it != tasks_.end()) tasks_.erase(it);
    finished_.erase(finished_.begin() + static_cast<std::ptrdiff_t>(i));
  }
}

void TaskManager::PruneStoreLocked() {
  if (options_.max_finished_tasks_stored == 0) return;
  if (++finished_since_prune_ < kPruneEveryFinished) return;
  // A failed prune (the disk failing: the task writes report that themselves) is retried at
  // the next retirement; nothing else depends on it.
  if (store_->PruneFinishedTasks(options_.max_finished_tasks_stored).ok()) {
    finished_since_prune_ = 0;
  }
}

absl::StatusOr<TaskRecord> TaskManager::LoadStored(const std::string& task_id) const {
  absl::StatusOr<TaskRecord> record = store_->LoadTask(task_id);
  if (absl::IsNotFound(record.status())) return TaskNotFound(task_id);
  return record;
}

absl::Status TaskManager::ReplayStored(const std::string& task_id, int64_t from_sequence,
                                       const std::function<bool(const TaskEvent&)>& on_event,
                                       const CancelToken& stop) const {
  // Only finished tasks leave memory, so what is stored is all there will be.
  absl::StatusOr<TaskRecord> record = LoadStored(task_id);
  if (!record.ok()) return record.status();
  absl::StatusOr<std::vector<TaskEvent>> events =
      store_->LoadEvents(task_id, std::max<int64_t>(from_sequence, 1));
  if (!events.ok()) return events.status();
  FillMissingStates(*record, *events);
  for (const TaskEvent& e : *events) {
    if (stop.cancelled()) return absl::CancelledError("watch stopped by caller");
    if (!on_event(e)) return absl::OkStatus();
  }
  return absl::OkStatus();
}

absl::Status TaskManager::ValidateSpec(const TaskSpec& spec) const {
  if (spec.instruction.empty()) return absl::InvalidArgumentError("instruction is empty");
  if (static_cast<int>(spec.instruction.size()) > options_.max_instruction_chars) {
    return absl::InvalidArgumentError(absl::StrCat("instruction is ", spec.instruction.size(),
                                                   " characters long (limit ",
                                                   options_.max_instruction_chars, ")"));
  }
  if (spec.max_attempts < 1 || spec.max_attempts > options_.max_attempts_limit) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_attempts must be in [1, ", options_.max_attempts_limit, "], got ", spec.max_attempts));
  }
  if (robots_.count(spec.robot) == 0) {
    std::vector<std::string> names;
    for (const auto& [name, robot] : robots_) names.push_back(name);
    return absl::InvalidArgumentError(absl::StrCat("robot ", QuoteForMessage(spec.robot),
                                                   " is not one of: ", absl::StrJoin(names, ", ")));
  }
  if (spec.policy != Policy::kStreaming && spec.policy != Policy::kAsync) {
    return absl::InvalidArgumentError(
        absl::StrCat("policy ", static_cast<int>(spec.policy), " is not known"));
  }
  if (spec.deadline <= absl::Now()) return absl::InvalidArgumentError("deadline is in the past");
  return absl::OkStatus();
}

absl::StatusOr<std::string> TaskManager::Submit(const TaskSpec& spec) {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopping_) return absl::UnavailableError("coordinator is shutting down");
  if (absl::Status s = ValidateClientStrings(spec); !s.ok()) return s;
  // Idempotent resubmission wins over every other check: the task already exists. The store
  // (its unique index, written before a task is accepted) knows every key, also of tasks that
  // have left memory.
  if (!spec.idempotency_key.empty()) {
    absl::StatusOr<std::optional<std::string>> existing =
        store_->FindByIdempotencyKey(spec.client_id, spec.idempotency_key);
    if (!existing.ok()) return existing.status();
    if (existing->has_value()) {
      const std::string& id = **existing;
      auto it = tasks_.find(id);
      absl::StatusOr<TaskRecord> earlier =
          it != tasks_.end() ? absl::StatusOr<TaskRecord>(it->second->record) : LoadStored(id);
      if (!earlier.ok()) return earlier.status();
      if (!SameSpec(earlier->spec, spec)) {
        return absl::AlreadyExistsError(
            absl::StrCat("idempotency_key ", QuoteForMessage(spec.idempotency_key),
                         " already names task ", id, " with a different spec"));
      }
      return id;
    }
  }
  if (absl::Status s = ValidateSpec(spec); !s.ok()) return s;
  // Queued tasks are all in the robots' queues (bounded by max_queued_tasks).
  int queued = 0;
  int queued_by_client = 0;
  for (const auto& [name, robot] : robots_) {
    for (const std::string& id : robot.queue) {
      ++queued;
      queued_by_client += tasks_.at(id)->record.spec.client_id == spec.client_id;
    }
  }
  if (queued_by_client >= options_.max_queued_per_client) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "client_id ", QuoteForMessage(spec.client_id), " already has ", queued_by_client,
        " queued tasks (limit ", options_.max_queued_per_client, ")"));
  }
  if (queued >= options_.max_queued_tasks) {
    return absl::ResourceExhaustedError(absl::StrCat("the coordinator already has ", queued,
                                                     " queued tasks (max_queued_tasks ",
                                                     options_.max_queued_tasks, ")"));
  }

  auto entry = std::make_shared<Entry>();
  TaskRecord& rec = entry->record;
  do {
    rec.id = NewTaskId();
  } while (tasks_.count(rec.id) > 0);
  rec.submit_order = next_order_++;
  rec.spec = spec;
  rec.state = TaskState::kQueued;
  rec.created = absl::Now();
  if (absl::Status s = store_->Insert(rec); !s.ok()) return s;
  tasks_[rec.id] = entry;
  robots_.at(spec.robot).queue.push_back(rec.id);
  QueuedTasksGauge().Increment();
  work_cv_.notify_all();
  return rec.id;
}

absl::StatusOr<TaskRecord> TaskManager::Get(const std::string& task_id) const {
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = tasks_.find(task_id);
    if (it != tasks_.end()) return it->second->record;
  }
  // Not in memory: finished long ago (its stored copy is final), or unknown.
  return LoadStored(task_id);
}

std::vector<TaskRecord> TaskManager::List(std::optional<TaskState> state, int limit) const {
  const size_t n =
      static_cast<size_t>(limit <= 0 ? kMaxListedTasks : std::min(limit, kMaxListedTasks));
  std::lock_guard<std::mutex> lock(mu_);
  // By submission order: the store's newest, then the tasks in memory over them (their record
  // is authoritative should a disk write have failed).
  std::map<int64_t, TaskRecord> newest;
  absl::StatusOr<std::vector<TaskRecord>> stored =
      store_->LoadNewestTasks(state, static_cast<int>(n));
  if (stored.ok()) {
    for (TaskRecord& r : *stored) {
      if (tasks_.count(r.id) == 0) newest.emplace(r.submit_order, std::move(r));
    }
  }
  for (const auto& [id, entry] : tasks_) {
    if (!state || entry->record.state == *state) {
      newest[entry->record.submit_order] = entry->record;
    }
  }
  while (newest.size() > n) newest.erase(newest.begin());
  std::vector<TaskRecord> out;
  out.reserve(newest.size());
  for (auto& [order, r] : newest) out.push_back(std::move(r));
  return out;
}

absl::Status TaskManager::Cancel(const std::string& task_id) {
  std::shared_ptr<Controller> controller;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = tasks_.find(task_id);
    if (it == tasks_.end()) {
      // Only finished tasks leave memory.
      absl::StatusOr<TaskRecord> stored = LoadStored(task_id);
      if (!stored.ok()) return stored.status();
      return absl::FailedPreconditionError(absl::StrCat(
          "task ", QuoteForMessage(task_id), " already ended: ", TaskStateName(stored->state)));
    }
    Entry& e = *it->second;
    switch (e.record.state) {
      case TaskState::kQueued: {
        auto& queue = robots_.at(e.record.spec.robot).queue;
        queue.erase(std::remove(queue.begin(), queue.end(), task_id), queue.end());
        QueuedTasksGauge().Decrement();
        e.record.state = TaskState::kCancelled;
        e.record.reason = "cancelled by client before start";
        CountTaskFinished(e.record.state, TaskEndReason::kCancelledBeforeStart);
        e.record.finished = absl::Now();
        PersistLocked(e);
        TaskEvent ev = FinishEvent(e.record.reason);
        ev.decision = "cancelled";
        ev.code = absl::StatusCode::kCancelled;
        AppendEventLocked(e, std::move(ev));
        RetireLocked(task_id);
        return absl::OkStatus();
      }
      case TaskState::kRunning:
        e.cancel_requested = true;
        e.cancel.Cancel();
        controller = robots_.at(e.record.spec.robot).stages.controller;
        break;
      default:
        return absl::FailedPreconditionError(absl::StrCat(
            "task ", QuoteForMessage(task_id), " already ended: ", TaskStateName(e.record.state)));
    }
  }
  // Halt the arm now rather than at the next step; outside the lock (it is a remote call).
  (void)controller->Stop();
  return absl::OkStatus();
}

absl::Status TaskManager::Watch(const std::string& task_id, int64_t from_sequence,
                                const std::function<bool(const TaskEvent&)>& on_event,
                                const CancelToken& stop) const {
  if (from_sequence < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("from_sequence must be >= 0, got ", from_sequence));
  }
  std::shared_ptr<Entry> entry;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = tasks_.find(task_id);
    if (it != tasks_.end()) entry = it->second;
  }
  if (entry == nullptr) return ReplayStored(task_id, from_sequence, on_event, stop);
  int64_t next = std::max<int64_t>(from_sequence, 1);
  for (;;) {
    std::vector<TaskEvent> batch;
    bool ended = false;
    {
      std::unique_lock<std::mutex> lock(mu_);
      // Wake on new events, on the end of the task, and now and then to check `stop`.
      event_cv_.wait_for(lock, std::chrono::milliseconds(50), [&] {
        return entry->record.last_sequence >= next || IsTerminal(entry->record.state) ||
               stop.cancelled();
      });
      for (const TaskEvent& e : entry->events) {
        if (e.sequence >= next) batch.push_back(e);
      }
      ended = IsTerminal(entry->record.state);
    }
    if (stop.cancelled()) return absl::CancelledError("watch stopped by caller");
    for (const TaskEvent& e : batch) {
      if (!on_event(e)) return absl::OkStatus();
      next = e.sequence + 1;
    }
    if (ended && batch.empty()) return absl::OkStatus();
  }
}

absl::StatusOr<TaskRecord> TaskManager::WaitUntilDone(const std::string& task_id,
                                                      absl::Duration timeout) const {
  std::unique_lock<std::mutex> lock(mu_);
  auto it = tasks_.find(task_id);
  if (it == tasks_.end()) {
    // Only finished tasks leave memory.
    lock.unlock();
    return LoadStored(task_id);
  }
  std::shared_ptr<Entry> entry = it->second;
  const bool done = event_cv_.wait_for(lock, absl::ToChronoMilliseconds(timeout),
                                       [&] { return IsTerminal(entry->record.state); });
  if (!done) {
    return absl::DeadlineExceededError(absl::StrCat("task '", task_id, "' still ",
                                                    TaskStateName(entry->record.state), " after ",
                                                    absl::FormatDuration(timeout)));
  }
  return entry->record;
}

std::vector<std::string> TaskManager::robot_names() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::string> names;
  for (const auto& [name, robot] : robots_) names.push_back(name);
  return names;
}

TaskManagerFootprint TaskManager::Footprint() const {
  std::lock_guard<std::mutex> lock(mu_);
  TaskManagerFootprint f;
  f.tasks_in_memory = static_cast<int>(tasks_.size());
  f.finished_tasks_in_memory = static_cast<int>(finished_.size());
  for (const auto& [name, robot] : robots_) f.queued_tasks += static_cast<int>(robot.queue.size());
  for (const auto& [id, entry] : tasks_) {
    f.events_in_memory += static_cast<int64_t>(entry->events.size());
  }
  return f;
}

void TaskManager::Shutdown() {
  std::vector<std::shared_ptr<Controller>> to_stop;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_ && workers_.empty()) return;
    stopping_ = true;
    for (auto& [id, entry] : tasks_) {
      if (entry->record.state != TaskState::kRunning) continue;
      entry->cancel.Cancel();
      to_stop.push_back(robots_.at(entry->record.spec.robot).stages.controller);
    }
  }
  work_cv_.notify_all();
  for (auto& c : to_stop) (void)c->Stop();
  for (std::thread& t : workers_) t.join();
  workers_.clear();
  stage_pool_.reset();
}

void TaskManager::WorkerLoop() {
  for (;;) {
    std::shared_ptr<Entry> entry;
    Robot* robot = nullptr;
    {
      std::unique_lock<std::mutex> lock(mu_);
      // The idle robot whose queue head was submitted first.
      const auto pick = [this]() -> Robot* {
        Robot* best = nullptr;
        int64_t best_order = 0;
        for (auto& [name, r] : robots_) {
          if (r.busy || r.queue.empty()) continue;
          const int64_t order = tasks_.at(r.queue.front())->record.submit_order;
          if (best == nullptr || order < best_order) {
            best = &r;
            best_order = order;
          }
        }
        return best;
      };
      work_cv_.wait(lock, [&] { return stopping_ || pick() != nullptr; });
      if (stopping_) return;
      robot = pick();
      entry = tasks_.at(robot->queue.front());
      robot->queue.pop_front();
      QueuedTasksGauge().Decrement();
      TaskRecord& rec = entry->record;
      if (rec.spec.deadline <= absl::Now()) {
        rec.state = TaskState::kFailed;
        rec.reason = "deadline passed before the task started";
        CountTaskFinished(rec.state, TaskEndReason::kDeadlineBeforeStart);
        rec.finished = absl::Now();
        PersistLocked(*entry);
        AppendEventLocked(*entry, FinishEvent(rec.reason));
        RetireLocked(rec.id);
        continue;
      }
      robot->busy = true;
      RunningTasksGauge().Increment();
      rec.state = TaskState::kRunning;
      if (!entry->resuming) rec.started = absl::Now();
      PersistLocked(*entry);
    }
    RunTask(entry, *robot);
  }
}

void TaskManager::RunTask(const std::shared_ptr<Entry>& entry, Robot& robot) {
  Sink sink(this, entry);
  TaskRun run;
  absl::StatusOr<LoopResult> result = RunLoopOf(*entry, robot, sink, run);
  EndTask(entry, robot, result, run);
}

absl::StatusOr<LoopResult> TaskManager::RunLoopOf(Entry& entry, Robot& robot, EventSink& sink,
                                                  TaskRun& run) {
  LoopOptions loop;
  loop.policy = entry.record.spec.policy;
  loop.max_attempts = entry.record.spec.max_attempts;
  loop.max_objects = options_.max_objects;
  loop.timeouts = options_.timeouts;
  loop.retry = options_.retry;
  loop.deadline = entry.record.spec.deadline;
  loop.task_id = entry.record.id;
  loop.artifacts = options_.artifacts.get();
  if (entry.resuming) {
    AttemptsSoFar so_far;
    {
      std::lock_guard<std::mutex> lock(mu_);
      so_far = CountAttemptsSoFar(entry.events);
    }
    run.earlier_attempts = so_far.attempts;
    loop.first_attempt = so_far.last_attempt + 1;
    // A refusal was said by the task_resumed event; the task fails with it.
    RETURN_IF_ERROR(ResumeOrSayWhyNot(robot.stages, so_far, loop.deadline, sink));
  }
  // The robot's setup (a simulated robot's scene) comes first; its failure fails the task. A
  // resumed task's world is already set up (and partly worked on): it is not reset.
  const std::string& setup = entry.record.spec.setup;
  if (!entry.resuming && !setup.empty()) {
    const absl::Status prepared =
        robot.stages.prepare ? robot.stages.prepare(setup, loop.deadline)
                             : absl::FailedPreconditionError("this robot takes no scene setup");
    if (!prepared.ok()) {
      run.setup_ok = false;
      const absl::Status failed(prepared.code(), absl::StrCat("scene setup: ", prepared.message()));
      // Watchers see why the task ended without a loop (otherwise its stream would be empty).
      TaskEvent e;
      e.task_id = entry.record.id;
      e.stage = EventStage::kTaskFinished;
      e.start = e.end = absl::Now();
      e.decision = "error";
      e.code = failed.code();
      e.message = std::string(failed.message());
      sink.Emit(std::move(e));
      return failed;
    }
  }
  return RunClosedLoop(robot.stages, entry.record.spec.instruction, loop, &sink, stage_pool_.get(),
                       entry.cancel);
}

void TaskManager::EndTask(const std::shared_ptr<Entry>& entry, Robot& robot,
                          const absl::StatusOr<LoopResult>& result, const TaskRun& run) {
  std::lock_guard<std::mutex> lock(mu_);
  TaskRecord& rec = entry->record;
  robot.busy = false;
  RunningTasksGauge().Decrement();
  work_cv_.notify_all();
  if (result.ok()) {
    rec.state = result->succeeded ? TaskState::kSucceeded : TaskState::kFailed;
    rec.reason = result->summary;
    rec.attempts = run.earlier_attempts + static_cast<int>(result->attempts.size());
    rec.objects_total = static_cast<int>(result->objects.size());
    rec.objects_placed = 0;
    for (const ObjectResult& o : result->objects) {
      rec.objects_placed += o.outcome == ObjectOutcome::kPlaced;
    }
  } else if (entry->cancel_requested) {
    rec.state = TaskState::kCancelled;
    rec.reason = "cancelled by client";
  } else if (stopping_ && result.status().code() == absl::StatusCode::kCancelled) {
    // Shut down mid-task: leave it RUNNING on disk, as a crash would; the next start resumes
    // or fails it (and records its only task_finished event then).
    entry->pending_finish.reset();
    event_cv_.notify_all();
    return;
  } else {
    rec.state = TaskState::kFailed;
    rec.reason = absl::StrCat(absl::StatusCodeToString(result.status().code()), ": ",
                              result.status().message());
  }
  CountRunFinished(rec.state, result, run.setup_ok, entry->cancel_requested);
  rec.finished = absl::Now();
  PersistLocked(*entry);
  // task_finished is recorded only now, under the same lock as the terminal state, so it
  // carries that state (a loop that returned before emitting one gets one made here).
  const bool from_loop = entry->pending_finish.has_value();
  TaskEvent finish = from_loop ? std::move(*entry->pending_finish) : FinishEvent(rec.reason);
  entry->pending_finish.reset();
  if (!from_loop && !result.ok()) finish.code = result.status().code();
  if (rec.state == TaskState::kCancelled) {
    finish.decision = "cancelled";
    finish.code = absl::StatusCode::kCancelled;
  }
  AppendEventLocked(*entry, std::move(finish));
  RetireLocked(rec.id);
}

}  // namespace clasp::coordinator
