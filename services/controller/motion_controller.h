#pragma once
// MotionController: the controller service's domain entry point (what the gRPC adapter
// calls): reads the arm, plans a command from the measured position, checks it against the
// safety envelope and runs it with the Executor. A refused command sends nothing to the arm.

#include <functional>
#include <optional>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/grasp.h"
#include "services/controller/arm.h"
#include "services/controller/executor.h"
#include "services/controller/motion_plan.h"
#include "services/controller/pix2base.h"

namespace clasp::controller {

// Turns a reasoner decision into a grasp-and-place command: Pix2Base on decision.grasp (see
// Pix2Base for the depth / no-depth rules and its errors), the decision's width_m when it is
// positive (else the width Pix2Base measured), and decision.zone (else the category's name).
// INVALID_ARGUMENT when neither a zone nor a category is given. `base_grasp`, if not null,
// receives the Pix2Base result. With a `footprint` (the target's, in the same image) the
// command's `object` is set by FootprintToBase (its errors pass through), so the planner
// places the object's centre, not the grasp point. With depth the command's `scene` is the
// height map of the decision frame (SceneHeightMap::FromDepth, the sleeping arm kept out).
absl::StatusOr<GraspPlaceCommand> GraspPlaceCommandFromDecision(
    const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
    const Pix2BaseOptions& options = {}, std::optional<double> object_height_m = std::nullopt,
    BaseGrasp* base_grasp = nullptr, const std::optional<ImageFootprint>& footprint = std::nullopt);

class MotionController {
 public:
  // `arm` must be connected and outlive the controller. config.control_period is replaced by
  // arm->control_period() so plans always match the backend.
  MotionController(Arm* arm, PlannerConfig config, ExecutorOptions executor_options = {});

  // Plans and runs a grasp-and-place (see PlanGraspAndPlace for refusals, Executor::Run for
  // run-time errors). Refusals (INVALID_ARGUMENT, OUT_OF_RANGE, FAILED_PRECONDITION) happen
  // before any goal is written. `planned`, if set, is called with the plan after the checks
  // and before the first goal (e.g. to report the release it chose).
  absl::StatusOr<ExecutionResult> ExecuteGraspAndPlace(
      const GraspPlaceCommand& command, const PhaseCallback& on_phase = {},
      const RunControl& control = {}, const std::function<void(const MotionPlan&)>& planned = {});

  // Joint-space move to a joint goal, holding the gripper.
  absl::StatusOr<ExecutionResult> MoveToJoints(const robot::JointVector& q_goal_rad,
                                               double velocity_scale = 1.0,
                                               const PhaseCallback& on_phase = {},
                                               const RunControl& control = {});

  // Joint-space move to a fingertip pose in B (general IK).
  absl::StatusOr<ExecutionResult> MoveToPose(const Eigen::Isometry3d& X_BF,
                                             double velocity_scale = 1.0,
                                             const PhaseCallback& on_phase = {},
                                             const RunControl& control = {});

  // Joint-space move to the sleep pose.
  absl::StatusOr<ExecutionResult> Sleep(double velocity_scale = 1.0,
                                        const PhaseCallback& on_phase = {},
                                        const RunControl& control = {});

  // Halts now, from any thread (Executor::Stop).
  absl::Status Stop() { return executor_.Stop(); }

  // The arm's measured state, safe from any thread (Executor::ReadState).
  absl::StatusOr<ArmState> ReadState() { return executor_.ReadState(); }

  const PlannerConfig& config() const { return config_; }

 private:
  absl::StatusOr<ExecutionResult> RunPlanned(const absl::StatusOr<MotionPlan>& plan,
                                             const PhaseCallback& on_phase,
                                             const RunControl& control);

  Arm* const arm_;
  PlannerConfig config_;
  Executor executor_;
};

}  // namespace clasp::controller
