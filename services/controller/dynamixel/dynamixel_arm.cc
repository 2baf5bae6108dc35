#include "services/controller/dynamixel/dynamixel_arm.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "services/common/status_macros.h"
#include "spdlog/spdlog.h"

namespace clasp::controller {
namespace {

using dynamixel::AppendLe16;
using dynamixel::AppendLe32;
using dynamixel::ReadLe16;
using dynamixel::ReadLe32;
using dynamixel::ServoLabel;
using dynamixel::ServoSpec;
namespace ct = dynamixel::ct;

// The arm goal written every cycle: Profile Acceleration (108) .. Goal Position (116..119),
// defined on the XM430-W350 and the XL430-W250 alike. Goal PWM (100) and Goal Velocity (104)
// are not part of it (their power-up values, PWM limit and 0, are what position mode needs),
// and Goal Current (102..103), which the XL430s on the wrist and the gripper do not have,
// is never written.
constexpr uint16_t kArmGoalAddress = ct::kProfileAcceleration;
constexpr uint16_t kArmGoalLength = ct::kGoalPosition + 4 - ct::kProfileAcceleration;  // 12
// The state block read every cycle: Goal Position (116) .. Present Position (132..135).
constexpr uint16_t kStateBlockAddress = ct::kGoalPosition;
constexpr uint16_t kStateBlockLength = ct::kPresentPosition + 4 - ct::kGoalPosition;  // 20
constexpr size_t kStateGoal = 0;
constexpr size_t kStateCurrent = ct::kPresentCurrent - ct::kGoalPosition;    // 10
constexpr size_t kStateVelocity = ct::kPresentVelocity - ct::kGoalPosition;  // 12
constexpr size_t kStatePosition = ct::kPresentPosition - ct::kGoalPosition;  // 16
// The EEPROM span Connect reads per servo: Return Delay Time (9) .. Torque Enable (64).
constexpr uint16_t kConfigAddress = ct::kReturnDelayTime;
constexpr uint16_t kConfigLength = ct::kTorqueEnable + 1 - ct::kReturnDelayTime;  // 56
// The gripper's Goal PWM is re-sent this often even when unchanged (a SYNC_WRITE has no
// reply, so a packet lost on the wire would otherwise go unnoticed).
constexpr int kGripperPwmRefreshCycles = 25;
// XL430-W250 Present Load at 100 % (0.1 % units).
constexpr double kFullLoadUnits = 1000.0;

std::vector<uint8_t> AllIds() {
  std::vector<uint8_t> ids;
  for (const ServoSpec& s : dynamixel::Wx250sServos()) ids.push_back(s.id);
  return ids;
}

absl::Status Annotate(const absl::Status& s, const std::string& context) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(context, ": ", s.message()));
}

uint32_t Ms(absl::Duration d) {
  return static_cast<uint32_t>(std::max<int64_t>(0, absl::ToInt64Milliseconds(d)));
}

std::string JointName(int joint) {
  static constexpr const char* kNames[] = {"waist",        "shoulder",    "elbow",
                                           "forearm_roll", "wrist_angle", "wrist_rotate"};
  if (joint == dynamixel::kGripperJoint) return "gripper";
  return joint >= 0 && joint < robot::kNumArmJoints ? kNames[joint] : "unknown";
}

// The reply of servo `id` among `replies` (ReadStateBlock answers all nine, in ID order).
const dynamixel::ServoReply& ReplyFor(const std::vector<dynamixel::ServoReply>& replies,
                                      uint8_t id) {
  for (const dynamixel::ServoReply& r : replies) {
    if (r.id == id) return r;
  }
  return replies.front();  // not reached: the bus returns one reply per ID asked
}

void PutLe32(std::vector<uint8_t>& v, size_t offset, int32_t value) {
  for (int i = 0; i < 4; ++i) {
    v[offset + i] = static_cast<uint8_t>((static_cast<uint32_t>(value) >> (8 * i)) & 0xFF);
  }
}

}  // namespace

