#pragma once
// Benchmarking aid: the paper's Table IV compares STREAMING and ASYNC with a VLM reasoner and
// judger that take seconds per call. ModelledLatency wraps a robot's reasoner and judger so
// that each call first waits a time drawn from U(lo, hi), then delegates to the real stage:
// the real services' latency structure with a VLM's call times, without a VLM. Never on by
// default; decisions are unchanged (only timing).

#include <cstdint>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/coordinator/stages.h"

namespace clasp::coordinator {

struct ModelledLatency {
  absl::Duration lo;
  absl::Duration hi;
  uint64_t seed = 1;
};

// "" → nullopt; "LO,HI" (seconds, 0 <= LO <= HI) → the model; anything else INVALID_ARGUMENT
// naming `flag_name`.
absl::StatusOr<std::optional<ModelledLatency>> ParseModelledLatency(const std::string& value,
                                                                    const std::string& flag_name);

// Replaces stages.reasoner and stages.judger by waiting wrappers around them. The wait is
// cancellable and never runs past the call's deadline (DEADLINE_EXCEEDED then).
void AddModelledLatency(RobotStages& stages, const ModelledLatency& latency);

}  // namespace clasp::coordinator
