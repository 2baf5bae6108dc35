#include "services/controller/controller_metrics.h"

#include <string>

#include "services/common/metrics/metrics.h"

namespace clasp::controller {
namespace {

const char* CauseName(MotionStopCause cause) {
  switch (cause) {
    case MotionStopCause::kUnexpectedContact:
      return "unexpected_contact";
    case MotionStopCause::kTorqueLimit:
      return "torque_limit";
    case MotionStopCause::kStopRequested:
      return "stop_requested";
    case MotionStopCause::kCancelled:
      return "cancelled";
    case MotionStopCause::kDeadline:
      return "deadline";
  }
  return "unspecified";
}

}  // namespace

void CountExecution(const absl::StatusOr<ExecutionResult>& result, absl::Duration elapsed) {
  const std::string outcome = !result.ok()        ? "error"
                              : result->completed ? "completed"
                                                  : "empty_grasp";
  metrics::GetCounter(
      "clasp_controller_executions_total",
      "Motion requests (ExecuteGrasp, MoveTo, Sleep) ended, by outcome and status code",
      {{"outcome", outcome}, {"code", metrics::CodeLabel(result.status().code())}})
      .Increment();
  metrics::GetHistogram("clasp_controller_execution_seconds",
                        "Wall time of one motion request (planning and execution), seconds",
                        metrics::LatencyBuckets_s(), {{"outcome", outcome}})
      .ObserveDuration(elapsed);
}

void CountMotionStop(MotionStopCause cause) {
  metrics::GetCounter("clasp_controller_motion_stops_total",
                      "Running motions stopped early, by reason", {{"reason", CauseName(cause)}})
      .Increment();
}

void CountMotionStop(const MotionStop& stop) {
  CountMotionStop(stop.reason == MotionStop::Reason::kTorqueLimit
                      ? MotionStopCause::kTorqueLimit
                      : MotionStopCause::kUnexpectedContact);
}

}  // namespace clasp::controller
