// clasp-perception: dual-pathway perception from RGB-D

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/perception/grpc/perception_service.h"
#include "services/common/grpc/server.h"

ABSL_FLAG(int, port, 50053, "Port to listen on (0 = any free port)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-perception",
                    "clasp-perception: dual-pathway perception from RGB-D\nUsage: clasp-perception [--host=127.0.0.1] [--port=50053]");
  clasp::perception::PerceptionServiceImpl service;
  clasp::GrpcServer server(clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port)));
  server.AddService(&service, "clasp.v1.PerceptionService");
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return clasp::ServeUntilSignal(server, "clasp-perception");
}
