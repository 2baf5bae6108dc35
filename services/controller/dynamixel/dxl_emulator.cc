#include "services/controller/dynamixel/dxl_emulator.h"

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "services/controller/dynamixel/serial_port.h"

namespace clasp::dynamixel {
namespace {

using Field = ControlField;

constexpr uint8_t kErrResultFail = 1;
constexpr uint8_t kErrCrc = 3;
constexpr uint8_t kErrInstruction = 2;
constexpr uint8_t kErrDataRange = 4;
constexpr uint8_t kErrDataLength = 5;
constexpr uint8_t kErrDataLimit = 6;
constexpr uint8_t kErrAccess = 7;

// Ticks per second per Present Velocity unit (0.229 rpm).
constexpr double kTicksPerSecPerVelocityUnit = 0.229 / 60.0 * 4096.0;
// XL430-W250 no-load speed at 12 V, about 61 rpm (ROBOTIS spec), in rad/s.
constexpr double kGripperNoLoadRadPerSec = 61.0 * 2.0 * 3.14159265358979323846 / 60.0;
// A shadow whose goal differs from its primary's by more than this fights it: overload.
constexpr double kFightTicks = 100.0;

const Field* FieldAt(uint16_t address, uint16_t model) { return FindField(model, address); }

void Put(std::array<uint8_t, ct::kTableSize>& t, uint16_t address, int size, int64_t value) {
  for (int i = 0; i < size; ++i) {
    t[address + i] = static_cast<uint8_t>((static_cast<uint64_t>(value) >> (8 * i)) & 0xFF);
  }
}

uint32_t Get(const std::array<uint8_t, ct::kTableSize>& t, uint16_t address, int size) {
  uint32_t v = 0;
  for (int i = 0; i < size; ++i) v |= static_cast<uint32_t>(t[address + i]) << (8 * i);
  return v;
}

bool Reversed(const std::array<uint8_t, ct::kTableSize>& t) {
  return (t[ct::kDriveMode] & kDriveModeReverse) != 0;
}

// How the arm is built, independent of the servo map the client uses (so a wrong map is
// caught): servos 3, 5 and 7 are mounted mirrored (widowx250s.md: drive mode reverse), and
// 3 and 5 are bolted to 2 and 4.
bool MountedReversed(uint8_t primary_id) {
  return primary_id == 3 || primary_id == 5 || primary_id == 7;
}
uint8_t MechanicalPrimary(uint8_t id) { return id == 3 ? 2 : id == 5 ? 4 : 0; }

double JointTickToPhysical(double joint_tick, bool mounted_reversed) {
  return mounted_reversed ? 4096.0 - joint_tick : joint_tick;
}

}  // namespace

// In EmulatedServo, position_tick holds the PHYSICAL shaft position (drive mode normal);
// the control table shows it through the configured drive mode.
// Present Position = the shaft through the drive mode's direction + Homing Offset (address 20;
// e-Manual: "Present Position = Actual Position + Homing Offset").
namespace {
double HomingOffset(const EmulatedServo& s) {
  return static_cast<int32_t>(Get(s.table, ct::kHomingOffset, 4));
}
double LogicalFromPhysical(const EmulatedServo& s, double physical) {
  return (Reversed(s.table) ? 4096.0 - physical : physical) + HomingOffset(s);
}
double PhysicalFromLogical(const EmulatedServo& s, double logical) {
  const double raw = logical - HomingOffset(s);
  return Reversed(s.table) ? 4096.0 - raw : raw;
}
}  // namespace

Wx250sBusEmulator::Wx250sBusEmulator(const EmulatorOptions& options, absl::Time start)
    : options_(options), start_(start), last_advance_(start), rng_(options.seed) {
  for (const ServoSpec& spec : Wx250sServos()) {
    if (spec.id == options.missing_id) continue;
    EmulatedServo s;
    s.primary_id = spec.id;
    s.model_number = spec.model_number;
    if (spec.id == options.wrong_model_id) {
      s.model_number = spec.model_number == kModelXm430W350 ? kModelXl430W250 : kModelXm430W350;
    }
    for (const Field& f : ControlTable()) {
      if (f.xm430_only && s.model_number != kModelXm430W350) continue;
      Put(s.table, f.address, f.size,
          s.model_number == kModelXm430W350 ? f.xm430_default : f.xl430_default);
    }
    s.table[ct::kId] = spec.id;
    s.table[ct::kReturnDelayTime] = options.return_delay_units;
    // Power-up pose: joint angle → physical shaft position per the mounting.
    const double q = spec.joint == kGripperJoint ? 0.5 * (GripperClosedRad() + GripperOpenRad())
                                                 : options.initial_joint_rad[spec.joint];
    s.position_tick = JointTickToPhysical(kCenterTick + q * kTicksPerRad, MountedReversed(spec.id));
    servos_.push_back(s);
  }
  for (EmulatedServo& s : servos_) {
    Put(s.table, ct::kGoalPosition, 4, std::lround(LogicalFromPhysical(s, s.position_tick)));
    RefreshPresent(s);
  }
}

bool Wx250sBusEmulator::Silent(absl::Time now) const {
  if (options_.silent_after == absl::InfiniteDuration()) return false;
  const absl::Duration t = now - start_;
  // A cable pulled and (after silent_for) plugged back in: the servos neither hear nor answer.
  return t >= options_.silent_after && (options_.silent_for == absl::InfiniteDuration() ||
                                        t < options_.silent_after + options_.silent_for);
}

void Wx250sBusEmulator::RaiseHardwareError(int id, absl::Time now) {
  // The scheduled fault, rescheduled to now: Advance raises it as it does at hardware_error_after.
  options_.hardware_error_id = id;
  options_.hardware_error_after = now - start_;
  for (EmulatedServo& s : servos_) {
    if (s.primary_id == id) s.hardware_error_raised = false;
  }
  Advance(now);
}

void Wx250sBusEmulator::SilenceFrom(absl::Time now, absl::Duration silent_for) {
  options_.silent_after = now - start_;
  options_.silent_for = silent_for;
}

const EmulatedServo* Wx250sBusEmulator::servo(uint8_t id) const {
  for (const EmulatedServo& s : servos_) {
    if (s.id() == id) return &s;
  }
  return nullptr;
}

EmulatedServo* Wx250sBusEmulator::MutableServo(uint8_t id) {
  return const_cast<EmulatedServo*>(static_cast<const Wx250sBusEmulator*>(this)->servo(id));
}

std::array<double, 6> Wx250sBusEmulator::JointAnglesRad() const {
  std::array<double, 6> q{};
  for (const EmulatedServo& s : servos_) {
    const ServoSpec* spec = FindServo(s.primary_id);
    if (spec == nullptr || !spec->primary() || spec->joint == kGripperJoint) continue;
    const double joint_tick = JointTickToPhysical(s.position_tick, MountedReversed(s.primary_id));
    q[spec->joint] = (joint_tick - kCenterTick) / kTicksPerRad;
  }
  return q;
}

int Wx250sBusEmulator::GripperPwm() const {
  const EmulatedServo* g = servo(kGripperId);
  if (g == nullptr || g->table[ct::kTorqueEnable] == 0) return 0;
  return static_cast<int16_t>(Get(g->table, ct::kGoalPwm, 2));
}

void Wx250sBusEmulator::SetJointAnglesRad(const std::array<double, 6>& q_rad) {
  for (EmulatedServo& s : servos_) {
    const ServoSpec* spec = FindServo(s.primary_id);
    if (spec == nullptr || spec->joint == kGripperJoint || MechanicalPrimary(s.primary_id) != 0) {
      continue;
    }
    s.position_tick = JointTickToPhysical(kCenterTick + q_rad[spec->joint] * kTicksPerRad,
                                          MountedReversed(s.primary_id));
    if (s.table[ct::kTorqueEnable] == 0) {
      Put(s.table, ct::kGoalPosition, 4, std::lround(LogicalFromPhysical(s, s.position_tick)));
    }
  }
  Advance(last_advance_);  // the shadows follow their primaries
}

uint32_t Wx250sBusEmulator::ReadField(uint8_t id, uint16_t address, int size) const {
  const EmulatedServo* s = servo(id);
  if (s == nullptr || address + size > ct::kTableSize) return 0;
  return Get(s->table, address, size);
}

void Wx250sBusEmulator::RefreshPresent(EmulatedServo& s) {
  const double logical = LogicalFromPhysical(s, s.position_tick);
  const double velocity = Reversed(s.table) ? -s.velocity_tick_s : s.velocity_tick_s;
  Put(s.table, ct::kPresentPosition, 4, std::lround(logical));
  Put(s.table, ct::kPresentVelocity, 4, std::lround(velocity / kTicksPerSecPerVelocityUnit));
  const bool torque = s.table[ct::kTorqueEnable] != 0;
  const double error = static_cast<int32_t>(Get(s.table, ct::kGoalPosition, 4)) - logical;
  const bool pwm_mode = s.table[ct::kOperatingMode] == kOperatingModePwm;
  // Emulated effort: proportional to the position error (PWM mode: to the PWM command).
  const double pwm = static_cast<int16_t>(Get(s.table, ct::kGoalPwm, 2));
  // Saturates at the stall current (XM430-W350: 2.3 A = 855 counts of 2.69 mA; the XL430's
  // Present Load at 100 % = 1000), so a blocked servo reads its stall torque.
  const double saturation = s.model_number == kModelXm430W350 ? 855.0 : 1000.0;
  const double effort = !torque    ? 0.0
                        : pwm_mode ? pwm * 0.5
                                   : std::clamp(error * 2.0, -saturation, saturation);
  Put(s.table, ct::kPresentCurrent, 2, std::lround(effort));
  Put(s.table, ct::kPresentPwm, 2, std::lround(torque ? (pwm_mode ? pwm : effort) : 0.0));
  const double threshold = Get(s.table, 24, 4);
  Put(s.table, ct::kMoving, 1, torque && std::abs(velocity) > threshold ? 1 : 0);
  Put(s.table, 120, 2, absl::ToInt64Milliseconds(last_advance_ - start_) % 32768);
}

void Wx250sBusEmulator::Advance(absl::Time now) {
  const double dt = std::max(0.0, absl::ToDoubleSeconds(now - last_advance_));
  last_advance_ = std::max(now, last_advance_);
  const double tau = std::max(1e-6, absl::ToDoubleSeconds(options_.time_constant));

  for (EmulatedServo& s : servos_) {
    // Scheduled hardware error: overload, torque off, until rebooted (once per run).
    if (options_.hardware_error_id == s.primary_id && !s.hardware_error_raised &&
        now - start_ >= options_.hardware_error_after) {
      s.hardware_error_raised = true;
      s.table[ct::kHardwareErrorStatus] = kHwErrorOverload;
      s.table[ct::kTorqueEnable] = 0;
    }
    const bool torque = s.table[ct::kTorqueEnable] != 0;
    const uint8_t mode = s.table[ct::kOperatingMode];
    s.velocity_tick_s = 0.0;
    if (!torque || dt <= 0.0) continue;
    if (mode == kOperatingModePosition || mode == kOperatingModeExtendedPosition ||
        mode == kOperatingModeCurrentPosition) {
      // First-order response toward the goal, in physical ticks.
      const double goal_logical = static_cast<int32_t>(Get(s.table, ct::kGoalPosition, 4));
      const double goal = PhysicalFromLogical(s, goal_logical);
      // A blocked joint (options.blocked_joint) does not move: it pushes against the obstacle.
      const ServoSpec* spec = FindServo(s.primary_id);
      if (spec != nullptr && spec->joint == options_.blocked_joint &&
          now - start_ >= options_.blocked_after) {
        continue;
      }
      const double next = goal + (s.position_tick - goal) * std::exp(-dt / tau);
      s.velocity_tick_s = (goal - next) / tau;
      s.position_tick = next;
    } else if (mode == kOperatingModePwm) {
      // PWM drive within the gripper travel.
      const double pwm = static_cast<int16_t>(Get(s.table, ct::kGoalPwm, 2));
      double w = pwm / kMaxPwm * kGripperNoLoadRadPerSec * kTicksPerRad;
      if (Reversed(s.table)) w = -w;
      // An object between the fingers stops them at its half width.
      const double closed_rad =
          options_.gripper_object_width_m > 0.0
              ? GripperFingerMToRad(std::max(kFingerMinM, 0.5 * options_.gripper_object_width_m))
              : GripperClosedRad();
      const double lo = kCenterTick + closed_rad * kTicksPerRad;
      const double hi = kCenterTick + GripperOpenRad() * kTicksPerRad;
      const double next = std::clamp(s.position_tick + w * dt, lo, hi);
      s.velocity_tick_s = (next - s.position_tick) / dt;
      s.position_tick = next;
    }
  }

  // Shadows are bolted to their primary: the primary's joint angle drives their shaft. A
  // shadow with torque on whose goal disagrees with its primary's fights it and overloads.
  for (EmulatedServo& shadow : servos_) {
    const uint8_t primary_id = MechanicalPrimary(shadow.primary_id);
    if (primary_id == 0) continue;
    EmulatedServo* primary = nullptr;
    for (EmulatedServo& p : servos_) {
      if (p.primary_id == primary_id) primary = &p;
    }
    if (primary == nullptr) continue;
    const double joint_tick =
        JointTickToPhysical(primary->position_tick, MountedReversed(primary->primary_id));
    shadow.position_tick = JointTickToPhysical(joint_tick, MountedReversed(shadow.primary_id)) +
                           options_.shadow_mount_offset_ticks;
    shadow.velocity_tick_s = -primary->velocity_tick_s;
    if (shadow.table[ct::kTorqueEnable] && primary->table[ct::kTorqueEnable]) {
      const auto joint_goal = [this](const EmulatedServo& s) {
        const double logical = static_cast<int32_t>(Get(s.table, ct::kGoalPosition, 4));
        const double mount = MechanicalPrimary(s.primary_id) != 0
                                 ? static_cast<double>(options_.shadow_mount_offset_ticks)
                                 : 0.0;
        return JointTickToPhysical(PhysicalFromLogical(s, logical) - mount,
                                   MountedReversed(s.primary_id));
      };
      if (std::abs(joint_goal(shadow) - joint_goal(*primary)) > kFightTicks) {
        shadow.table[ct::kHardwareErrorStatus] |= kHwErrorOverload;
        shadow.table[ct::kTorqueEnable] = 0;
      }
    }
  }
  for (EmulatedServo& s : servos_) RefreshPresent(s);
}

uint8_t Wx250sBusEmulator::ErrorByte(const EmulatedServo& s, uint8_t number) const {
  return static_cast<uint8_t>(number | (s.table[ct::kHardwareErrorStatus] ? kAlertBit : 0));
}

bool Wx250sBusEmulator::Answers(const EmulatedServo& s, uint8_t instruction) const {
  const uint8_t level = s.table[ct::kStatusReturnLevel];
  if (instruction == static_cast<uint8_t>(Instruction::kPing)) return true;
  const bool read = instruction == static_cast<uint8_t>(Instruction::kRead) ||
                    instruction == static_cast<uint8_t>(Instruction::kSyncRead) ||
                    instruction == static_cast<uint8_t>(Instruction::kBulkRead);
  return level >= 2 || (level == 1 && read);
}

void Wx250sBusEmulator::Reply(std::vector<uint8_t>& out, const EmulatedServo& s, uint8_t error,
                              std::span<const uint8_t> data) {
  absl::StatusOr<std::vector<uint8_t>> bytes = EncodeStatus(s.id(), error, data);
  if (!bytes.ok()) return;
  // Each servo waits its Return Delay Time after the bus goes quiet (after the instruction,
  // or after the previous servo's reply in a SYNC_READ), dropped reply or not.
  last_reply_delay_ += ReturnDelay(s);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  if (options_.drop_fraction > 0.0 && u(rng_) < options_.drop_fraction) {
    ++stats_.dropped;
    return;
  }
  if (options_.corrupt_fraction > 0.0 && u(rng_) < options_.corrupt_fraction) {
    ++stats_.corrupted;
    bytes->back() ^= 0x5A;
  }
  ++stats_.replies;
  out.insert(out.end(), bytes->begin(), bytes->end());
}

uint8_t Wx250sBusEmulator::ApplyWrite(EmulatedServo& s, uint16_t address,
                                      std::span<const uint8_t> data, bool via_secondary) {
  if (data.empty()) return kErrDataLength;
  if (address + data.size() > ct::kTableSize) return kErrAccess;
  // Through the Secondary ID only RAM is written.
  if (via_secondary && address < ct::kEepromEnd) return 0;
  const bool torque = s.table[ct::kTorqueEnable] != 0;
  std::array<uint8_t, ct::kTableSize> next = s.table;
  for (size_t i = 0; i < data.size(); ++i) {
    const uint16_t a = static_cast<uint16_t>(address + i);
    const Field* f = FieldAt(a, s.model_number);
    // An address this model does not define (a reserved byte, or the XM430-only Goal Current
    // 102-103 / Current Limit 38-39 on an XL430): Access error, nothing written.
    if (f == nullptr) return kErrAccess;
    // A write must cover whole fields: starting or ending inside a multi-byte field is a Data
    // Length error (e-Manual, Protocol 2.0 status error 5).
    if ((i == 0 && a != f->address) || (i + 1 == data.size() && a + 1 != f->address + f->size)) {
      return kErrDataLength;
    }
    if (!f->writable) return kErrAccess;
    if (a < ct::kEepromEnd && torque) return kErrAccess;  // EEPROM is locked while torque is on
    next[a] = data[i];
  }
  // Value checks on the fields touched.
  const auto touched = [&](uint16_t field, int size) {
    return address < field + size && address + data.size() > field;
  };
  const uint8_t mode = next[ct::kOperatingMode];
  if (touched(ct::kOperatingMode, 1)) {
    const bool ok =
        s.model_number == kModelXm430W350
            ? (mode == 0 || mode == 1 || mode == 3 || mode == 4 || mode == 5 || mode == 16)
            : (mode == 1 || mode == 3 || mode == 4 || mode == 16);
    if (!ok) return kErrDataRange;
  }
  if (touched(ct::kTorqueEnable, 1) && next[ct::kTorqueEnable] > 1) return kErrDataRange;
  if (touched(ct::kStatusReturnLevel, 1) && next[ct::kStatusReturnLevel] > 2) return kErrDataRange;
  if (touched(ct::kSecondaryId, 1) && next[ct::kSecondaryId] > kMaxDeviceId &&
      next[ct::kSecondaryId] != kNoSecondaryId) {
    return kErrDataRange;
  }
  if (touched(ct::kId, 1) && next[ct::kId] > kMaxDeviceId) return kErrDataRange;
  if (touched(ct::kGoalPosition, 4) && mode == kOperatingModePosition) {
    const auto goal = static_cast<int32_t>(Get(next, ct::kGoalPosition, 4));
    if (goal < static_cast<int32_t>(Get(next, ct::kMinPositionLimit, 4)) ||
        goal > static_cast<int32_t>(Get(next, ct::kMaxPositionLimit, 4))) {
      return kErrDataLimit;
    }
  }
  if (touched(ct::kGoalPwm, 2)) {
    const int pwm = static_cast<int16_t>(Get(next, ct::kGoalPwm, 2));
    if (std::abs(pwm) > static_cast<int>(Get(next, ct::kPwmLimit, 2))) return kErrDataLimit;
  }
  // A servo with a hardware error keeps its torque off until rebooted.
  if (s.table[ct::kHardwareErrorStatus] != 0) next[ct::kTorqueEnable] = 0;
  s.table = next;
  RefreshPresent(s);
  return 0;
}

void Wx250sBusEmulator::Reboot(EmulatedServo& s) {
  // RAM back to power-up values, EEPROM kept; the goal starts at the present position.
  for (const Field& f : ControlTable()) {
    if (f.address < ct::kEepromEnd) continue;
    if (f.xm430_only && s.model_number != kModelXm430W350) continue;
    Put(s.table, f.address, f.size,
        s.model_number == kModelXm430W350 ? f.xm430_default : f.xl430_default);
  }
  s.velocity_tick_s = 0.0;
  Put(s.table, ct::kGoalPosition, 4, std::lround(LogicalFromPhysical(s, s.position_tick)));
  RefreshPresent(s);
}

std::vector<uint8_t> Wx250sBusEmulator::HandleCorrupt(uint8_t id, absl::Time now) {
  std::vector<uint8_t> out;
  last_reply_delay_ = absl::ZeroDuration();
  Advance(now);
  if (Silent(now) || id == kBroadcastId) return out;
  EmulatedServo* s = MutableServo(id);
  // The addressed servo answers a packet whose CRC fails with a CRC error status (error 3).
  if (s == nullptr || s->table[ct::kStatusReturnLevel] == 0) return out;
  Reply(out, *s, ErrorByte(*s, kErrCrc), {});
  return out;
}

absl::Duration Wx250sBusEmulator::ReturnDelay(const EmulatedServo& s) const {
  return absl::Microseconds(kReturnDelayMicrosPerUnit * s.table[ct::kReturnDelayTime]);
}

std::vector<uint8_t> Wx250sBusEmulator::Handle(const RawPacket& packet, absl::Time now) {
  std::vector<uint8_t> out;
  last_reply_delay_ = absl::ZeroDuration();
  Advance(now);
  ++stats_.packets;
  if (Silent(now)) return out;
  const uint8_t inst = packet.instruction;
  const std::span<const uint8_t> params(packet.params);

  switch (static_cast<Instruction>(inst)) {
    case Instruction::kSyncRead: {
      if (packet.id != kBroadcastId || params.size() < 4) return out;
      const uint16_t address = ReadLe16(params, 0);
      const uint16_t length = ReadLe16(params, 2);
      for (size_t i = 4; i < params.size(); ++i) {
        EmulatedServo* s = MutableServo(params[i]);
        if (s == nullptr || now < s->restarting_until || !Answers(*s, inst)) continue;
        if (address + length > ct::kTableSize || length == 0) {
          Reply(out, *s, ErrorByte(*s, kErrDataRange), {});
          continue;
        }
        Reply(out, *s, ErrorByte(*s, 0),
              std::span<const uint8_t>(s->table).subspan(address, length));
      }
      return out;
    }
    case Instruction::kSyncWrite: {
      if (packet.id != kBroadcastId || params.size() < 4) return out;
      const uint16_t address = ReadLe16(params, 0);
      const uint16_t length = ReadLe16(params, 2);
      if (length == 0 || (params.size() - 4) % (length + 1) != 0) return out;
      for (EmulatedServo& s : servos_) {
        if (now < s.restarting_until) continue;  // still restarting after a REBOOT
        // Its own block, else the block for its Secondary ID (RAM only).
        const uint8_t secondary = s.table[ct::kSecondaryId];
        std::span<const uint8_t> own, shadowed;
        for (size_t i = 4; i + length < params.size() + 1; i += length + 1) {
          if (params[i] == s.id()) own = params.subspan(i + 1, length);
          if (secondary != kNoSecondaryId && params[i] == secondary) {
            shadowed = params.subspan(i + 1, length);
          }
        }
        if (!own.empty()) {
          ApplyWrite(s, address, own, false);
        } else if (!shadowed.empty()) {
          ApplyWrite(s, address, shadowed, true);
        }
      }
      Advance(now);
      return out;
    }
    default:
      break;
  }

  // Single-ID and broadcast instructions.
  for (EmulatedServo& s : servos_) {
    if (now < s.restarting_until) continue;  // a restarting servo hears nothing
    const bool own = packet.id == s.id();
    const bool broadcast = packet.id == kBroadcastId;
    const bool secondary =
        s.table[ct::kSecondaryId] != kNoSecondaryId && packet.id == s.table[ct::kSecondaryId];
    if (!own && !broadcast && !secondary) continue;
    // Status only to a packet for its own ID (PING is answered on broadcast too).
    const bool answer = Answers(s, inst) && (own || (broadcast && inst == 0x01));
    switch (static_cast<Instruction>(inst)) {
      case Instruction::kPing: {
        if (!answer) break;
        std::vector<uint8_t> data;
        AppendLe16(data, s.model_number);
        data.push_back(s.table[ct::kFirmwareVersion]);
        Reply(out, s, ErrorByte(s, 0), data);
        break;
      }
      case Instruction::kRead: {
        if (!own) break;
        if (params.size() != 4) {
          if (answer) Reply(out, s, ErrorByte(s, kErrDataLength), {});
          break;
        }
        const uint16_t address = ReadLe16(params, 0);
        const uint16_t length = ReadLe16(params, 2);
        if (length == 0 || address + length > ct::kTableSize) {
          if (answer) Reply(out, s, ErrorByte(s, kErrDataRange), {});
          break;
        }
        if (answer) {
          Reply(out, s, ErrorByte(s, 0),
                std::span<const uint8_t>(s.table).subspan(address, length));
        }
        break;
      }
      case Instruction::kWrite: {
        if (params.size() < 3) {
          if (answer) Reply(out, s, ErrorByte(s, kErrDataLength), {});
          break;
        }
        const uint8_t err =
            ApplyWrite(s, ReadLe16(params, 0), params.subspan(2), !own && secondary);
        if (answer) Reply(out, s, ErrorByte(s, err), {});
        break;
      }
      case Instruction::kReboot: {
        if (!own && !broadcast) break;
        // The status goes out before the restart; the restart clears the hardware error.
        if (answer) Reply(out, s, ErrorByte(s, 0), {});
        s.table[ct::kHardwareErrorStatus] = 0;
        Reboot(s);
        s.restarting_until = now + options_.reboot_time;
        break;
      }
      default:
        if (answer) Reply(out, s, ErrorByte(s, own ? kErrInstruction : kErrResultFail), {});
        break;
    }
  }
  Advance(now);
  return out;
}

// ---------------------------------------------------------------------------------------

EmulatorServer::EmulatorServer(int fd, int slave_fd, std::string path,
                               const EmulatorOptions& options)
    : fd_(fd),
      slave_fd_(slave_fd),
      device_path_(std::move(path)),
      options_(options),
      emulator_(options) {}

absl::StatusOr<std::unique_ptr<EmulatorServer>> EmulatorServer::CreatePty(
    const EmulatorOptions& options) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0) {
    return absl::UnavailableError(absl::StrCat("posix_openpt failed: ", std::strerror(errno)));
  }
  char name[128];
  if (::grantpt(master) != 0 || ::unlockpt(master) != 0 ||
      ::ptsname_r(master, name, sizeof(name)) != 0) {
    const std::string err = std::strerror(errno);
    ::close(master);
    return absl::UnavailableError(absl::StrCat("cannot set up pty: ", err));
  }
  ::fcntl(master, F_SETFL, ::fcntl(master, F_GETFL) | O_NONBLOCK);
  ::fcntl(master, F_SETFD, FD_CLOEXEC);
  // Raw mode on the pty's line discipline before any client opens it (no echo, no CR/LF
  // mapping); the slave is kept open so the master never reads EIO between clients.
  const int slave = ::open(name, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (slave < 0) {
    const std::string err = std::strerror(errno);
    ::close(master);
    return absl::UnavailableError(absl::StrCat("cannot open pty slave ", name, ": ", err));
  }
  if (absl::Status s = ConfigureRawTerminal(slave, 1'000'000, name); !s.ok()) {
    ::close(slave);
    ::close(master);
    return s;
  }
  return std::unique_ptr<EmulatorServer>(new EmulatorServer(master, slave, name, options));
}

