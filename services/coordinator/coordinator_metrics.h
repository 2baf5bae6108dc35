#pragma once
// The coordinator's Prometheus metrics (docs/METRICS.md): stage timings, task outcomes with
// a reason from a fixed set, queued and running tasks. Every function is cheap and safe from
// any thread; the series live in clasp::metrics' process registry.

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/metrics/metrics.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/task_event.h"

namespace clasp::coordinator {

// Why a task ended. The label values are these names; never the free-text TaskRecord::reason.
enum class TaskEndReason {
  kSucceeded = 0,         // the loop's goal reached
  kTargetNotFound,        // first unplaced object's ObjectOutcome ...
  kObjectRemoved,         //
  kAttemptsExhausted,     //
  kObjectsLeft,           // sort-the-table stopped (max objects) with objects left outside
  kStageError,            // the loop ended with a stage's error (its code is the code label)
  kSceneSetupFailed,      // the robot's scene setup failed before the loop
  kCancelledByClient,     // cancelled while running
  kCancelledBeforeStart,  // cancelled while queued
  kDeadlineBeforeStart,   // its deadline passed while queued
  kInterruptedByRestart,  // running when the coordinator went away
  kRobotNotConfigured,    // queued for a robot the restarted coordinator does not have
};
const char* TaskEndReasonName(TaskEndReason reason);  // "succeeded", "target_not_found", ...

// The reason of a task that ran: from the loop's result, or from the error when `setup_ok`
// is false (the scene setup failed) or the client cancelled it.
TaskEndReason EndReasonOf(const absl::StatusOr<LoopResult>& result, bool setup_ok,
                          bool cancel_requested);

// CountTaskFinished for a task that ran and ended in `state`: the reason from EndReasonOf,
// the code the loop's (or the setup's) error, OK for a result or a cancellation.
void CountRunFinished(TaskState state, const absl::StatusOr<LoopResult>& result, bool setup_ok,
                      bool cancel_requested);

// Counts one finished task: clasp_coordinator_tasks_finished_total{state, reason, code}
// (`code` is OK except for kStageError and kSceneSetupFailed).
void CountTaskFinished(TaskState state, TaskEndReason reason,
                       absl::StatusCode code = absl::StatusCode::kOk);

// Observes an event's stage time into clasp_coordinator_stage_seconds{stage, code} when its
// stage is one of capture, perceive, reason, execute, judge (other events are ignored).
void ObserveStage(const TaskEvent& event);

// Tasks waiting in the robots' queues, and tasks running (across task managers).
metrics::Gauge QueuedTasksGauge();
metrics::Gauge RunningTasksGauge();

}  // namespace clasp::coordinator
