// clasp-simulator: the ODE tabletop world with a simulated WidowX 250S and RGB-D camera

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/simulator/grpc/simulator_service.h"
#include "services/common/grpc/server.h"

ABSL_FLAG(int, port, 50051, "Port to listen on (0 = any free port)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-simulator",
                    "clasp-simulator: the ODE tabletop world with a simulated WidowX 250S and RGB-D camera\nUsage: clasp-simulator [--host=127.0.0.1] [--port=50051]");
  clasp::sim::SimulatorServiceImpl service;
  clasp::GrpcServer server(clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port)));
  server.AddService(&service, "clasp.v1.SimulatorService");
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return clasp::ServeUntilSignal(server, "clasp-simulator");
}