absl::StatusOr<std::unique_ptr<EmulatorServer>> EmulatorServer::OpenDevice(
    const std::string& path, int baud, const EmulatorOptions& options) {
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    const std::string what = absl::StrCat("cannot open ", path, ": ", std::strerror(err));
    if (err == ENOENT || err == ENODEV || err == ENXIO) return absl::NotFoundError(what);
    return absl::UnavailableError(what);
  }
  if (absl::Status s = ConfigureRawTerminal(fd, baud, path); !s.ok()) {
    ::close(fd);
    return s;
  }
  return std::unique_ptr<EmulatorServer>(new EmulatorServer(fd, -1, path, options));
}

EmulatorServer::~EmulatorServer() {
  Stop();
  if (slave_fd_ >= 0) ::close(slave_fd_);
  if (fd_ >= 0) ::close(fd_);
}

void EmulatorServer::Start() {
  if (thread_.joinable()) return;
  stop_ = false;
  thread_ = std::thread([this] { Serve(stop_).IgnoreError(); });
}

void EmulatorServer::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

absl::Status EmulatorServer::Serve(const std::atomic<bool>& stop) {
  PacketParser parser;
  std::array<uint8_t, 1024> buffer;
  while (!stop) {
    absl::StatusOr<size_t> n = ReadSomeFd(fd_, buffer, absl::Milliseconds(10), device_path_);
    if (!n.ok()) {
      // A pty master reports EIO/hang-up while no client holds the slave: wait and retry.
      if (slave_fd_ >= 0) {
        absl::SleepFor(absl::Milliseconds(10));
        continue;
      }
      return n.status();
    }
    if (*n == 0) continue;
    parser.Feed(std::span<const uint8_t>(buffer.data(), *n));
    while (auto next = parser.Next()) {
      std::vector<uint8_t> reply;
      absl::Duration delay;
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (!next->ok()) {
          // A packet whose CRC fails: the servo it names answers with a CRC error status.
          reply = parser.last_corrupt_id().has_value()
                      ? emulator_.HandleCorrupt(*parser.last_corrupt_id(), absl::Now())
                      : std::vector<uint8_t>{};
        } else {
          reply = emulator_.Handle(**next, absl::Now());
        }
        delay = emulator_.last_reply_delay();
      }
      if (reply.empty()) continue;
      // Return Delay Time of the answering servos, the adapter's latency (its latency timer
      // holds received bytes before passing them to the host) and, optionally, the replies'
      // time on the wire.
      delay += options_.reply_delay + options_.adapter_latency;
      if (options_.wire_baud > 0) delay += TransmitTime(reply.size(), options_.wire_baud);
      if (delay > absl::ZeroDuration()) absl::SleepFor(delay);
      WriteAllFd(fd_, reply, absl::Milliseconds(100), device_path_).IgnoreError();
    }
  }
  return absl::OkStatus();
}

}  // namespace clasp::dynamixel
