#pragma once
// The controller's Prometheus metrics (docs/METRICS.md): motions executed, by outcome, with
// their wall time, and motion stops by reason.

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/controller/executor.h"

namespace clasp::controller {

// One motion run to its end (ExecuteGrasp, MoveTo, Sleep):
// clasp_controller_executions_total{outcome, code} and clasp_controller_execution_seconds
// {outcome}; outcome is "completed", "empty_grasp" (the recovery path ran) or "error".
void CountExecution(const absl::StatusOr<ExecutionResult>& result, absl::Duration elapsed);

// Why a running motion stopped early, the `reason` label of
// clasp_controller_motion_stops_total.
enum class MotionStopCause {
  kUnexpectedContact = 0,  // the guard (MotionStop::Reason)
  kTorqueLimit,            // the guard (MotionStop::Reason)
  kStopRequested,          // Stop()
  kCancelled,              // the caller cancelled
  kDeadline,               // the call's deadline passed
};
void CountMotionStop(MotionStopCause cause);
// The guard's stop.
void CountMotionStop(const MotionStop& stop);

}  // namespace clasp::controller
