#pragma once
// DynamixelArm: the real WidowX 250S behind the clasp::controller::Arm interface, speaking
// Dynamixel Protocol 2.0 through a DynamixelBus. One SYNC_READ per ReadState and one
// SYNC_WRITE per WriteGoal (plus one for the gripper's PWM when it changes); the shadow servos
// follow through their Secondary ID.
//
// Faults are per servo: a hardware error on one servo (its alert bit, then its Hardware Error
// Status, address 70) is reported naming it, the other servos keep holding, and the arm
// refuses new goals until RebootServo + Reconnect — in the same process. Torque policy:
// nothing here turns torque off on its own (dropping a real arm that is not resting in its
// sleep pose can damage it or what is below it); Release() follows
// DynamixelArmOptions::release_policy (the controller binary lowers the arm to sleep, then
// turns torque off, on SIGTERM).
//
// Not thread-safe: one owner thread drives the arm (the controller wraps it in SerializedArm).

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/controller/arm.h"
#include "services/controller/dynamixel/dxl_bus.h"
#include "services/controller/dynamixel/serial_port.h"
#include "services/controller/dynamixel/wx250s_servo_map.h"

namespace clasp::controller {

// What Release() does (the controller calls it when it shuts down, e.g. on SIGTERM).
enum class ReleasePolicy {
  // Torque off at once on all nine servos: the arm falls unless it rests in its sleep pose.
  kTorqueOff,
  // Hold: goal := present, torque stays on (the servos keep the arm where it is, powered).
  kHold,
  // Lower to the sleep pose over release_sleep_time (the servos' time-based profile), wait
  // until it is there, then torque off. A faulted or disconnected arm is held instead: moving
  // it with a servo missing could drop it.
  kSleepThenTorqueOff,
};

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
  // ArmState::collision: torque ≥ collision_torque_fraction of stall while the joint lags its
  // goal by more than collision_lag_rad and moves slower than stall_velocity_rad_s.
  double collision_torque_fraction = 0.5;
  double collision_lag_rad = 0.1;
  // ArmState::gripper_sense while closing: the fingers count as stopped below this speed;
  // stopped within gripper_empty_margin_m of the closed end is "empty", farther out with at
  // least gripper_hold_load_fraction of the XL430's full load is "holding".
  double gripper_stopped_m_s = 0.002;
  double gripper_empty_margin_m = 0.002;
  double gripper_hold_load_fraction = 0.05;
  // Return Delay Time Connect writes to every servo (address 9, 2 µs units; Interbotix 0).
  uint8_t return_delay_units = dynamixel::kReturnDelayTimeValue;
  // A shadow whose position differs from its primary's by more than this at Connect gets a
  // new Homing Offset (address 20) so the pair agrees, as Interbotix calibrates its shadows.
  int shadow_calibration_tolerance_ticks = 2;
  // A joint whose Goal Position reads back different from the goal sent this many cycles in a
  // row rejected it (ReadState then fails naming the joint).
  int goal_mismatch_cycles = 2;
  // Release().
  ReleasePolicy release_policy = ReleasePolicy::kTorqueOff;
  absl::Duration release_sleep_time = absl::Seconds(3);
  double release_sleep_tolerance_rad = 0.05;
  // The sleep pose (rad), robot::Wx250s().sleep_pose_rad; the controller sets it from there
  // (this library does not link the robot model).
  std::array<double, robot::kNumArmJoints> sleep_pose_rad = {0, -1.80, 1.55, 0, 0.8, 0};
};

class DynamixelArm : public Arm {
 public:
  // Opens the serial port (see dynamixel::SerialPort::Open for its errors) and reads the
  // adapter's latency timer (dynamixel::ReadLatencyTimer): above 1 ms it logs a warning with
  // the udev rule; the reply timeouts are sized from it (BusOptions). Does not talk to the
  // servos until Connect().
  static absl::StatusOr<std::unique_ptr<DynamixelArm>> Open(const DynamixelArmOptions& options);

  // Uses an already open transport (a pty in tests).
  DynamixelArm(std::unique_ptr<dynamixel::Transport> transport, const DynamixelArmOptions& options);
  ~DynamixelArm() override;

  // PINGs all nine servos (UNAVAILABLE naming a servo that does not answer,
  // FAILED_PRECONDITION naming one with the wrong model number or a hardware error), reads
  // each servo's EEPROM settings (Return Delay Time, drive mode, operating mode, secondary ID,
  // homing offset, velocity limit, position limits) and writes only what differs — turning
  // that one servo's torque off first — then reads them back; calibrates the shadows' Homing
  // Offset; sets goal := present and turns torque on, verified on all nine. A servo already
  // holding keeps holding: Connect after a fault (Reconnect) does not drop the arm.
  absl::Status Connect() override;
  absl::Status Reconnect() override { return Connect(); }