absl::StatusOr<std::unique_ptr<DynamixelArm>> DynamixelArm::Open(
    const DynamixelArmOptions& options) {
  ASSIGN_OR_RETURN(std::unique_ptr<dynamixel::SerialPort> port,
                   dynamixel::SerialPort::Open(options.device, options.baud));
  auto arm = std::make_unique<DynamixelArm>(std::move(port), options);
  arm->latency_timer_ = dynamixel::ReadLatencyTimer(options.device);
  if (arm->latency_timer_.has_value()) {
    const absl::Duration latency = arm->latency_timer_->latency;
    arm->bus_.set_adapter_latency(latency);
    if (latency > absl::Milliseconds(1)) {
      // A stock FTDI holds each reply up to 16 ms: every transaction waits for it, so the
      // bus runs at a few dozen transactions per second. The timeouts below account for it.
      spdlog::warn(
          "{}: USB-serial latency timer is {} ms ({}); the Dynamixel bus waits that long for "
          "every reply. Set it to 1 ms: echo 1 | sudo tee {}, or for good with the udev rule "
          "{} in /etc/udev/rules.d/99-dynamixel-latency.rules (then udevadm control "
          "--reload-rules && udevadm trigger). Reply timeouts are sized from it meanwhile.",
          options.device, absl::ToInt64Milliseconds(latency), arm->latency_timer_->sysfs_path,
          arm->latency_timer_->sysfs_path, dynamixel::kLatencyTimerUdevRule);
    }
  } else {
    // A pty (the emulator) or a built-in UART: no adapter latency to wait for.
    spdlog::info(
        "{}: no USB-serial latency_timer in sysfs (not a USB-serial adapter, e.g. a "
        "pty); reply timeouts assume no adapter latency",
        options.device);
  }
  return arm;
}

DynamixelArm::DynamixelArm(std::unique_ptr<dynamixel::Transport> transport,
                           const DynamixelArmOptions& options)
    : transport_(std::move(transport)), options_(options), bus_(transport_.get(), options.bus) {}

// Torque is left as it is: turning it off would drop a real arm that is not in its sleep pose.
DynamixelArm::~DynamixelArm() = default;

absl::Status DynamixelArm::Record(absl::Status status) {
  if (!status.ok()) last_error_ = std::string(status.message());
  return status;
}

absl::Status DynamixelArm::Connect() {
  connected_ = false;
  faults_.clear();
  // Every servo must answer with the expected model and no hardware error.
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    absl::StatusOr<dynamixel::PingReply> ping = bus_.Ping(s.id);
    if (!ping.ok()) {
      return Record(
          Annotate(ping.status(), absl::StrCat(ServoLabel(s.id), " did not answer PING")));
    }
    if (ping->model_number != s.model_number) {
      return Record(absl::FailedPreconditionError(
          absl::StrCat(ServoLabel(s.id), " has model number ", ping->model_number, ", expected ",
                       s.model_number)));
    }
    if (dynamixel::HasAlert(ping->error)) HardwareErrorStatus(s.id).IgnoreError();
  }
  if (!faults_.empty()) return Record(FaultStatus());

  // EEPROM: read, write only what differs (torque off on that servo only), verify. In ID
  // order, so a shadow's primary is configured before the shadow is calibrated against it.
  for (const ServoSpec& s : dynamixel::Wx250sServos()) RETURN_IF_ERROR(Record(ConfigureEeprom(s)));
  bus_.set_return_delay(
      absl::Microseconds(dynamixel::kReturnDelayMicrosPerUnit * options_.return_delay_units));

  // Goal := present before torque on, so nothing jumps (a servo still holding stays put).
  absl::StatusOr<std::vector<dynamixel::ServoReply>> present =
      bus_.SyncRead(ct::kPresentPosition, 4, dynamixel::kPrimaryIds);
  if (!present.ok()) return Record(Annotate(present.status(), "reading present positions"));
  std::array<int32_t, robot::kNumArmJoints> ticks{};
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    ticks[j] = static_cast<int32_t>(ReadLe32((*present)[j].data, 0));
  }
  gripper_pwm_ = 0;
  gripper_mode_ = GripperCommand::Mode::kHold;
  RETURN_IF_ERROR(Record(WriteArmGoal(ticks, options_.profile_time)));
  RETURN_IF_ERROR(Record(WriteGripperPwm(0, /*force=*/true)));

  // Torque on through the primaries; the shadows follow their Secondary ID. Verify all nine.
  RETURN_IF_ERROR(Record(WriteTorque(true)));
  const std::vector<uint8_t> all = AllIds();
  absl::StatusOr<std::vector<dynamixel::ServoReply>> torque =
      bus_.SyncRead(ct::kTorqueEnable, 1, all);
  if (!torque.ok()) return Record(Annotate(torque.status(), "verifying torque"));
  for (const dynamixel::ServoReply& r : *torque) {
    if (r.alert()) HardwareErrorStatus(r.id).IgnoreError();
  }
  if (!faults_.empty()) return Record(FaultStatus());
  for (const dynamixel::ServoReply& r : *torque) {
    if (r.data[0] != 1) {
      return Record(
          absl::FailedPreconditionError(absl::StrCat(ServoLabel(r.id), " did not turn torque on")));
    }
  }
  goal_mismatches_ = {};
  connected_ = true;
  torque_enabled_ = true;
  last_error_.clear();
  return absl::OkStatus();
}

