#pragma once
// The --metrics_port flag every CLASP binary shares (defined here, read by InitBinary).

#include <string>

namespace clasp::metrics {

// With --metrics_port >= 0, serves the process's metrics at http://host:PORT/metrics
// (0 = any free port) and logs the address; with -1 (the default) does nothing. A port that
// cannot be bound prints "error: --metrics_port: <why>" to stderr and exits(1), like a bad
// flag: a scrape target that silently is not there is worse than a failed start.
void StartExposerFromFlags(const std::string& host);

}  // namespace clasp::metrics
