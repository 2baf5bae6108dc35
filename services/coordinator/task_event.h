#pragma once
// Events the closed loop emits after every step, streamed to clients (WatchTask) and persisted.

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/grasp.h"

namespace clasp::coordinator {

// The step an event reports.
enum class EventStage {
  kUnspecified = 0,
  kTaskStarted,
  kObjectStarted,  // sort-the-table: the loop begins on one more object
  kCapture,
  kPerceive,
  kReason,
  kPlaceTarget,
  kExecute,      // the whole ExecuteGrasp call
  kMotionPhase,  // one phase inside ExecuteGrasp
  kJudge,
  kPlacementCheck,  // Algorithm 1's PlacementOK
  kObjectFinished,
  kSpeculationDiscarded,  // ASYNC work computed ahead and thrown away as stale
  kSleep,
  kTaskFinished,
  // After a coordinator restart: whether the task it interrupted goes on ("resumed") or
  // fails ("not resumed"), and why.
  kTaskResumed,
  // A single task's target could not be grasped for its neighbours: which neighbour is moved
  // out of the way (and where), or why none could be.
  kMakeRoom,
};
const char* EventStageName(EventStage stage);
EventStage EventStageFromName(const std::string& name);

// A task's life: QUEUED -> RUNNING -> SUCCEEDED | FAILED | CANCELLED. kUnspecified only marks
// an event not yet recorded by the task manager (or stored before events carried a state).
enum class TaskState {
  kUnspecified = 0,
  kQueued = 1,
  kRunning = 2,
  kSucceeded = 3,
  kFailed = 4,
  kCancelled = 5,
};
const char* TaskStateName(TaskState state);  // "QUEUED", ...
bool IsTerminal(TaskState state);

struct TaskEvent {
  int64_t sequence = 0;  // 1-based per task, assigned by the task manager; 0 before that
  std::string task_id;
  EventStage stage = EventStage::kUnspecified;
  int object_index = 0;  // 1-based object within the task (always 1 for pick-and-place)
  int attempt = 0;       // 1-based attempt of Algorithm 1; 0 outside the attempt loop
  absl::Time start = absl::InfinitePast();
  absl::Time end = absl::InfinitePast();
  std::string inputs;    // short summary of what the step consumed
  std::string decision;  // short summary of what the step decided (grasp, zone, outcome)
  Verdict verdict = Verdict::kUnspecified;  // kJudge only
  std::string rationale;
  std::vector<std::string> image_ids;             // opaque frame references
  absl::StatusCode code = absl::StatusCode::kOk;  // the step's status
  std::string message;
  bool speculative = false;  // computed ahead of need by the ASYNC policy
  // A stage served by another service: the compute seconds it reported (end - start minus
  // this is transport and queueing); 0 = not reported.
  double server_compute_s = 0.0;
  // The task's state once this event happened, set by the task manager under its lock as it
  // records the event (the loop leaves it kUnspecified): RUNNING for the loop's steps, and the
  // terminal state on task_finished, which the manager records only after the task has ended.
  // Readers take it from here, never from a separate lookup that could race the update.
  TaskState task_state = TaskState::kUnspecified;
};

// Receives events as they happen. Emit may be called from several threads.
class EventSink {
 public:
  virtual ~EventSink() = default;
  virtual void Emit(TaskEvent event) = 0;
};

// JSON round trip (times as Unix microseconds) for persistence. INVALID_ARGUMENT for text that
// is not an event object or names an unknown task state; an event stored without a task state
// (before events carried one) reads back kUnspecified.
std::string TaskEventToJson(const TaskEvent& event);
absl::StatusOr<TaskEvent> TaskEventFromJson(const std::string& json);

}  // namespace clasp::coordinator
