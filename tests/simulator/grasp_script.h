#pragma once
// A scripted top-down pick for tests and benchmarks: joint goals from the top-down IK along
// straight fingertip paths, sent once per control step (5 Hz) exactly as a controller would.

#include <cmath>
#include <string>

#include "absl/status/statusor.h"
#include "services/common/robot/kinematics.h"
#include "services/simulator/world.h"

namespace clasp::sim::testing {

struct PickOutcome {
  bool lifted = false;           // held and lifted >= 5 cm after the lift
  bool held_after_hold = false;  // still held and lifted after a 2 s hold
  bool held_after_transport = false;
  double lift_m = 0.0;
  std::string failure;
};

class Scripter {
 public:
  explicit Scripter(World& world) : world_(world) {}

  // Moves the fingertip in a straight line to p_BF (top-down, jaw at yaw) at speed_m_s,
  // one IK goal per control step, then waits `settle_steps` control steps.
  absl::Status MoveTo(const Eigen::Vector3d& p_BF, double yaw_rad, double speed_m_s,
                      GripperCommand gripper, int settle_steps = 1) {
    const Eigen::Vector3d start = current_;
    const double distance = (p_BF - start).norm();
    const int steps =
        std::max(1, static_cast<int>(std::ceil(distance / (speed_m_s * kControlDt_s))));
    for (int k = 1; k <= steps + settle_steps; ++k) {
      const double t = std::min(1.0, static_cast<double>(k) / steps);
      const Eigen::Vector3d p = start + t * (p_BF - start);
      const double yaw = yaw_start_ + t * (yaw_rad - yaw_start_);
      absl::StatusOr<robot::JointVector> q = robot::SolveTopDownIk(p, yaw, q_);
      if (!q.ok()) return q.status();
      q_ = *q;
      ArmGoal cmd;
      cmd.position_rad = q_;
      cmd.gripper = gripper;
      absl::StatusOr<StepResult> r = world_.StepControl(cmd);
      if (!r.ok()) return r.status();
      last_ = *r;
    }
    current_ = p_BF;
    yaw_start_ = yaw_rad;
    return absl::OkStatus();
  }

  // Starts from the arm's present fingertip position (after Reset the arm is asleep: first
  // go to a safe point above the workspace).
  absl::Status Begin(const Eigen::Vector3d& p_above, double yaw_rad) {
    q_ = robot::Wx250s().sleep_pose_rad;
    absl::StatusOr<robot::JointVector> q = robot::SolveTopDownIk(p_above, yaw_rad, q_);
    if (!q.ok()) return q.status();
    // Joint-space move from sleep to the first top-down pose, 0.05 rad per step per joint.
    robot::JointVector from = q_;
    const double span = (*q - from).cwiseAbs().maxCoeff();
    const int steps = std::max(1, static_cast<int>(std::ceil(span / 0.12)));
    for (int k = 1; k <= steps + 3; ++k) {
      const double t = std::min(1.0, static_cast<double>(k) / steps);
      ArmGoal cmd;
      cmd.position_rad = from + t * (*q - from);
      cmd.gripper = {GripperCommand::Mode::kOpen, 1.0};
      absl::StatusOr<StepResult> r = world_.StepControl(cmd);
      if (!r.ok()) return r.status();
      last_ = *r;
    }
    q_ = *q;
    current_ = p_above;
    yaw_start_ = yaw_rad;
    return absl::OkStatus();
  }

  const StepResult& last() const { return last_; }

 private:
  World& world_;
  robot::JointVector q_ = robot::JointVector::Zero();
  Eigen::Vector3d current_ = Eigen::Vector3d::Zero();
  double yaw_start_ = 0.0;
  StepResult last_;
};

inline double YawOf(const Eigen::Isometry3d& X) {
  return std::atan2(X.linear()(1, 0), X.linear()(0, 0));
}

// Folds a jaw yaw into (-pi/2, pi/2] (the jaw axis is symmetric).
inline double FoldJawYaw(double yaw) {
  const double pi = 3.14159265358979323846;
  while (yaw > pi / 2) yaw -= pi;
  while (yaw <= -pi / 2) yaw += pi;
  return yaw;
}

// Picks object `object_id` at the fingertip point p_OF (object frame) with the jaw at
// jaw_yaw_O, lifts 12 cm, holds 2 s, carries it 0.15 m sideways and checks it each phase.
inline absl::StatusOr<PickOutcome> ScriptedPick(World& world, int object_id,
                                                const Eigen::Vector3d& p_OF, double jaw_yaw_O,
                                                double effort = 1.0) {
  absl::StatusOr<GroundTruth> gt = world.GetGroundTruth();
  if (!gt.ok()) return gt.status();
  const ObjectState& obj = gt->objects[object_id - 1];
  Eigen::Vector3d p_BF = obj.X_BO * p_OF;
  p_BF.z() = p_OF.z();
  const double yaw = FoldJawYaw(YawOf(obj.X_BO) + jaw_yaw_O);
  const Eigen::Vector3d above = p_BF + Eigen::Vector3d(0, 0, 0.12);
  const GripperCommand open{GripperCommand::Mode::kOpen, 1.0};
  const GripperCommand close{GripperCommand::Mode::kClose, effort};
  Scripter s(world);
  PickOutcome out;
  auto check = [&](bool& flag) -> absl::Status {
    absl::StatusOr<GroundTruth> now = world.GetGroundTruth();
    if (!now.ok()) return now.status();
    const ObjectState& o = now->objects[object_id - 1];
    out.lift_m = o.lift_m;
    flag = o.held && o.lift_m >= 0.05;
    if (!flag && out.failure.empty()) {
      out.failure = "left " + std::to_string(o.touching_left_finger) + " right " +
                    std::to_string(o.touching_right_finger) + " table " +
                    std::to_string(o.touching_table) + " lift " + std::to_string(o.lift_m) +
                    " fingers " + std::to_string(now->joints.finger_left_m) + " " +
                    std::to_string(now->joints.finger_right_m);
    }
    return absl::OkStatus();
  };
  absl::Status st = s.Begin(above, yaw);
  if (!st.ok()) return st;
  if (st = s.MoveTo(p_BF, yaw, 0.10, open, 1); !st.ok()) return st;
  if (st = s.MoveTo(p_BF, yaw, 0.10, close, 3); !st.ok()) return st;
  if (st = s.MoveTo(above, yaw, 0.10, close, 1); !st.ok()) return st;
  if (st = check(out.lifted); !st.ok()) return st;
  if (st = s.MoveTo(above, yaw, 0.10, close, 10); !st.ok()) return st;  // 2 s hold
  if (st = check(out.held_after_hold); !st.ok()) return st;
  // Transport at normal arm speed toward the other side of the workspace.
  const Eigen::Vector3d away(above.x(), above.y() > 0 ? above.y() - 0.15 : above.y() + 0.15,
                             above.z());
  if (st = s.MoveTo(away, yaw, 0.20, close, 2); !st.ok()) return st;
  if (st = check(out.held_after_transport); !st.ok()) return st;
  return out;
}

}  // namespace clasp::sim::testing