absl::Status DynamixelArm::ConfigureEeprom(const ServoSpec& s) {
  const std::string context = absl::StrCat("configuring ", ServoLabel(s.id));
  const auto at = [](uint16_t address) { return static_cast<size_t>(address - kConfigAddress); };
  absl::StatusOr<dynamixel::ServoReply> read = bus_.Read(s.id, kConfigAddress, kConfigLength);
  if (!read.ok()) return Annotate(read.status(), context);
  const std::vector<uint8_t> have = read->data;
  bool torque_on = have[at(ct::kTorqueEnable)] != 0;
  // EEPROM is locked while torque is on: turn this one servo off (its partner, or the
  // other servos, keep holding).
  const auto unlock = [&]() -> absl::Status {
    if (!torque_on) return absl::OkStatus();
    const std::vector<uint8_t> off = {0};
    absl::StatusOr<dynamixel::ServoReply> w = bus_.Write(s.id, ct::kTorqueEnable, off);
    if (!w.ok()) return Annotate(w.status(), absl::StrCat(context, ": torque off"));
    torque_on = false;
    return absl::OkStatus();
  };
  const auto write_if_different = [&](uint16_t address, const std::vector<uint8_t>& want,
                                      const std::vector<uint8_t>& current) -> absl::Status {
    if (want == current) return absl::OkStatus();
    RETURN_IF_ERROR(unlock());
    absl::StatusOr<dynamixel::ServoReply> w = bus_.Write(s.id, address, want);
    return w.ok() ? absl::OkStatus() : Annotate(w.status(), context);
  };
  const auto slice = [&](uint16_t address, size_t n) {
    return std::vector<uint8_t>(have.begin() + static_cast<std::ptrdiff_t>(at(address)),
                                have.begin() + static_cast<std::ptrdiff_t>(at(address) + n));
  };

  // Return Delay Time, Drive Mode, Operating Mode, Secondary ID (9..12).
  const std::vector<uint8_t> modes = {options_.return_delay_units, s.drive_mode, s.operating_mode,
                                      s.secondary_id};
  RETURN_IF_ERROR(write_if_different(ct::kReturnDelayTime, modes, slice(ct::kReturnDelayTime, 4)));

  // Homing Offset (20..23): 0, except a shadow's, calibrated so that its Present Position
  // equals its primary's (Interbotix "calibrate: true" shadows). Both read now, after the
  // drive modes above are in place.
  const int32_t homing_now = static_cast<int32_t>(ReadLe32(have, at(ct::kHomingOffset)));
  int32_t homing = s.primary() ? 0 : homing_now;
  // Only while the shadow's torque is off (bring-up, or after its reboot): a torqued pair
  // already agrees through its goal, and the joint may be moving between the two reads.
  if (!s.primary() && !torque_on) {
    absl::StatusOr<dynamixel::ServoReply> p = bus_.Read(s.secondary_id, ct::kPresentPosition, 4);
    if (!p.ok()) return Annotate(p.status(), absl::StrCat(context, ": primary position"));
    absl::StatusOr<dynamixel::ServoReply> q = bus_.Read(s.id, ct::kPresentPosition, 4);
    if (!q.ok()) return Annotate(q.status(), absl::StrCat(context, ": position"));
    const int32_t diff =
        static_cast<int32_t>(ReadLe32(p->data, 0)) - static_cast<int32_t>(ReadLe32(q->data, 0));
    homing = std::abs(diff) > options_.shadow_calibration_tolerance_ticks ? homing_now + diff
                                                                          : homing_now;
  }
  std::vector<uint8_t> homing_bytes;
  AppendLe32(homing_bytes, static_cast<uint32_t>(homing));
  RETURN_IF_ERROR(write_if_different(ct::kHomingOffset, homing_bytes, slice(ct::kHomingOffset, 4)));

  // Velocity Limit, Max Position Limit, Min Position Limit (44..55).
  std::vector<uint8_t> limits;
  AppendLe32(limits, static_cast<uint32_t>(dynamixel::kVelocityLimitValue));
  AppendLe32(limits, static_cast<uint32_t>(s.max_position_tick));
  AppendLe32(limits, static_cast<uint32_t>(s.min_position_tick));
  RETURN_IF_ERROR(write_if_different(ct::kVelocityLimit, limits, slice(ct::kVelocityLimit, 12)));

  // Verify what the servo now holds.
  absl::StatusOr<dynamixel::ServoReply> back = bus_.Read(s.id, kConfigAddress, kConfigLength);
  if (!back.ok()) return Annotate(back.status(), absl::StrCat(context, ": read back"));
  std::vector<uint8_t> want = back->data;
  std::copy(modes.begin(), modes.end(), want.begin() + at(ct::kReturnDelayTime));
  PutLe32(want, at(ct::kHomingOffset), homing);
  std::copy(limits.begin(), limits.end(), want.begin() + at(ct::kVelocityLimit));
  if (back->data != want) {
    const auto& d = back->data;
    return absl::FailedPreconditionError(absl::StrFormat(
        "%s: EEPROM read back return delay/drive mode/operating mode/secondary ID %d/%d/%d/%d, "
        "homing offset %d, velocity limit %d, position limits %d..%d; wrote %d/%d/%d/%d, %d, "
        "%d, %d..%d",
        context, d[0], d[1], d[2], d[3], static_cast<int32_t>(ReadLe32(d, at(ct::kHomingOffset))),
        ReadLe32(d, at(ct::kVelocityLimit)), ReadLe32(d, at(ct::kMinPositionLimit)),
        ReadLe32(d, at(ct::kMaxPositionLimit)), modes[0], modes[1], modes[2], modes[3], homing,
        dynamixel::kVelocityLimitValue, s.min_position_tick, s.max_position_tick));
  }
  return absl::OkStatus();
}

