// clasp-stack: all six CLASP services in one process on one port, the embedded default for
// local use. The coordinator reaches the other services through the same gRPC interfaces
// over an in-process channel.

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/common/grpc/server.h"
#include "services/controller/grpc/controller_service.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/judger/grpc/judger_service.h"
#include "services/perception/grpc/perception_service.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "services/simulator/grpc/simulator_service.h"

ABSL_FLAG(int, port, 50060, "Port to listen on (0 = any free port)");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-stack",
                    "clasp-stack: every CLASP service in one process\n"
                    "Usage: clasp-stack [--host=127.0.0.1] [--port=50060]");
  clasp::simulator::SimulatorServiceImpl simulator;
  clasp::controller::ControllerServiceImpl controller;
  clasp::perception::PerceptionServiceImpl perception;
  clasp::reasoner::ReasonerServiceImpl reasoner;
  clasp::judger::JudgerServiceImpl judger;
  clasp::coordinator::CoordinatorServiceImpl coordinator;
  clasp::GrpcServer server(clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port)));
  server.AddService(&simulator, "clasp.v1.SimulatorService");
  server.AddService(&controller, "clasp.v1.ControllerService");
  server.AddService(&perception, "clasp.v1.PerceptionService");
  server.AddService(&reasoner, "clasp.v1.ReasonerService");
  server.AddService(&judger, "clasp.v1.JudgerService");
  server.AddService(&coordinator, "clasp.v1.CoordinatorService");
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return clasp::ServeUntilSignal(server, "clasp-stack");
}
