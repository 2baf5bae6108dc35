// clasp-simulator: the ODE tabletop world with a simulated WidowX 250S and RGB-D camera

#include <cstdio>

#include "absl/flags/flag.h"
#include "absl/time/time.h"
#include "services/common/grpc/server.h"
#include "services/simulator/grpc/simulator_service.h"

ABSL_FLAG(int, port, 50051, "Port to listen on (0 = any free port)");
ABSL_FLAG(absl::Duration, session_idle_timeout, absl::Minutes(10),
          "A session nobody used (or kept alive, KeepAlive) this long is removed when the next "
          "one is created");
ABSL_FLAG(int, max_sessions, 64, "Sessions open at once (RESOURCE_EXHAUSTED beyond)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-simulator",
                    "clasp-simulator: the ODE tabletop world with a simulated WidowX 250S and "
                    "RGB-D camera\nUsage: clasp-simulator [--host=127.0.0.1] [--port=50051] "
                    "[--session_idle_timeout=10m] [--max_sessions=64]");
  clasp::sim::SessionOptions sessions;
  sessions.idle_timeout = absl::GetFlag(FLAGS_session_idle_timeout);
  sessions.max_sessions = absl::GetFlag(FLAGS_max_sessions);
  if (sessions.idle_timeout <= absl::ZeroDuration() || sessions.max_sessions < 1) {
    std::fprintf(stderr, "error: --session_idle_timeout must be > 0 and --max_sessions >= 1\n");
    return 1;
  }
  clasp::sim::SimulatorServiceImpl service(sessions);
  return clasp::RunServer(absl::GetFlag(FLAGS_port), &service, "clasp.v1.SimulatorService",
                          "clasp-simulator");
}
