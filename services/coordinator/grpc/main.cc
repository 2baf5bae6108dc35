// clasp-coordinator: runs grasp tasks as the closed loop over the other services

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/common/grpc/server.h"

ABSL_FLAG(int, port, 50050, "Port to listen on (0 = any free port)");
ABSL_FLAG(std::string, simulator, "127.0.0.1:50051", "Simulator service address");
ABSL_FLAG(std::string, controller, "127.0.0.1:50052", "Controller service address");
ABSL_FLAG(std::string, perception, "127.0.0.1:50053", "Perception service address");
ABSL_FLAG(std::string, reasoner, "127.0.0.1:50054", "Reasoner service address");
ABSL_FLAG(std::string, judger, "127.0.0.1:50055", "Judger service address");
ABSL_FLAG(std::string, data_dir, "./clasp-data", "Directory of the task store (SQLite)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-coordinator",
                    "clasp-coordinator: runs grasp tasks as the closed loop over the other services\nUsage: clasp-coordinator [--host=127.0.0.1] [--port=50050] [--simulator=ADDR] ...");
  clasp::coordinator::CoordinatorServiceImpl service;
  clasp::GrpcServer server(clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port)));
  server.AddService(&service, "clasp.v1.CoordinatorService");
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return clasp::ServeUntilSignal(server, "clasp-coordinator");
}
