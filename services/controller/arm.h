#pragma once
// The arm backend interface: the one seam between the controller's motion logic and either
// the simulated arm (SimArm, a simulator session over gRPC) or the real WidowX 250S on its
// Dynamixel bus (DynamixelArm). Nothing above this interface knows which one it drives.

#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/robot/arm_command.h"
#include "services/common/robot/wx250s.h"

namespace clasp::controller {

// Link names of the WidowX 250S as contacts name them (JointState.contacts on the wire).
inline constexpr std::string_view kBaseLink = "base";
inline constexpr std::string_view kFingerLeftLink = "finger_left";
inline constexpr std::string_view kFingerRightLink = "finger_right";

// One contact of an arm link with something else during the last control cycle.
struct ArmContact {
  // "base", "waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate" (the
  // palm), "finger_left" or "finger_right".
  std::string link;
  std::string other;                // "table", "floor" or the touched object's label
  int other_object_id = 0;          // the object's instance id; 0 for the table and the floor
  double max_normal_force_n = 0.0;  // largest normal force on the link during the cycle
  Eigen::Vector3d p_BContact = Eigen::Vector3d::Zero();  // where, at that force; metres in B

  // The finger pads are meant to touch things (grasping); every other link is not.
  bool is_finger_pad() const { return link == kFingerLeftLink || link == kFingerRightLink; }
  // The base does not move: something touching it was not hit by the arm.
  bool is_base() const { return link == kBaseLink; }
};

// Measured state of the arm at one instant.
struct ArmState {
  robot::JointVector position_rad = robot::JointVector::Zero();
  robot::JointVector velocity_rad_s = robot::JointVector::Zero();
  // Load torque on each joint about its axis, N·m (hardware: present current times the
  // servo's torque constant; the simulator: from contacts and the load it carries).
  robot::JointVector effort_n_m = robot::JointVector::Zero();
  // Per joint: its servo stalled at its torque limit during the last control cycle.
  std::array<bool, robot::kNumArmJoints> stalled{};
  // Every link that touched something during the last control cycle (the simulator; a real
  // arm has no contact sensing and reports none).
  std::vector<ArmContact> contacts;
  // The goal's guard (ArmGoal::stop_on_contact) stopped the arm during the last control
  // cycle; `contacts` and `stalled` say why.
  bool contact_stop = false;
  // Current sensing on the real arm (DynamixelArm; the simulator leaves both at their
  // defaults and reports contacts instead). collision: per joint, its servo pushes at least
  // DynamixelArmOptions::collision_torque_fraction of its stall torque while it lags its goal
  // and does not move — the arm is pressing against something (below the stall level).
  std::array<bool, robot::kNumArmJoints> collision{};
  enum class GripperSense {
    kUnknown,        // not sensed (the simulator), or the gripper is not closing
    kClosing,        // closing, the fingers still move
    kHoldingObject,  // closing, stopped with the fingers apart and loaded: something is held
    kClosedEmpty,    // closing, stopped at the closed end: nothing between the fingers
  };
  GripperSense gripper_sense = GripperSense::kUnknown;
  double finger_position_m = 0.0;  // each finger's distance from the gripper centre
  double finger_velocity_m_s = 0.0;
  bool torque_enabled = false;
  absl::Time stamp = absl::InfinitePast();
};

// One servo of a real arm and its fault state (Dynamixel Hardware Error Status, address 70).
struct ServoFault {
  int servo_id = 0;
  std::string servo;              // Interbotix motor name ("elbow_shadow")
  std::string joint;              // the joint it drives ("elbow", "gripper")
  int hardware_error_status = 0;  // the status byte; 0 = none
  std::string description;        // "overload", "no reply"
  bool torque_enabled = false;
};

// What a backend knows about its own health (ReadHealth).
struct ArmHealth {
  bool connected = false;
  std::vector<ServoFault> faults;  // faulted servos only
  std::string last_error;          // the error that last failed a call, if any
};

// One control cycle's goal and gripper command: defined once for the simulator and the arm
// backends (services/common/robot/arm_command.h).
using robot::ArmGoal;
using robot::GripperCommand;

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

  // Fault state (real arm: each servo's Hardware Error Status). UNIMPLEMENTED by default
  // (the simulated arm has no servos to fault).
  virtual absl::StatusOr<ArmHealth> ReadHealth() {
    return absl::UnimplementedError("this arm backend reports no servo faults");
  }
  // Reboots servo `servo_id` (real arm: Dynamixel REBOOT, instruction 0x08), or every faulted
  // servo for 0; returns the IDs rebooted. Reconnect() afterwards. UNIMPLEMENTED by default.
  virtual absl::StatusOr<std::vector<int>> RebootServo(int servo_id) {
    (void)servo_id;
    return absl::UnimplementedError("this arm backend has no servos to reboot");
  }
  // Connects again after a fault without restarting the process (default: Connect()).
  virtual absl::Status Reconnect() { return Connect(); }
};

}  // namespace clasp::controller
