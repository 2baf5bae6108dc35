#pragma once
// gRPC adapter of the controller: clasp.v1.ControllerService over MotionController, for one
// real arm or many simulated ones (one per simulator session, created on first use).

#include <atomic>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>

#include "clasp/v1/controller.grpc.pb.h"
#include "services/controller/motion_controller.h"

namespace clasp::controller {

// Binary trailing metadata key of ExecuteGrasp, MoveTo and Sleep: a serialised
// clasp.v1.MotionStop when the guard stopped the motion (the call then ends ABORTED).
inline constexpr std::string_view kMotionStopTrailerKey = "clasp-motion-stop-bin";

// Returns the connected arm for a simulator session id (ignored by a real arm).
using ArmFactory = std::function<absl::StatusOr<std::unique_ptr<Arm>>(const std::string&)>;

struct ControllerServiceOptions {
  PlannerConfig planner;  // zones are taken from each ExecuteGrasp request
  ExecutorOptions executor;
  Pix2BaseOptions pix2base;
  std::string default_session;  // used when a request names no session
  // An arm no call has used this long is released (a simulated arm closes its step stream and
  // its thread) when another session's arm is next looked up; it reconnects on its next use.
  // Zero: never (a real arm, opened once at startup).
  absl::Duration arm_idle_timeout = absl::ZeroDuration();
};

class ControllerServiceImpl final : public v1::ControllerService::Service {
 public:
  ControllerServiceImpl(ArmFactory factory, ControllerServiceOptions options);
  ~ControllerServiceImpl() override;

  grpc::Status ExecuteGrasp(grpc::ServerContext* context, const v1::ExecuteGraspRequest* request,
                            grpc::ServerWriter<v1::ExecuteGraspEvent>* writer) override;
  grpc::Status MoveTo(grpc::ServerContext* context, const v1::MoveToRequest* request,
                      v1::MoveToResponse* response) override;
  grpc::Status Sleep(grpc::ServerContext* context, const v1::SleepRequest* request,
                     v1::SleepResponse* response) override;
  grpc::Status GetJointState(grpc::ServerContext* context, const v1::GetJointStateRequest* request,
                             v1::GetJointStateResponse* response) override;
  grpc::Status Stop(grpc::ServerContext* context, const v1::StopRequest* request,
                    v1::StopResponse* response) override;

 private:
  struct ArmSlot;
  // The arm for a session, connected on first use; releases other arms idle past
  // arm_idle_timeout.
  absl::StatusOr<std::shared_ptr<ArmSlot>> Slot(const std::string& session_id);
  // Runs `motion` on the slot's arm with the call's deadline and cancellation; one motion at
  // a time per arm (FAILED_PRECONDITION while another runs).
  absl::StatusOr<ExecutionResult> RunMotion(
      grpc::ServerContext* context, ArmSlot& slot, const PlannerConfig& planner,
      const std::function<absl::StatusOr<ExecutionResult>(MotionController&, const RunControl&)>&
          motion);

  ArmFactory factory_;
  ControllerServiceOptions options_;
  std::mutex slots_mu_;
  std::map<std::string, std::shared_ptr<ArmSlot>> slots_;
};

}  // namespace clasp::controller
