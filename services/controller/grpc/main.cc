// clasp-controller: arm motion for the simulated or the real WidowX 250S

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/controller/grpc/controller_service.h"
#include "services/common/grpc/server.h"

ABSL_FLAG(int, port, 50052, "Port to listen on (0 = any free port)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-controller",
                    "clasp-controller: arm motion for the simulated or the real WidowX 250S\nUsage: clasp-controller [--host=127.0.0.1] [--port=50052]");
  clasp::controller::ControllerServiceImpl service;
  clasp::GrpcServer server(clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port)));
  server.AddService(&service, "clasp.v1.ControllerService");
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return clasp::ServeUntilSignal(server, "clasp-controller");
}
