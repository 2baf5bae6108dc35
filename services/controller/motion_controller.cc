#include "services/controller/motion_controller.h"

#include <cmath>
#include <memory>
#include <string>
#include <utility>

#include "services/common/status_macros.h"

namespace clasp::controller {

absl::StatusOr<GraspPlaceCommand> GraspPlaceCommandFromDecision(
    const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
    const Pix2BaseOptions& options, std::optional<double> object_height_m, BaseGrasp* base_grasp,
    const std::optional<ImageFootprint>& footprint) {
  std::string zone = decision.zone;
  if (zone.empty() && decision.category != Category::kUnknown) {
    zone = CategoryName(decision.category);
  }
  if (zone.empty()) {
    return absl::InvalidArgumentError("decision: neither zone nor category is set");
  }
  ASSIGN_OR_RETURN(const BaseGrasp grasp,
                   Pix2Base(camera, depth, decision.grasp, options, object_height_m));
  if (base_grasp != nullptr) *base_grasp = grasp;
  GraspPlaceCommand cmd;
  cmd.p_BG = grasp.p_BG;
  cmd.yaw_rad = grasp.yaw_rad;
  cmd.width_m =
      std::isfinite(decision.width_m) && decision.width_m > 0.0 ? decision.width_m : grasp.width_m;
  cmd.zone = zone;
  if (footprint) {
    ASSIGN_OR_RETURN(cmd.object,
                     FootprintToBase(camera, depth, *footprint, grasp.top_height_m, options));
  }
  if (!depth.empty()) {
    // The scene the planner keeps the arm and the carried object above (scene_clearance.h).
    SceneClearanceOptions scene;
    scene.table_z_m = options.table_z_m;
    SetSleepingArmKeepout(&scene);
    ASSIGN_OR_RETURN(SceneHeightMap map, SceneHeightMap::FromDepth(camera, depth, scene));
    cmd.scene = std::make_shared<const SceneHeightMap>(std::move(map));
  }
  return cmd;
}

MotionController::MotionController(Arm* arm, PlannerConfig config, ExecutorOptions executor_options)
    : arm_(arm), config_(std::move(config)), executor_(arm, executor_options) {
  config_.control_period = arm_->control_period();
}

absl::StatusOr<ExecutionResult> MotionController::RunPlanned(const absl::StatusOr<MotionPlan>& plan,
                                                             const PhaseCallback& on_phase,
                                                             const RunControl& control) {
  RETURN_IF_ERROR(plan.status());
  return executor_.Run(*plan, on_phase, control);
}

absl::StatusOr<ExecutionResult> MotionController::ExecuteGraspAndPlace(
    const GraspPlaceCommand& command, const PhaseCallback& on_phase, const RunControl& control,
    const std::function<void(const MotionPlan&)>& planned) {
  // Validate the command before touching the arm at all.
  RETURN_IF_ERROR(ValidatePlannerConfig(config_));
  RETURN_IF_ERROR(ValidateGraspPlaceCommand(command, config_));
  ASSIGN_OR_RETURN(const ArmState state, executor_.ReadState());
  ASSIGN_OR_RETURN(const MotionPlan plan, PlanGraspAndPlace(command, state.position_rad, config_));
  if (planned) planned(plan);
  return RunPlanned(plan, on_phase, control);
}

absl::StatusOr<ExecutionResult> MotionController::MoveToJoints(const robot::JointVector& q_goal,
                                                               double velocity_scale,
                                                               const PhaseCallback& on_phase,
                                                               const RunControl& control) {
  ASSIGN_OR_RETURN(const ArmState state, executor_.ReadState());
  GripperCommand hold;
  return RunPlanned(PlanMoveToJoints(q_goal, state.position_rad, config_, hold, velocity_scale),
                    on_phase, control);
}

absl::StatusOr<ExecutionResult> MotionController::MoveToPose(const Eigen::Isometry3d& X_BF,
                                                             double velocity_scale,
                                                             const PhaseCallback& on_phase,
                                                             const RunControl& control) {
  ASSIGN_OR_RETURN(const ArmState state, executor_.ReadState());
  GripperCommand hold;
  return RunPlanned(PlanMoveToPose(X_BF, state.position_rad, config_, hold, velocity_scale),
                    on_phase, control);
}

absl::StatusOr<ExecutionResult> MotionController::Sleep(double velocity_scale,
                                                        const PhaseCallback& on_phase,
                                                        const RunControl& control) {
  ASSIGN_OR_RETURN(const ArmState state, executor_.ReadState());
  return RunPlanned(PlanSleep(state.position_rad, config_, velocity_scale), on_phase, control);
}

}  // namespace clasp::controller