absl::Status DynamixelArm::WriteTorque(bool on) {
  // Off: every servo explicitly (also when secondary IDs are not set up yet). On: the
  // primaries only.
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> data;
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    if (on && !s.primary()) continue;
    data.push_back({s.id, {static_cast<uint8_t>(on ? 1 : 0)}});
  }
  RETURN_IF_ERROR(bus_.SyncWrite(ct::kTorqueEnable, 1, data));
  torque_enabled_ = on;
  return absl::OkStatus();
}

absl::Status DynamixelArm::WriteArmGoal(const std::array<int32_t, robot::kNumArmJoints>& ticks,
                                        absl::Duration profile_time) {
  const uint32_t profile_ms = Ms(profile_time);
  const uint32_t accel_ms = std::min(Ms(options_.profile_acceleration_time), profile_ms / 2);
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> data;
  data.reserve(dynamixel::kJointServoIds.size());
  for (size_t j = 0; j < dynamixel::kJointServoIds.size(); ++j) {
    std::vector<uint8_t> block;
    block.reserve(kArmGoalLength);
    AppendLe32(block, accel_ms);
    AppendLe32(block, profile_ms);
    AppendLe32(block, static_cast<uint32_t>(ticks[j]));
    data.push_back({dynamixel::kJointServoIds[j], std::move(block)});
  }
  RETURN_IF_ERROR(bus_.SyncWrite(kArmGoalAddress, kArmGoalLength, data));
  goal_ticks_ = ticks;
  return absl::OkStatus();
}

absl::Status DynamixelArm::WriteGripperPwm(int16_t pwm, bool force) {
  ++gripper_pwm_cycles_;
  if (!force && gripper_pwm_sent_ == pwm && gripper_pwm_cycles_ < kGripperPwmRefreshCycles) {
    return absl::OkStatus();
  }
  std::vector<uint8_t> block;
  AppendLe16(block, static_cast<uint16_t>(pwm));
  const std::vector<std::pair<uint8_t, std::vector<uint8_t>>> data = {
      {dynamixel::kGripperId, block}};
  RETURN_IF_ERROR(bus_.SyncWrite(ct::kGoalPwm, 2, data));
  gripper_pwm_sent_ = pwm;
  gripper_pwm_cycles_ = 0;
  return absl::OkStatus();
}

