#include "services/coordinator/coordinator_metrics.h"

#include "services/common/metrics/metrics.h"

namespace clasp::coordinator {

const char* TaskEndReasonName(TaskEndReason reason) {
  switch (reason) {
    case TaskEndReason::kSucceeded:
      return "succeeded";
    case TaskEndReason::kTargetNotFound:
      return "target_not_found";
    case TaskEndReason::kObjectRemoved:
      return "object_removed";
    case TaskEndReason::kAttemptsExhausted:
      return "attempts_exhausted";
    case TaskEndReason::kObjectsLeft:
      return "objects_left";
    case TaskEndReason::kStageError:
      return "stage_error";
    case TaskEndReason::kSceneSetupFailed:
      return "scene_setup_failed";
    case TaskEndReason::kCancelledByClient:
      return "cancelled_by_client";
    case TaskEndReason::kCancelledBeforeStart:
      return "cancelled_before_start";
    case TaskEndReason::kDeadlineBeforeStart:
      return "deadline_before_start";
    case TaskEndReason::kInterruptedByRestart:
      return "interrupted_by_restart";
    case TaskEndReason::kRobotNotConfigured:
      return "robot_not_configured";
  }
  return "unspecified";
}

TaskEndReason EndReasonOf(const absl::StatusOr<LoopResult>& result, bool setup_ok,
                          bool cancel_requested) {
  if (!setup_ok) return TaskEndReason::kSceneSetupFailed;
  if (!result.ok()) {
    return cancel_requested ? TaskEndReason::kCancelledByClient : TaskEndReason::kStageError;
  }
  if (result->succeeded) return TaskEndReason::kSucceeded;
  // The first object that was not placed says why the task fell short.
  for (const ObjectResult& o : result->objects) {
    switch (o.outcome) {
      case ObjectOutcome::kPlaced:
        continue;
      case ObjectOutcome::kTargetNotFound:
        return TaskEndReason::kTargetNotFound;
      case ObjectOutcome::kObjectRemoved:
        return TaskEndReason::kObjectRemoved;
      case ObjectOutcome::kAttemptsExhausted:
        return TaskEndReason::kAttemptsExhausted;
    }
  }
  return TaskEndReason::kObjectsLeft;
}

void CountTaskFinished(TaskState state, TaskEndReason reason, absl::StatusCode code) {
  metrics::GetCounter("clasp_coordinator_tasks_finished_total",
                      "Tasks that reached a terminal state, by state, reason and status code",
                      {{"state", TaskStateName(state)},
                       {"reason", TaskEndReasonName(reason)},
                       {"code", metrics::CodeLabel(code)}})
      .Increment();
}

void CountRunFinished(TaskState state, const absl::StatusOr<LoopResult>& result, bool setup_ok,
                      bool cancel_requested) {
  const bool error = !result.ok() && state != TaskState::kCancelled;
  CountTaskFinished(state, EndReasonOf(result, setup_ok, cancel_requested),
                    error ? result.status().code() : absl::StatusCode::kOk);
}

void ObserveStage(const TaskEvent& event) {
  switch (event.stage) {
    case EventStage::kCapture:
    case EventStage::kPerceive:
    case EventStage::kReason:
    case EventStage::kExecute:
    case EventStage::kJudge:
      break;
    default:
      return;
  }
  metrics::GetHistogram(
      "clasp_coordinator_stage_seconds",
      "Wall time of one closed-loop stage call (retries included), seconds",
      metrics::LatencyBuckets_s(),
      {{"stage", EventStageName(event.stage)}, {"code", metrics::CodeLabel(event.code)}})
      .ObserveDuration(event.end - event.start);
}

metrics::Gauge QueuedTasksGauge() {
  static const metrics::Gauge gauge =
      metrics::GetGauge("clasp_coordinator_queued_tasks", "Tasks waiting in the robots' queues");
  return gauge;
}

metrics::Gauge RunningTasksGauge() {
  static const metrics::Gauge gauge =
      metrics::GetGauge("clasp_coordinator_running_tasks", "Tasks running on a robot now");
  return gauge;
}

}  // namespace clasp::coordinator
