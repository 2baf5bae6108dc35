#include "services/controller/dynamixel/dynamixel_arm.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/status_macros.h"

namespace clasp::controller {
namespace {

using dynamixel::AppendLe16;
using dynamixel::AppendLe32;
using dynamixel::ReadLe16;
using dynamixel::ReadLe32;
using dynamixel::ServoLabel;
using dynamixel::ServoSpec;
namespace ct = dynamixel::ct;

// The goal block written every cycle: Goal PWM (100) .. Goal Position (116..119).
constexpr uint16_t kGoalBlockAddress = ct::kGoalPwm;
constexpr uint16_t kGoalBlockLength = ct::kGoalPosition + 4 - ct::kGoalPwm;  // 20
// The state block read every cycle: Present Current (126) .. Present Position (132..135).
constexpr uint16_t kStateBlockAddress = ct::kPresentCurrent;
constexpr uint16_t kStateBlockLength = ct::kPresentPosition + 4 - ct::kPresentCurrent;  // 10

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

}  // namespace

absl::StatusOr<std::unique_ptr<DynamixelArm>> DynamixelArm::Open(
    const DynamixelArmOptions& options) {
  ASSIGN_OR_RETURN(std::unique_ptr<dynamixel::SerialPort> port,
                   dynamixel::SerialPort::Open(options.device, options.baud));
  return std::make_unique<DynamixelArm>(std::move(port), options);
}

DynamixelArm::DynamixelArm(std::unique_ptr<dynamixel::Transport> transport,
                           const DynamixelArmOptions& options)
    : transport_(std::move(transport)), options_(options), bus_(transport_.get(), options.bus) {}

// Torque is left as it is: turning it off would drop a real arm that is not in its sleep pose.
DynamixelArm::~DynamixelArm() = default;

absl::Status DynamixelArm::Connect() {
  connected_ = false;
  // Every servo must answer with the expected model and no hardware error.
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    absl::StatusOr<dynamixel::PingReply> ping = bus_.Ping(s.id);
    if (!ping.ok()) {
      return Annotate(ping.status(), absl::StrCat(ServoLabel(s.id), " did not answer PING"));
    }
    if (ping->model_number != s.model_number) {
      return absl::FailedPreconditionError(absl::StrCat(ServoLabel(s.id), " has model number ",
                                                        ping->model_number, ", expected ",
                                                        s.model_number));
    }
    if (dynamixel::HasAlert(ping->error)) return HardwareErrorStatus(s.id);
  }

  // EEPROM settings need torque off; drive mode, operating mode, secondary ID are contiguous
  // (10, 11, 12), so one WRITE per servo, read back to verify.
  RETURN_IF_ERROR(WriteTorque(false));
  for (const ServoSpec& s : dynamixel::Wx250sServos()) {
    const std::vector<uint8_t> eeprom = {s.drive_mode, s.operating_mode, s.secondary_id};
    const std::string context = absl::StrCat("configuring ", ServoLabel(s.id));
    absl::StatusOr<dynamixel::ServoReply> w = bus_.Write(s.id, ct::kDriveMode, eeprom);
    if (!w.ok()) return Annotate(w.status(), context);
    absl::StatusOr<dynamixel::ServoReply> r = bus_.Read(s.id, ct::kDriveMode, 3);
    if (!r.ok()) return Annotate(r.status(), context);
    if (r->data != eeprom) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "%s: EEPROM read back drive/operating mode/secondary ID %d/%d/%d, wrote %d/%d/%d",
          context, r->data[0], r->data[1], r->data[2], eeprom[0], eeprom[1], eeprom[2]));
    }
  }

  // Goal := present before torque on, so nothing jumps.
  ASSIGN_OR_RETURN(std::vector<dynamixel::ServoReply> present,
                   bus_.SyncRead(ct::kPresentPosition, 4, dynamixel::kPrimaryIds));
  std::array<int32_t, robot::kNumArmJoints> ticks{};
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    ticks[j] = static_cast<int32_t>(ReadLe32(present[j].data, 0));
  }
  gripper_pwm_ = 0;
  gripper_mode_ = GripperCommand::Mode::kHold;
  RETURN_IF_ERROR(WriteGoalTicks(ticks, 0));

  // Torque on through the primaries; the shadows follow their Secondary ID. Verify all nine.
  RETURN_IF_ERROR(WriteTorque(true));
  const std::vector<uint8_t> all = AllIds();
  ASSIGN_OR_RETURN(std::vector<dynamixel::ServoReply> torque,
                   bus_.SyncRead(ct::kTorqueEnable, 1, all));
  for (const dynamixel::ServoReply& r : torque) {
    if (r.alert()) return Fail(HardwareErrorStatus(r.id));
    if (r.data[0] != 1) {
      return Fail(
          absl::FailedPreconditionError(absl::StrCat(ServoLabel(r.id), " did not turn torque on")));
    }
  }
  connected_ = true;
  torque_enabled_ = true;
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