absl::Status DynamixelArm::HardwareErrorStatus(uint8_t id) {
  absl::StatusOr<dynamixel::ServoReply> r = bus_.Read(id, ct::kHardwareErrorStatus, 1);
  if (!r.ok()) {
    faults_[id] = 0xFF;
    return absl::FailedPreconditionError(
        absl::StrCat(ServoLabel(id),
                     " raised a hardware error alert; reading its Hardware "
                     "Error Status failed: ",
                     r.status().message()));
  }
  faults_[id] = r->data[0];
  return absl::FailedPreconditionError(absl::StrFormat(
      "%s reports hardware error status 0x%02X (%s); its torque is off, the other servos hold: "
      "RebootServo it and ReconnectArm",
      ServoLabel(id), r->data[0], dynamixel::HardwareErrorName(r->data[0])));
}

absl::Status DynamixelArm::FaultStatus() const {
  std::vector<std::string> parts;
  for (const auto& [id, status] : faults_) {
    parts.push_back(status == 0xFF
                        ? absl::StrCat(ServoLabel(id), " raised an alert (status unreadable)")
                        : absl::StrFormat("%s reports hardware error status 0x%02X (%s)",
                                          ServoLabel(id), status,
                                          dynamixel::HardwareErrorName(status)));
  }
  return absl::FailedPreconditionError(
      absl::StrCat(absl::StrJoin(parts, "; "),
                   "; its torque is off, the other servos hold: RebootServo it and ReconnectArm"));
}

absl::StatusOr<std::vector<dynamixel::ServoReply>> DynamixelArm::ReadStateBlock() {
  // All nine: the shadows too, so that a shadow's fault (its alert bit) shows in the cycle it
  // happens and its current adds to its joint's load.
  static const std::vector<uint8_t> kAll = AllIds();
  return bus_.SyncRead(kStateBlockAddress, kStateBlockLength, kAll);
}

absl::StatusOr<ArmState> DynamixelArm::ReadState() {
  if (!connected_) {
    return absl::FailedPreconditionError(
        last_error_.empty()
            ? "arm not connected (call Connect)"
            : absl::StrCat("arm not connected (ReconnectArm); last error: ", last_error_));
  }
  if (!faults_.empty()) return FaultStatus();
  absl::StatusOr<std::vector<dynamixel::ServoReply>> replies = ReadStateBlock();
  if (!replies.ok()) {
    // The servos keep their last goals (they hold); the bus must be re-established.
    connected_ = false;
    return Record(Annotate(replies.status(),
                           "reading arm state (the servos hold their last goals; ReconnectArm)"));
  }
  for (const dynamixel::ServoReply& r : *replies) {
    if (r.alert()) HardwareErrorStatus(r.id).IgnoreError();
  }
  if (!faults_.empty()) return Record(FaultStatus());

  ArmState state;
  double gripper_load_units = 0.0;
  std::optional<std::string> rejected;
  for (size_t i = 0; i < replies->size(); ++i) {
    const dynamixel::ServoReply& r = (*replies)[i];
    const ServoSpec* spec = dynamixel::FindServo(r.id);
    const auto goal = static_cast<int32_t>(ReadLe32(r.data, kStateGoal));
    const auto current = static_cast<int16_t>(ReadLe16(r.data, kStateCurrent));
    const auto velocity = static_cast<int32_t>(ReadLe32(r.data, kStateVelocity));
    const auto position = static_cast<int32_t>(ReadLe32(r.data, kStatePosition));
    if (spec->joint == dynamixel::kGripperJoint) {
      const double q = dynamixel::TickToRad(position);
      state.finger_position_m = dynamixel::GripperRadToFingerM(q);
      state.finger_velocity_m_s = dynamixel::GripperRadPerSecToFingerMPerSec(
          q, dynamixel::VelocityUnitsToRadPerSec(velocity));
      gripper_load_units = current;
      continue;
    }
    const int j = spec->joint;
    const double servo_n_m = dynamixel::EffortUnitsToNewtonMetres(spec->model_number, current);
    if (!spec->primary()) {
      // A shadow shares its joint's load (its reverse drive mode reports it with the
      // primary's sign); its position and goal follow the primary's.
      state.effort_n_m[j] += servo_n_m;
      continue;
    }
    state.position_rad[j] = dynamixel::TickToRad(position);
    state.velocity_rad_s[j] = dynamixel::VelocityUnitsToRadPerSec(velocity);
    const double stall_n_m = dynamixel::StallTorqueNm(spec->model_number);
    const bool slow = std::abs(state.velocity_rad_s[j]) < options_.stall_velocity_rad_s;
    state.effort_n_m[j] += servo_n_m;
    state.stalled[j] = std::abs(servo_n_m) >= options_.stall_torque_fraction * stall_n_m && slow;
    const double lag_rad = std::abs(dynamixel::TickToRad(goal) - state.position_rad[j]);
    state.collision[j] = state.stalled[j] ||
                         (std::abs(servo_n_m) >= options_.collision_torque_fraction * stall_n_m &&
                          slow && lag_rad > options_.collision_lag_rad);
    // A goal the servo rejected (outside its position limits, or a write it refused) leaves
    // its Goal Position at the old value: a SYNC_WRITE has no reply, so this is where it shows.
    if (goal != goal_ticks_[j]) {
      if (++goal_mismatches_[j] >= options_.goal_mismatch_cycles && !rejected) {
        rejected = absl::StrFormat(
            "joint %s: %s did not take its goal: sent tick %d (%.4f rad), its Goal Position "
            "reads %d (position limits %d..%d)",
            JointName(j), ServoLabel(r.id), goal_ticks_[j], dynamixel::TickToRad(goal_ticks_[j]),
            goal, spec->min_position_tick, spec->max_position_tick);
      }
    } else {
      goal_mismatches_[j] = 0;
    }
  }
  if (rejected) return Record(absl::FailedPreconditionError(*rejected));

  // Grasp sensing from the gripper's Present Load while it closes (PWM mode: it pushes until
  // something stops the fingers).
  const bool closing = gripper_mode_ == GripperCommand::Mode::kClose && gripper_pwm_ < 0;
  const bool stopped = std::abs(state.finger_velocity_m_s) < options_.gripper_stopped_m_s;
  if (!closing) {
    state.gripper_sense = ArmState::GripperSense::kUnknown;
  } else if (!stopped) {
    state.gripper_sense = ArmState::GripperSense::kClosing;
  } else if (state.finger_position_m <= dynamixel::kFingerMinM + options_.gripper_empty_margin_m) {
    state.gripper_sense = ArmState::GripperSense::kClosedEmpty;
  } else if (std::abs(gripper_load_units) >= options_.gripper_hold_load_fraction * kFullLoadUnits) {
    state.gripper_sense = ArmState::GripperSense::kHoldingObject;
  } else {
    state.gripper_sense = ArmState::GripperSense::kClosing;
  }
  last_finger_m_ = state.finger_position_m;
  state.torque_enabled = torque_enabled_;
  state.stamp = absl::Now();
  return state;
}

