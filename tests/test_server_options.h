#pragma once
// Server options for in-process test servers: loopback, a free port, a 1 s drain (tests shut
// their servers down often; the binaries' 5 s default would only slow them).

#include "absl/time/time.h"
#include "services/common/grpc/server.h"

namespace clasp::testing {

inline ServerOptions TestServerOptions() {
  ServerOptions options;  // 127.0.0.1, port 0 (a free port), plaintext
  options.drain_timeout = absl::Seconds(1);
  return options;
}

}  // namespace clasp::testing
