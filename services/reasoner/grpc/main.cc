// clasp-reasoner: structured grasp reasoning (analytic or VLM)

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "services/common/grpc/server.h"

ABSL_FLAG(int, port, 50054, "Port to listen on (0 = any free port)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-reasoner",
                    "clasp-reasoner: structured grasp reasoning (analytic or VLM)\nUsage: clasp-reasoner [--host=127.0.0.1] [--port=50054]");
  clasp::reasoner::ReasonerServiceImpl service;
  clasp::GrpcServer server(clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port)));
  server.AddService(&service, "clasp.v1.ReasonerService");
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return clasp::ServeUntilSignal(server, "clasp-reasoner");
}