absl::Status DynamixelArm::WriteGoal(const ArmGoal& goal) {
  // Validate everything before anything is written.
  std::array<int32_t, robot::kNumArmJoints> ticks{};
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    const double q = goal.position_rad[j];
    if (!std::isfinite(q)) {
      return absl::InvalidArgumentError(
          absl::StrCat("goal.position_rad[", j, "] is not finite (", q, ")"));
    }
    if (std::abs(q) > std::numbers::pi + 1e-9) {
      return absl::OutOfRangeError(
          absl::StrCat("goal.position_rad[", j, "] = ", q, " is beyond ±π"));
    }
    ticks[j] = std::clamp(dynamixel::RadToTick(q), 0, dynamixel::kMaxTick);
  }
  const double f = goal.gripper.effort_fraction;
  if (!std::isfinite(f) || f < 0.0 || f > 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("goal.gripper.effort_fraction = ", f, " is not in [0, 1]"));
  }
  if (!connected_) return absl::FailedPreconditionError("arm not connected (call Connect)");
  if (!faults_.empty()) return FaultStatus();

  // Gripper: kHold keeps the last command (a squeeze keeps squeezing); opening stops at
  // the end of the travel so the servo does not stall against it.
  if (goal.gripper.mode == GripperCommand::Mode::kOpen) {
    gripper_mode_ = GripperCommand::Mode::kOpen;
  } else if (goal.gripper.mode == GripperCommand::Mode::kClose) {
    gripper_mode_ = GripperCommand::Mode::kClose;
    gripper_pwm_ = static_cast<int16_t>(-std::lround(
        options_.close_pwm_min + f * (options_.close_pwm_max - options_.close_pwm_min)));
  }
  if (gripper_mode_ == GripperCommand::Mode::kOpen) {
    const bool at_stop = last_finger_m_ >= dynamixel::kFingerMaxM - options_.open_stop_margin_m;
    gripper_pwm_ = static_cast<int16_t>(at_stop ? 0 : options_.open_pwm);
  }
  absl::Status s = WriteArmGoal(ticks, options_.profile_time);
  if (s.ok()) s = WriteGripperPwm(gripper_pwm_, /*force=*/false);
  if (!s.ok()) {
    connected_ = false;
    return Record(Annotate(s, "writing goal"));
  }
  return absl::OkStatus();
}

