#pragma once
// The simulator's Prometheus metrics (docs/METRICS.md): control steps taken and simulated
// time stepped (their rates are steps/s and the real-time factor), and live sessions.

#include <string>
#include <vector>

#include "services/common/metrics/metrics.h"
#include "services/simulator/world.h"

namespace clasp::sim {

// One control step (kControlDt_s of simulated time) taken by some session.
inline void CountControlStep() {
  static const metrics::Counter steps = metrics::GetCounter("clasp_simulator_control_steps_total",
                                                            "Control steps taken, all sessions");
  static const metrics::Counter sim_time = metrics::GetCounter(
      "clasp_simulator_stepped_sim_seconds_total",
      "Simulated time stepped, all sessions, seconds (its rate is the real-time factor)");
  steps.Increment();
  sim_time.Increment(kControlDt_s);
}

// Publishes how many sessions are open (call after sessions are created or removed).
inline void PublishLiveSessions(const std::vector<std::string>& session_ids) {
  static const metrics::Gauge live =
      metrics::GetGauge("clasp_simulator_sessions", "Simulator sessions open now");
  live.Set(static_cast<double>(session_ids.size()));
}

}  // namespace clasp::sim