absl::Status DynamixelArm::WriteGoalTicks(const std::array<int32_t, robot::kNumArmJoints>& ticks,
                                          int16_t gripper_pwm) {
  const uint32_t profile_ms = Ms(options_.profile_time);
  const uint32_t accel_ms = std::min(Ms(options_.profile_acceleration_time), profile_ms / 2);
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> data;
  data.reserve(dynamixel::kPrimaryIds.size());
  for (size_t i = 0; i < dynamixel::kPrimaryIds.size(); ++i) {
    const uint8_t id = dynamixel::kPrimaryIds[i];
    const bool gripper = id == dynamixel::kGripperId;
    std::vector<uint8_t> block;
    block.reserve(kGoalBlockLength);
    // Goal PWM: in position mode a PWM limit (full); for the gripper the drive command.
    AppendLe16(block, static_cast<uint16_t>(gripper ? gripper_pwm : dynamixel::kMaxPwm));
    AppendLe16(block, 0);  // Goal Current (unused in position / PWM mode; reserved on XL430)
    AppendLe32(block, 0);  // Goal Velocity (unused in position mode)
    AppendLe32(block, accel_ms);
    AppendLe32(block, profile_ms);
    AppendLe32(block, static_cast<uint32_t>(gripper ? dynamixel::kCenterTick : ticks[i]));
    data.push_back({id, std::move(block)});
  }
  return bus_.SyncWrite(kGoalBlockAddress, kGoalBlockLength, data);
}

absl::Status DynamixelArm::HardwareErrorStatus(uint8_t id) {
  absl::StatusOr<dynamixel::ServoReply> r = bus_.Read(id, ct::kHardwareErrorStatus, 1);
  if (!r.ok()) {
    return absl::FailedPreconditionError(
        absl::StrCat(ServoLabel(id),
                     " raised a hardware error alert; reading its Hardware "
                     "Error Status failed: ",
                     r.status().message()));
  }
  return absl::FailedPreconditionError(absl::StrFormat(
      "%s reports hardware error status 0x%02X (%s); torque is off, reboot the servo and "
      "Connect again",
      ServoLabel(id), r->data[0], dynamixel::HardwareErrorName(r->data[0])));
}

absl::Status DynamixelArm::Fail(absl::Status status) {
  // Best effort: the bus may be the thing that failed.
  WriteTorque(false).IgnoreError();
  connected_ = false;
  torque_enabled_ = false;
  return status;
}

absl::StatusOr<ArmState> DynamixelArm::ReadState() {
  if (!connected_) return absl::FailedPreconditionError("arm not connected (call Connect)");
  absl::StatusOr<std::vector<dynamixel::ServoReply>> replies =
      bus_.SyncRead(kStateBlockAddress, kStateBlockLength, dynamixel::kPrimaryIds);
  if (!replies.ok()) return Fail(Annotate(replies.status(), "reading arm state"));
  for (const dynamixel::ServoReply& r : *replies) {
    if (r.alert()) return Fail(HardwareErrorStatus(r.id));
  }
  ArmState state;
  for (size_t i = 0; i < replies->size(); ++i) {
    const dynamixel::ServoReply& r = (*replies)[i];
    const ServoSpec* spec = dynamixel::FindServo(r.id);
    const auto current = static_cast<int16_t>(ReadLe16(r.data, 0));
    const auto velocity = static_cast<int32_t>(ReadLe32(r.data, 2));
    const auto position = static_cast<int32_t>(ReadLe32(r.data, 6));
    if (spec->joint == dynamixel::kGripperJoint) {
      state.finger_position_m = dynamixel::GripperRadToFingerM(dynamixel::TickToRad(position));
      state.finger_velocity_m_s =
          dynamixel::GripperRadPerSecToFingerMPerSec(dynamixel::VelocityUnitsToRadPerSec(velocity));
    } else {
      state.position_rad[spec->joint] = dynamixel::TickToRad(position);
      state.velocity_rad_s[spec->joint] = dynamixel::VelocityUnitsToRadPerSec(velocity);
      // The shoulder's and elbow's shadows follow their primary and carry the same share.
      const double servo_n_m = dynamixel::EffortUnitsToNewtonMetres(spec->model_number, current);
      state.effort_n_m[spec->joint] = servo_n_m * dynamixel::ServosOnJoint(spec->joint);
      state.stalled[spec->joint] =
          std::abs(servo_n_m) >=
              options_.stall_torque_fraction * dynamixel::StallTorqueNm(spec->model_number) &&
          std::abs(state.velocity_rad_s[spec->joint]) < options_.stall_velocity_rad_s;
    }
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
  absl::Status s = WriteGoalTicks(ticks, gripper_pwm_);
  if (!s.ok()) return Fail(Annotate(s, "writing goal"));
  return absl::OkStatus();
}

absl::Status DynamixelArm::Halt() {
  ASSIGN_OR_RETURN(const ArmState state, ReadState());
  std::array<int32_t, robot::kNumArmJoints> ticks{};
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    ticks[j] = std::clamp(dynamixel::RadToTick(state.position_rad[j]), 0, dynamixel::kMaxTick);
  }
  absl::Status s = WriteGoalTicks(ticks, gripper_pwm_);
  if (!s.ok()) return Fail(Annotate(s, "halting"));
  return absl::OkStatus();
}

absl::Status DynamixelArm::Release() {
  connected_ = false;
  return WriteTorque(false);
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
  torque_enabled_ = false;
  for (uint8_t target : targets) {
    absl::StatusOr<dynamixel::ServoReply> r = bus_.Reboot(target);
    if (!r.ok()) return Annotate(r.status(), absl::StrCat("rebooting ", ServoLabel(target)));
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
