#include "services/common/metrics/metrics_flags.h"

#include <cstdio>
#include <cstdlib>

#include "absl/flags/flag.h"
#include "services/common/metrics/metrics.h"
#include "spdlog/spdlog.h"

ABSL_FLAG(int, metrics_port, -1,
          "Serve Prometheus metrics at http://HOST:PORT/metrics (HOST as --host; 0 = any free "
          "port, logged; -1 = off)");

namespace clasp::metrics {

void StartExposerFromFlags(const std::string& host) {
  const int port = absl::GetFlag(FLAGS_metrics_port);
  if (port < 0) return;
  absl::StatusOr<int> bound = StartExposer(host, port);
  if (!bound.ok()) {
    std::fprintf(stderr, "error: --metrics_port: %s\n",
                 std::string(bound.status().message()).c_str());
    std::exit(1);
  }
  spdlog::info("metrics on http://{}:{}/metrics", host, *bound);
}

}  // namespace clasp::metrics
