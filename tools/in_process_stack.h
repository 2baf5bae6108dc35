#pragma once
// Every CLASP service on one gRPC server in one process, the stages talking to each other
// through the server's in-process channel: the simulator, a controller whose arms are
// simulated (SimArm sessions on the same server), geometric perception with the given
// classifier, the analytic reasoner, the judger and the coordinator. clasp-stack serves it;
// the soak benchmark drives it. The caller builds the coordinator's task manager (its robots
// are simulator sessions on channel()) and hands it to coordinator().

#include <memory>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/grpc/server.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/judger/grpc/judger_service.h"
#include "services/perception/grpc/perception_service.h"
#include "services/perception/perceiver.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "services/simulator/grpc/simulator_service.h"

namespace clasp {

struct InProcessStackOptions {
  ServerOptions server;
  perception::Perceiver perceiver;  // an untrained one leaves every class unknown
  controller::ControllerServiceOptions controller = controller::SimControllerOptions();
  absl::Duration default_task_deadline = absl::Minutes(10);  // for tasks that set none
};

class InProcessStack {
 public:
  // Builds the services and starts serving them; UNAVAILABLE naming the address when the
  // server cannot bind.
  static absl::StatusOr<std::unique_ptr<InProcessStack>> Start(InProcessStackOptions options);
  InProcessStack(const InProcessStack&) = delete;
  InProcessStack& operator=(const InProcessStack&) = delete;

  GrpcServer& server() { return server_; }
  // The in-process channel to every service (the stages' channel).
  const std::shared_ptr<grpc::Channel>& channel() const { return self_; }
  coordinator::CoordinatorServiceImpl& coordinator() { return coordinator_; }

 private:
  explicit InProcessStack(InProcessStackOptions options);

  std::shared_ptr<grpc::Channel> self_;  // set once the server runs; arms connect lazily
  controller::ControllerServiceImpl controller_;
  sim::SimulatorServiceImpl simulator_;
  perception::PerceptionServiceImpl perception_;
  std::unique_ptr<reasoner::ReasonerServiceImpl> reasoner_;
  judger::JudgerServiceImpl judger_;
  coordinator::CoordinatorServiceImpl coordinator_;
  GrpcServer server_;
};

}  // namespace clasp
