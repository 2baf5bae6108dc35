#pragma once
// Process-wide Prometheus metrics of a CLASP binary: one registry, served as text exposition
// at http://host:port/metrics once StartExposer runs. The handles below wrap prometheus-cpp so
// that pure libraries can count and time without including it (or gRPC): they are cheap to
// copy, valid for the life of the process, and a default-constructed one does nothing.
//
// Label values must come from fixed sets (method names, status codes, stage names, reasons
// from an enum), never from ids or free text: every distinct label set is a series that the
// process keeps, and serves, until it exits. Names follow Prometheus conventions: base units
// (`_seconds`), `_total` on counters. docs/METRICS.md lists every metric.

#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace prometheus {
class Counter;
class Gauge;
class Histogram;
}  // namespace prometheus

namespace clasp::metrics {

// Label name -> value, e.g. {{"stage", "capture"}, {"code", "OK"}}.
using Labels = std::map<std::string, std::string>;

// A monotonically increasing count: one labelled series of a counter family.
class Counter {
 public:
  Counter() = default;
  explicit Counter(prometheus::Counter* impl) : impl_(impl) {}
  // `by` must be >= 0 (negative increments are ignored, as Prometheus requires).
  void Increment(double by = 1.0) const;

 private:
  prometheus::Counter* impl_ = nullptr;
};

// A value that goes up and down (queue depth, live sessions).
class Gauge {
 public:
  Gauge() = default;
  explicit Gauge(prometheus::Gauge* impl) : impl_(impl) {}
  void Set(double value) const;
  void Increment(double by = 1.0) const;
  void Decrement(double by = 1.0) const;

 private:
  prometheus::Gauge* impl_ = nullptr;
};

// Observations counted into fixed buckets (latencies); quantiles are computed by Prometheus.
class Histogram {
 public:
  Histogram() = default;
  explicit Histogram(prometheus::Histogram* impl) : impl_(impl) {}
  void Observe(double value) const;
  // Observes the duration in seconds.
  void ObserveDuration(absl::Duration d) const { Observe(absl::ToDoubleSeconds(d)); }

 private:
  prometheus::Histogram* impl_ = nullptr;
};

// The series with `labels` of the family `name` in the process registry, creating either on
// first use (later calls with the same name and labels return the same series; `help` and,
// for histograms, `bucket_bounds` of the first call win). A name or label that is not valid
// Prometheus syntax, or a name already used by another metric type, is a programming error:
// it is logged (per call) and a handle that does nothing is returned.
Counter GetCounter(const std::string& name, const std::string& help, const Labels& labels = {});
Gauge GetGauge(const std::string& name, const std::string& help, const Labels& labels = {});
Histogram GetHistogram(const std::string& name, const std::string& help,
                       const std::vector<double>& bucket_bounds, const Labels& labels = {});

// Bucket upper bounds in seconds for call latencies: 1 ms to 120 s, about 2.5x apart (RPCs
// range from sub-millisecond state reads to minute-long motions and VLM calls).
const std::vector<double>& LatencyBuckets_s();

// A status code as a label value: absl's (and gRPC's, the codes match) upper-case name,
// e.g. "OK", "INVALID_ARGUMENT"; "UNKNOWN" for a value outside the enum.
std::string CodeLabel(absl::StatusCode code);

// Everything registered so far, in the Prometheus text exposition format (what /metrics
// serves).
std::string ExpositionText();

// Serves the registry at http://host:port/metrics (port 0 = any free port) from background
// threads until the process exits. Returns the bound port. INVALID_ARGUMENT for a port
// outside 0..65535, FAILED_PRECONDITION when already serving, UNAVAILABLE naming host:port
// when it cannot bind.
absl::StatusOr<int> StartExposer(const std::string& host, int port);

// The port StartExposer bound, or 0 before it succeeded.
int ExposerPort();

}  // namespace clasp::metrics