absl::Status DynamixelArm::Halt() {
  if (!connected_) return absl::FailedPreconditionError("arm not connected (call Connect)");
  // Works with a faulted servo too: the healthy ones hold where they are.
  absl::StatusOr<std::vector<dynamixel::ServoReply>> replies = ReadStateBlock();
  if (!replies.ok()) {
    connected_ = false;
    return Record(Annotate(replies.status(), "halting"));
  }
  std::array<int32_t, robot::kNumArmJoints> ticks{};
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    const dynamixel::ServoReply& r = ReplyFor(*replies, dynamixel::kJointServoIds[j]);
    ticks[j] =
        std::clamp(static_cast<int32_t>(ReadLe32(r.data, kStatePosition)), 0, dynamixel::kMaxTick);
  }
  goal_mismatches_ = {};
  absl::Status s = WriteArmGoal(ticks, options_.profile_time);
  if (!s.ok()) {
    connected_ = false;
    return Record(Annotate(s, "halting"));
  }
  return absl::OkStatus();
}

absl::Status DynamixelArm::SleepThenTorqueOff() {
  std::array<int32_t, robot::kNumArmJoints> ticks{};
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    ticks[j] = std::clamp(dynamixel::RadToTick(options_.sleep_pose_rad[j]), 0, dynamixel::kMaxTick);
  }
  // The servos' time-based profile interpolates the whole way in release_sleep_time.
  RETURN_IF_ERROR(WriteArmGoal(ticks, options_.release_sleep_time));
  RETURN_IF_ERROR(WriteGripperPwm(0, /*force=*/true));
  const absl::Time deadline = absl::Now() + options_.release_sleep_time + absl::Seconds(2);
  while (true) {
    ASSIGN_OR_RETURN(const std::vector<dynamixel::ServoReply> replies, ReadStateBlock());
    double worst = 0.0;
    for (int j = 0; j < robot::kNumArmJoints; ++j) {
      const dynamixel::ServoReply& r = ReplyFor(replies, dynamixel::kJointServoIds[j]);
      const double q = dynamixel::TickToRad(static_cast<int32_t>(ReadLe32(r.data, kStatePosition)));
      worst = std::max(worst, std::abs(q - options_.sleep_pose_rad[j]));
    }
    if (worst <= options_.release_sleep_tolerance_rad) break;
    if (absl::Now() > deadline) {
      // Not at rest: keep holding rather than drop it.
      return absl::DeadlineExceededError(absl::StrFormat(
          "the arm did not reach its sleep pose (%.3f rad away) in %s; torque left on", worst,
          absl::FormatDuration(options_.release_sleep_time + absl::Seconds(2))));
    }
    absl::SleepFor(absl::Milliseconds(50));
  }
  RETURN_IF_ERROR(WriteTorque(false));
  // Verified: the arm is left resting with torque off on all nine.
  ASSIGN_OR_RETURN(const std::vector<dynamixel::ServoReply> torque,
                   bus_.SyncRead(ct::kTorqueEnable, 1, AllIds()));
  for (const dynamixel::ServoReply& r : torque) {
    if (r.data[0] != 0) {
      return absl::InternalError(absl::StrCat(ServoLabel(r.id), " kept its torque on"));
    }
  }
  return absl::OkStatus();
}

