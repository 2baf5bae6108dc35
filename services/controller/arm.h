#pragma once
// The arm backend interface: the one seam between the controller's motion logic and either
// the simulated arm (SimArm, a simulator session over gRPC) or the real WidowX 250S on its
// Dynamixel bus (DynamixelArm). Nothing above this interface knows which one it drives.

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/robot/wx250s.h"

namespace clasp::controller {

// Measured state of the arm at one instant.
struct ArmState {
  robot::JointVector position_rad = robot::JointVector::Zero();
  robot::JointVector velocity_rad_s = robot::JointVector::Zero();
  robot::JointVector effort = robot::JointVector::Zero();  // servo current in A (sim: N·m)
  double finger_position_m = 0.0;  // each finger's distance from the gripper centre
  double finger_velocity_m_s = 0.0;
  bool torque_enabled = false;
  absl::Time stamp = absl::InfinitePast();
};

// Gripper command for one control cycle: either a finger position goal or an effort.
struct GripperCommand {
  enum class Mode { kHold = 0, kOpen, kClose };
  Mode mode = Mode::kHold;
  // Squeeze effort as a fraction of the gripper's maximum, in [0, 1] (kClose only).
  double effort_fraction = 0.5;
};

// One control-cycle goal: joint position goals (the servos track them within their
// velocity and acceleration profiles) and the gripper command.
struct ArmGoal {
  robot::JointVector position_rad = robot::JointVector::Zero();
  GripperCommand gripper;
};

class Arm {
 public:
  virtual ~Arm() = default;

  // Connects and prepares the arm (PING every servo, torque on). UNAVAILABLE if the arm
  // does not answer; FAILED_PRECONDITION if a servo reports a hardware error.
  virtual absl::Status Connect() = 0;

  // Reads the present state (one bus transaction per cycle on hardware).
  virtual absl::StatusOr<ArmState> ReadState() = 0;

  // Sends one control-cycle goal. Goals must already be inside the safety envelope;
  // INVALID_ARGUMENT for non-finite values.
  virtual absl::Status WriteGoal(const ArmGoal& goal) = 0;

  // Halts at the present position immediately (goal := present position).
  virtual absl::Status Halt() = 0;

  // Releases the arm: torque off on hardware. Safe to call more than once.
  virtual absl::Status Release() = 0;

  // Nominal period of one control cycle for this backend (sim: 0.2 s at 5 Hz).
  virtual absl::Duration control_period() const = 0;
};

}  // namespace clasp::controller
