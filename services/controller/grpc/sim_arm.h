#pragma once
// SimArm: the Arm backend that drives one simulator session over SimulatorService's
// StreamSteps, one control step (0.2 s of simulated time) per goal. The simulator paces
// itself, so the executor runs it with Pacing::kBackend.

#include <memory>
#include <mutex>
#include <string>

#include "clasp/v1/simulator.grpc.pb.h"
#include "grpcpp/channel.h"
#include "services/controller/arm.h"
#include "services/controller/grpc/controller_service.h"

namespace clasp::controller {

// A CLOSE ending this near fully closed grasped nothing. The simulated fingers stop exactly
// at their travel limit, so 1 mm tells a 16 mm scissors grip from an empty close (the
// executor's 3 mm default suits real servos' backlash).
inline constexpr double kSimEmptyGraspMargin_m = 0.001;
// A simulated arm unused this long is released (ControllerServiceOptions::arm_idle_timeout):
// its step stream holds a thread on each side, and sessions come and go.
inline constexpr absl::Duration kSimArmIdleTimeout = absl::Minutes(2);

// The controller's settings for simulated arms (one per simulator session), as clasp-stack
// and the in-process benches run them: stepped as fast as the simulator goes, idle arms
// released (the pads and the fingertip floor are the cell's, the planner's defaults).
inline ControllerServiceOptions SimControllerOptions() {
  ControllerServiceOptions options;
  options.executor.pacing = ExecutorOptions::Pacing::kBackend;
  options.executor.empty_grasp_margin_m = kSimEmptyGraspMargin_m;
  options.arm_idle_timeout = kSimArmIdleTimeout;
  return options;
}

class SimArm final : public Arm {
 public:
  // `channel` reaches a SimulatorService; `session_id` names an existing session.
  SimArm(std::shared_ptr<grpc::Channel> channel, std::string session_id,
         absl::Duration call_timeout = absl::Seconds(30));
  ~SimArm() override;

  absl::Status Connect() override;
  absl::StatusOr<ArmState> ReadState() override;
  absl::Status WriteGoal(const ArmGoal& goal) override;
  absl::Status Halt() override;
  absl::Status Release() override;
  absl::Duration control_period() const override { return absl::Milliseconds(200); }

 private:
  absl::Status OpenStreamLocked();
  absl::Status StepLocked(const ArmGoal& goal);
  void CloseStreamLocked();

  std::unique_ptr<v1::SimulatorService::Stub> stub_;
  const std::string session_id_;
  const absl::Duration call_timeout_;
  std::mutex mu_;
  std::unique_ptr<grpc::ClientContext> stream_context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::StepRequest, v1::StepResponse>> stream_;
  ArmState last_state_;
  bool have_state_ = false;
  GripperCommand last_gripper_;
  bool last_guarded_ = false;
};

}  // namespace clasp::controller