absl::Status DynamixelArm::Release() {
  switch (options_.release_policy) {
    case ReleasePolicy::kTorqueOff:
      connected_ = false;
      return WriteTorque(false);
    case ReleasePolicy::kHold: {
      absl::Status s = connected_ ? Halt() : absl::OkStatus();
      spdlog::info("release: holding the arm where it is, torque left on");
      connected_ = false;
      return s;
    }
    case ReleasePolicy::kSleepThenTorqueOff: {
      if (!connected_ || !faults_.empty()) {
        // Moving a faulted or unreachable arm could drop it: it keeps holding.
        spdlog::warn("release: the arm is {}; torque left on (holding), lower it by hand",
                     !connected_ ? "not connected" : "faulted");
        connected_ = false;
        return absl::OkStatus();
      }
      absl::Status s = SleepThenTorqueOff();
      if (s.ok()) {
        spdlog::info("release: the arm rests in its sleep pose, torque off on all nine servos");
      } else {
        spdlog::warn("release: {}", s.ToString());
      }
      connected_ = false;
      return s;
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<ArmHealth> DynamixelArm::ReadHealth() {
  ArmHealth health;
  int answered = 0;
  // Torque Enable (64) .. Hardware Error Status (70) in one READ per servo.
  constexpr uint16_t kLength = ct::kHardwareErrorStatus + 1 - ct::kTorqueEnable;
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    ServoFault fault;
    fault.servo_id = s.id;
    fault.servo = std::string(s.name);
    fault.joint = JointName(s.joint);
    absl::StatusOr<dynamixel::ServoReply> r = bus_.Read(s.id, ct::kTorqueEnable, kLength);
    if (!r.ok()) {
      fault.description = absl::StrCat("no reply: ", r.status().message());
      health.faults.push_back(fault);
      continue;
    }
    ++answered;
    const uint8_t status = r->data[kLength - 1];
    fault.torque_enabled = r->data[0] != 0;
    if (status == 0) {
      faults_.erase(s.id);
      continue;
    }
    faults_[s.id] = status;
    fault.hardware_error_status = status;
    fault.description = dynamixel::HardwareErrorName(status);
    health.faults.push_back(fault);
  }
  if (answered == 0) {
    return absl::UnavailableError(absl::StrCat("no servo answered on ", transport_->name(), ": ",
                                               health.faults[0].description));
  }
  health.connected = connected_ && faults_.empty();
  health.last_error = last_error_;
  return health;
}

absl::StatusOr<std::vector<int>> DynamixelArm::RebootServo(int servo_id) {
  std::vector<int> targets;
  if (servo_id == 0) {
    ASSIGN_OR_RETURN(const ArmHealth health, ReadHealth());
    for (const ServoFault& f : health.faults) {
      if (f.hardware_error_status != 0) targets.push_back(f.servo_id);
    }
  } else {
    if (servo_id < 0 || servo_id > 252 || dynamixel::FindServo(servo_id) == nullptr) {
      return absl::NotFoundError(
          absl::StrCat("servo_id: no servo with id ", servo_id, " in the wx250s map (1-9)"));
    }
    targets.push_back(servo_id);
  }
  std::vector<int> rebooted;
  for (int id : targets) {
    if (std::find(rebooted.begin(), rebooted.end(), id) != rebooted.end()) continue;
    RETURN_IF_ERROR(Reboot(static_cast<uint8_t>(id)));
    rebooted.push_back(id);
    for (const ServoSpec& s : dynamixel::Wx250sServos()) {
      if (s.secondary_id == id) rebooted.push_back(s.id);
    }
  }
  return rebooted;
}

absl::StatusOr<std::map<uint8_t, uint8_t>> DynamixelArm::ReadHardwareErrors() {
  std::map<uint8_t, uint8_t> errors;
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    absl::StatusOr<dynamixel::ServoReply> r = bus_.Read(s.id, ct::kHardwareErrorStatus, 1);
    if (!r.ok()) return Annotate(r.status(), absl::StrCat("reading ", ServoLabel(s.id)));
    errors[s.id] = r->data[0];
  }
  return errors;
}

absl::Status DynamixelArm::Reboot(uint8_t id) {
  if (dynamixel::FindServo(id) == nullptr) {
    return absl::NotFoundError(
        absl::StrCat("no servo with id ", static_cast<int>(id), " in the wx250s map"));
  }
  std::vector<uint8_t> targets = {id};
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    if (s.secondary_id == id) targets.push_back(s.id);
  }
  connected_ = false;
  for (uint8_t target : targets) {
    absl::StatusOr<dynamixel::ServoReply> r = bus_.Reboot(target);
    if (!r.ok()) return Annotate(r.status(), absl::StrCat("rebooting ", ServoLabel(target)));
    faults_.erase(target);
  }
  // Wait (bounded) until the rebooted servos answer again.
  const absl::Time deadline = absl::Now() + absl::Seconds(2);
  for (uint8_t target : targets) {
    while (true) {
      absl::StatusOr<dynamixel::PingReply> ping = bus_.Ping(target);
      if (ping.ok()) break;
      if (absl::Now() > deadline) {
        return Annotate(ping.status(), absl::StrCat(ServoLabel(target), " after reboot"));
      }
    }
  }
  return absl::OkStatus();
}

}  // namespace clasp::controller
