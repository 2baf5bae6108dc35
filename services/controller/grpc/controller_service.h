#pragma once
// gRPC adapter of the controller: clasp.v1.ControllerService over MotionController, for one
// real arm or many simulated ones (one per simulator session, created on first use). The arms
// and the one-motion-per-arm rule live in ArmRegistry; this layer translates proto and status
// and mirrors each call's deadline and cancellation into the motion.

#include <functional>
#include <string>
#include <string_view>

#include "clasp/v1/controller.grpc.pb.h"
#include "services/controller/arm_registry.h"
#include "services/controller/motion_controller.h"

namespace clasp::controller {

// Binary trailing metadata key of ExecuteGrasp, MoveTo and Sleep: a serialised
// clasp.v1.MotionStop when the guard stopped the motion (the call then ends ABORTED).
inline constexpr std::string_view kMotionStopTrailerKey = "clasp-motion-stop-bin";

struct ControllerServiceOptions {
  PlannerConfig planner;  // zones are taken from each ExecuteGrasp request
  ExecutorOptions executor;
  Pix2BaseOptions pix2base;
  std::string default_session;  // used when a request names no session
  // An arm no call has used this long is released (a simulated arm closes its step stream and
  // its thread) when another session's arm is next looked up; it reconnects on its next use.
  // Zero: never (a real arm, opened once at startup). See ArmRegistry.
  absl::Duration arm_idle_timeout = absl::ZeroDuration();
  // One real arm (--arm=dynamixel): every request reaches it, whatever its sim_session_id
  // says (the proto: "The real arm ignores it"). Without this a request naming a session and
  // one naming none would ask the factory for two arms.
  bool ignore_session_ids = false;
};

class ControllerServiceImpl final : public v1::ControllerService::Service {
 public:
  ControllerServiceImpl(ArmFactory factory, ControllerServiceOptions options);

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
  // Real-arm recovery without a restart (Arm::ReadHealth / RebootServo / Reconnect).
  grpc::Status GetArmFaults(grpc::ServerContext* context, const v1::GetArmFaultsRequest* request,
                            v1::GetArmFaultsResponse* response) override;
  grpc::Status RebootServo(grpc::ServerContext* context, const v1::RebootServoRequest* request,
                           v1::RebootServoResponse* response) override;
  grpc::Status ReconnectArm(grpc::ServerContext* context, const v1::ReconnectArmRequest* request,
                            v1::ReconnectArmResponse* response) override;

 private:
  // Runs `motion` on the lease's arm (ArmRegistry::RunMotion) with the call's deadline and
  // cancellation.
  absl::StatusOr<ExecutionResult> RunMotion(grpc::ServerContext* context,
                                            const ArmRegistry::Lease& lease,
                                            const PlannerConfig& planner,
                                            const ArmRegistry::Motion& motion);

  // arms_.Acquire for a request's session (none when options_.ignore_session_ids).
  absl::StatusOr<ArmRegistry::Lease> AcquireArm(const std::string& session_id);

  const ControllerServiceOptions options_;
  ArmRegistry arms_;
};

}  // namespace clasp::controller
