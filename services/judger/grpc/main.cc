// clasp-judger: before/after judging of grasp attempts

#include "absl/flags/flag.h"
#include "services/judger/grpc/judger_service.h"
#include "services/common/grpc/server.h"

ABSL_FLAG(int, port, 50055, "Port to listen on (0 = any free port)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-judger",
                    "clasp-judger: before/after judging of grasp attempts\nUsage: clasp-judger [--host=127.0.0.1] [--port=50055]");
  clasp::judger::JudgerServiceImpl service;
  return clasp::RunServer(absl::GetFlag(FLAGS_port), &service, "clasp.v1.JudgerService",
                          "clasp-judger");
}