  // One SYNC_READ of Goal Position .. Present Position (116..135: goal, moving, present PWM,
  // current, velocity, position) from all nine servos (the shadows too, so a shadow's fault
  // shows at once). effort_n_m is each joint's load torque: its servos' Present Current
  // (XM430) or Present Load (XL430) as torque (dynamixel::EffortUnitsToNewtonMetres), summed
  // over the primary and its shadow; stalled and collision from the primary's; collision
  // and gripper_sense as in DynamixelArmOptions; no contacts. FAILED_PRECONDITION if not
  // connected; naming the servo and its Hardware Error Status while one reports a fault (the
  // others keep holding); naming the joint whose servo rejected its goal (its Goal Position
  // reads back different, DynamixelArmOptions::goal_mismatch_cycles). UNAVAILABLE if the bus
  // fails after retries (the servos keep their last goals; Reconnect).
  absl::StatusOr<ArmState> ReadState() override;

  // One SYNC_WRITE of Profile Acceleration .. Goal Position (108..119, defined on both models)
  // to the six arm servos; the gripper's Goal PWM (100..101) in a second SYNC_WRITE only when
  // it changes. INVALID_ARGUMENT (nothing written) for a non-finite goal or effort_fraction
  // outside [0, 1]; OUT_OF_RANGE for a joint goal beyond ±π; FAILED_PRECONDITION if not
  // connected or a servo reports a fault.
  absl::Status WriteGoal(const ArmGoal& goal) override;

  // Reads the present positions and writes them as goals (gripper PWM unchanged). Works with a
  // faulted servo: the healthy ones hold.
  absl::Status Halt() override;

  // As DynamixelArmOptions::release_policy. Safe to call repeatedly and before Connect().
  absl::Status Release() override;

  absl::Duration control_period() const override { return options_.control_period; }

  // Connected, and every faulted servo (Hardware Error Status read now; "no reply" for one that
  // does not answer). UNAVAILABLE only if no servo answers at all.
  absl::StatusOr<ArmHealth> ReadHealth() override;
  // REBOOT (0x08) servo `servo_id` and its shadow, or every faulted servo for 0; waits (≤ 2 s)
  // until each answers PING again. Reconnect afterwards. NOT_FOUND for an ID not in the map.
  absl::StatusOr<std::vector<int>> RebootServo(int servo_id) override;

  // Hardware Error Status (address 70) of every servo, by ID; UNAVAILABLE if one does not
  // answer.
  absl::StatusOr<std::map<uint8_t, uint8_t>> ReadHardwareErrors();

  // REBOOTs servo `id` (clears its hardware error; torque comes back off), and its shadow if
  // `id` is a primary with one. The arm then needs Connect() again. NOT_FOUND for an ID that
  // is not in the servo map.
  absl::Status Reboot(uint8_t id);

  bool connected() const { return connected_; }
  // Servos that reported a hardware error since the last Connect, with their status byte.
  const std::map<uint8_t, uint8_t>& faults() const { return faults_; }
  // The adapter latency timer found at Open (nullopt: not a USB-serial device, e.g. a pty).
  const std::optional<dynamixel::LatencyTimer>& latency_timer() const { return latency_timer_; }
  dynamixel::DynamixelBus& bus() { return bus_; }

 private:
  // FAILED_PRECONDITION naming `id` and its Hardware Error Status (read now); records it.
  absl::Status HardwareErrorStatus(uint8_t id);
  absl::Status FaultStatus() const;          // FAILED_PRECONDITION naming every recorded fault
  absl::Status Record(absl::Status status);  // keeps it as last_error_, returns it
  absl::Status WriteTorque(bool on);
  absl::Status ConfigureEeprom(const dynamixel::ServoSpec& spec);
  absl::Status WriteArmGoal(const std::array<int32_t, robot::kNumArmJoints>& ticks,
                            absl::Duration profile_time);
  absl::Status WriteGripperPwm(int16_t pwm, bool force);
  // The SYNC_READ of the state block; no fault handling.
  absl::StatusOr<std::vector<dynamixel::ServoReply>> ReadStateBlock();
  absl::Status SleepThenTorqueOff();

  std::unique_ptr<dynamixel::Transport> transport_;
  DynamixelArmOptions options_;
  dynamixel::DynamixelBus bus_;
  std::optional<dynamixel::LatencyTimer> latency_timer_;
  bool connected_ = false;
  bool torque_enabled_ = false;
  int16_t gripper_pwm_ = 0;
  std::optional<int16_t> gripper_pwm_sent_;
  int gripper_pwm_cycles_ = 0;  // WriteGoal calls since the gripper's PWM was last sent
  GripperCommand::Mode gripper_mode_ = GripperCommand::Mode::kHold;
  double last_finger_m_ = 0.0;
  std::array<int32_t, robot::kNumArmJoints> goal_ticks_{};
  std::array<int, robot::kNumArmJoints> goal_mismatches_{};
  std::map<uint8_t, uint8_t> faults_;
  std::string last_error_;
};

}  // namespace clasp::controller
