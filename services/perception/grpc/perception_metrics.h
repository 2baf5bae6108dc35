#pragma once
// Perception's Prometheus metrics (docs/METRICS.md): frames perceived and their latency.

#include "absl/time/time.h"
#include "services/common/metrics/metrics.h"
#include "services/perception/perceiver.h"

namespace clasp::perception {

// One frame the perceiver processed (with or without the instruction's target in it), and
// the time from the request to the result: clasp_perception_frames_total{backend} and
// clasp_perception_frame_seconds{backend}.
inline void CountPerceivedFrame(PerceptionBackend backend, absl::Duration latency) {
  const metrics::Labels labels = {
      {"backend", backend == PerceptionBackend::kOracle ? "oracle" : "geometric"}};
  metrics::GetCounter("clasp_perception_frames_total", "Frames perceived, per backend", labels)
      .Increment();
  metrics::GetHistogram("clasp_perception_frame_seconds",
                        "Time from a Perceive request (decoding included) to its result, seconds",
                        metrics::LatencyBuckets_s(), labels)
      .ObserveDuration(latency);
}

}  // namespace clasp::perception
