#pragma once
// DynamixelArm: the real WidowX 250S behind the clasp::controller::Arm interface, speaking
// Dynamixel Protocol 2.0 through a DynamixelBus. One SYNC_READ per ReadState and one
// SYNC_WRITE per WriteGoal; the shadow servos follow through their Secondary ID.
//
// Not thread-safe: one owner thread drives the arm.

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/controller/arm.h"
#include "services/controller/dynamixel/dxl_bus.h"
#include "services/controller/dynamixel/serial_port.h"
#include "services/controller/dynamixel/wx250s_servo_map.h"

namespace clasp::controller {

struct DynamixelArmOptions {
  std::string device = "/dev/ttyDXL";  // the Interbotix udev name of the U2D2
  int baud = 1'000'000;
  dynamixel::BusOptions bus;
  // Nominal control period reported by control_period().
  absl::Duration control_period = absl::Milliseconds(20);
  // Time-based profile written with every goal: the servo reaches each goal in
  // profile_time, accelerating over profile_acceleration_time (≤ half of it; the servo
  // clamps). Both are sent in ms.
  absl::Duration profile_time = absl::Milliseconds(100);
  absl::Duration profile_acceleration_time = absl::Milliseconds(25);
  // Gripper PWM magnitudes in counts (885 = 100 %): opening uses open_pwm; closing
  // squeezes with close_pwm_min + effort_fraction·(close_pwm_max − close_pwm_min).
  // Defaults follow Interbotix' gripper pressure limits 150..350.
  int open_pwm = 350;
  int close_pwm_min = 150;
  int close_pwm_max = 350;
  // Opening stops (PWM 0) once each finger is this close to its maximum travel.
  double open_stop_margin_m = 0.001;
  // A joint reads as stalled (ArmState::stalled) when its primary servo's output torque is
  // at least this fraction of the servo's stall torque while the joint moves slower than
  // stall_velocity_rad_s: the servo is pushing with all it has and getting nowhere.
  double stall_torque_fraction = 0.95;
  double stall_velocity_rad_s = 0.05;
};

class DynamixelArm : public Arm {
 public:
  // Opens the serial port (see dynamixel::SerialPort::Open for its errors); does not talk to
  // the servos until Connect().
  static absl::StatusOr<std::unique_ptr<DynamixelArm>> Open(const DynamixelArmOptions& options);

  // Uses an already open transport (a pty in tests).
  DynamixelArm(std::unique_ptr<dynamixel::Transport> transport, const DynamixelArmOptions& options);
  ~DynamixelArm() override;

  // PINGs all nine servos (UNAVAILABLE naming a servo that does not answer,
  // FAILED_PRECONDITION naming one with the wrong model number or a hardware error), turns
  // torque off, writes each servo's EEPROM settings (drive mode, operating mode, secondary
  // ID) and reads them back, sets goal := present, then turns torque on and verifies it on
  // all nine (shadows through their Secondary ID).
  absl::Status Connect() override;

  // One SYNC_READ of Present Current/Velocity/Position (126..135) from the seven primary
  // servos. effort_n_m is each joint's load torque: the primary's Present Current (XM430) or
  // Present Load (XL430) as torque (dynamixel::EffortUnitsToNewtonMetres), times the servos on
  // the joint (a shadow carries the same share); stalled as in DynamixelArmOptions; no
  // contacts (the arm has no contact sensing). FAILED_PRECONDITION if not connected, or naming the
  // servo and its Hardware Error Status if one raises the alert (torque is then turned off on all
  // servos); UNAVAILABLE if the bus fails after retries (torque off attempted).
  absl::StatusOr<ArmState> ReadState() override;

  // One SYNC_WRITE of Goal PWM .. Goal Position (100..119) to the seven primary servos: for
  // the arm servos the goal position and the time-based profile (Goal PWM = PWM limit), for
  // the gripper the Goal PWM from the command. INVALID_ARGUMENT (nothing written) for a
  // non-finite goal or effort_fraction outside [0, 1]; OUT_OF_RANGE for a joint goal beyond
  // ±π; FAILED_PRECONDITION if not connected.
  absl::Status WriteGoal(const ArmGoal& goal) override;

  // Reads the present positions and writes them as goals (gripper PWM unchanged).
  absl::Status Halt() override;

  // Torque off on all nine servos (one SYNC_WRITE, no replies). Safe to call repeatedly and
  // before Connect().
  absl::Status Release() override;

  absl::Duration control_period() const override { return options_.control_period; }

  // Hardware Error Status (address 70) of every servo, by ID; UNAVAILABLE if one does not
  // answer.
  absl::StatusOr<std::map<uint8_t, uint8_t>> ReadHardwareErrors();

  // REBOOTs servo `id` (clears its hardware error; torque comes back off), and its shadow if
  // `id` is a primary with one. The arm then needs Connect() again. NOT_FOUND for an ID that
  // is not in the servo map.
  absl::Status Reboot(uint8_t id);

  bool connected() const { return connected_; }
  dynamixel::DynamixelBus& bus() { return bus_; }

 private:
  // Turns on FAILED_PRECONDITION naming the first servo with an alert; reads its status.
  absl::Status HardwareErrorStatus(uint8_t id);
  absl::Status Fail(absl::Status status);  // torque off, mark disconnected, return status
  absl::Status WriteTorque(bool on);
  absl::Status WriteGoalTicks(const std::array<int32_t, robot::kNumArmJoints>& ticks,
                              int16_t gripper_pwm);

  std::unique_ptr<dynamixel::Transport> transport_;
  DynamixelArmOptions options_;
  dynamixel::DynamixelBus bus_;
  bool connected_ = false;
  bool torque_enabled_ = false;
  int16_t gripper_pwm_ = 0;
  GripperCommand::Mode gripper_mode_ = GripperCommand::Mode::kHold;
  double last_finger_m_ = 0.0;
};

}  // namespace clasp::controller
