#pragma once
// The WidowX 250S servo map: which Dynamixel drives which joint, with the EEPROM settings the
// arm needs, the X-series control table addresses, and the tick/radian conversions.
// Sources: Interbotix wx250s.yaml motor config and ROBOTIS X-series control tables
// (shared/reference/widowx250s.md).

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include "services/common/robot/wx250s.h"

namespace clasp::dynamixel {

// X-series control table (address in bytes; size in the comment).
namespace ct {
inline constexpr uint16_t kModelNumber = 0;            // 2, R
inline constexpr uint16_t kFirmwareVersion = 6;        // 1, R
inline constexpr uint16_t kId = 7;                     // 1
inline constexpr uint16_t kBaudRate = 8;               // 1
inline constexpr uint16_t kReturnDelayTime = 9;        // 1, 2 µs units
inline constexpr uint16_t kDriveMode = 10;             // 1
inline constexpr uint16_t kOperatingMode = 11;         // 1
inline constexpr uint16_t kSecondaryId = 12;           // 1, 255 = none
inline constexpr uint16_t kHomingOffset = 20;          // 4
inline constexpr uint16_t kPwmLimit = 36;              // 2
inline constexpr uint16_t kCurrentLimit = 38;          // 2, XM430 only
inline constexpr uint16_t kVelocityLimit = 44;         // 4, 0.229 rpm units
inline constexpr uint16_t kMaxPositionLimit = 48;      // 4
inline constexpr uint16_t kMinPositionLimit = 52;      // 4
inline constexpr uint16_t kEepromEnd = 64;             // EEPROM is [0, 64)
inline constexpr uint16_t kTorqueEnable = 64;          // 1
inline constexpr uint16_t kLed = 65;                   // 1
inline constexpr uint16_t kStatusReturnLevel = 68;     // 1
inline constexpr uint16_t kHardwareErrorStatus = 70;   // 1, R
inline constexpr uint16_t kGoalPwm = 100;              // 2, signed
inline constexpr uint16_t kGoalCurrent = 102;          // 2, XM430 only
inline constexpr uint16_t kGoalVelocity = 104;         // 4
inline constexpr uint16_t kProfileAcceleration = 108;  // 4 (time-based: ms)
inline constexpr uint16_t kProfileVelocity = 112;      // 4 (time-based: ms)
inline constexpr uint16_t kGoalPosition = 116;         // 4
inline constexpr uint16_t kRealtimeTick = 120;         // 2, R
inline constexpr uint16_t kMoving = 122;               // 1, R
inline constexpr uint16_t kMovingStatus = 123;         // 1, R
inline constexpr uint16_t kPresentPwm = 124;           // 2, R
inline constexpr uint16_t kPresentCurrent = 126;       // 2, R (XL430: Present Load)
inline constexpr uint16_t kPresentVelocity = 128;      // 4, R
inline constexpr uint16_t kPresentPosition = 132;      // 4, R
inline constexpr uint16_t kPresentInputVoltage = 144;  // 2, R
inline constexpr uint16_t kPresentTemperature = 146;   // 1, R
inline constexpr uint16_t kTableSize = 147;            // modelled part (no indirect area)
}  // namespace ct

// Model numbers (ROBOTIS e-manual).
inline constexpr uint16_t kModelXm430W350 = 1020;
inline constexpr uint16_t kModelXl430W250 = 1060;

// One field of a model's control table (ROBOTIS e-Manual, XM430-W350 and XL430-W250 control
// tables; the indirect-address area 168+ is not used and not listed). The XL430-W250 has no
// current sensor: it lacks Current Limit (38) and Goal Current (102..103), and reads Present
// Load at 126 where the XM430 reads Present Current. Addresses not listed (14-19, 28-30,
// 40-43, 56-62, 66-67, 71-75, 86-87, 92-97, 99, 148+) are reserved on both.
struct ControlField {
  uint16_t address;
  uint8_t size;
  bool writable;
  bool xm430_only;
  int32_t xm430_default;  // power-up value (the ID field is set per servo)
  int32_t xl430_default;
  std::string_view name;
};
std::span<const ControlField> ControlTable();
// The field of `model` that contains byte `address`; nullptr if the model does not define it.
const ControlField* FindField(uint16_t model_number, uint16_t address);
// True when every byte of [address, address + length) belongs to a field `model` defines.
bool ModelDefines(uint16_t model_number, uint16_t address, uint16_t length);

// Operating Mode values (address 11).
inline constexpr uint8_t kOperatingModeCurrent = 0;
inline constexpr uint8_t kOperatingModeVelocity = 1;
inline constexpr uint8_t kOperatingModePosition = 3;
inline constexpr uint8_t kOperatingModeExtendedPosition = 4;
inline constexpr uint8_t kOperatingModeCurrentPosition = 5;
inline constexpr uint8_t kOperatingModePwm = 16;

// Drive Mode bits (address 10): bit 0 reverse direction, bit 2 time-based profile
// (Profile Velocity/Acceleration then mean total time / acceleration time in ms).
inline constexpr uint8_t kDriveModeReverse = 0x01;
inline constexpr uint8_t kDriveModeTimeBasedProfile = 0x04;

// Hardware Error Status bits (address 70).
inline constexpr uint8_t kHwErrorInputVoltage = 0x01;
inline constexpr uint8_t kHwErrorOverheating = 0x04;
inline constexpr uint8_t kHwErrorMotorEncoder = 0x08;
inline constexpr uint8_t kHwErrorElectricalShock = 0x10;
inline constexpr uint8_t kHwErrorOverload = 0x20;

// "overload|overheating" for a Hardware Error Status byte; "none" for 0.
std::string HardwareErrorName(uint8_t status);

inline constexpr uint8_t kNoSecondaryId = 255;
// Joint index of the gripper in ServoSpec::joint (not a robot::JointIndex).
inline constexpr int kGripperJoint = -1;

// One servo of the arm with the EEPROM settings Connect writes and verifies (Interbotix
// wx250s.yaml motor config, shared/reference/widowx250s.md).
struct ServoSpec {
  uint8_t id;
  std::string_view name;  // Interbotix motor name
  uint16_t model_number;
  uint8_t operating_mode;
  uint8_t drive_mode;    // bits as above
  uint8_t secondary_id;  // kNoSecondaryId unless it shadows another servo
  int joint;             // robot::JointIndex, or kGripperJoint
  // Min / Max Position Limit (52 / 48), ticks: the URDF joint limits rounded INWARD (min up,
  // max down), so a goal the servo accepts is always inside the URDF range: the elbow's
  // +92° is tick 2048 + 92/180·2048 = 3094.76, written 3094 (rounding to nearest gives 3095 =
  // 92.04°, outside the URDF). Interbotix' wx250s.yaml has 3094.
  int32_t min_position_tick;
  int32_t max_position_tick;
  bool primary() const { return secondary_id == kNoSecondaryId; }
};

// EEPROM values every servo gets (Interbotix wx250s.yaml): Return Delay Time 0 (address 9;
// factory 250 = 500 µs, which would add half a millisecond per reply) and Velocity Limit 131
// (address 44, 131 × 0.229 rpm ≈ π rad/s).
inline constexpr uint8_t kReturnDelayTimeValue = 0;
inline constexpr int32_t kVelocityLimitValue = 131;
// Return Delay Time unit: 2 µs per count (e-Manual, address 9).
inline constexpr int kReturnDelayMicrosPerUnit = 2;

// All nine servos in ID order (1-9): waist, shoulder, shoulder_shadow, elbow,
// elbow_shadow, forearm_roll, wrist_angle, wrist_rotate, gripper.
std::span<const ServoSpec> Wx250sServos();
// The servo with `id`; nullptr if none.
const ServoSpec* FindServo(uint8_t id);
// "servo 4 (elbow)"; "servo 42" for an unknown ID.
std::string ServoLabel(uint8_t id);

// The seven primary servos, one per joint plus the gripper, in this order: the arm joints
// in robot::JointIndex order, then the gripper. Shadows (3, 5) follow 2 and 4 through their
// Secondary ID and are never addressed in the control cycle.
inline constexpr std::array<uint8_t, 7> kPrimaryIds = {1, 2, 4, 6, 7, 8, 9};
inline constexpr std::array<uint8_t, robot::kNumArmJoints> kJointServoIds = {1, 2, 4, 6, 7, 8};
inline constexpr uint8_t kGripperId = 9;

// Position conversion: 4096 ticks per turn, tick 2048 = 0 rad: tick = 2048 + q·2048/π.
inline constexpr double kTicksPerRad = 2048.0 / 3.14159265358979323846;
inline constexpr int32_t kCenterTick = 2048;
inline constexpr int32_t kMaxTick = 4095;
// Nearest tick for `q_rad` (not clamped).
int32_t RadToTick(double q_rad);
double TickToRad(int32_t tick);

// Velocity unit 0.229 rev/min per count.
inline constexpr double kRadPerSecPerVelocityUnit = 0.229 * 2.0 * 3.14159265358979323846 / 60.0;
double VelocityUnitsToRadPerSec(int32_t units);
// XM430 Present Current unit: 2.69 mA per count (ROBOTIS e-Manual, XM430-W350 control table,
// address 126).
inline constexpr double kAmpsPerCurrentUnit = 2.69e-3;
// XM430-W350 at 12 V: stall torque 4.1 N·m at stall current 2.3 A (ROBOTIS e-Manual,
// XM430-W350 specifications), so 4.1 / 2.3 = 1.783 N·m per A. Taken as linear through zero:
// the no-load current (0.13 A) makes small torques read about 0.2 N·m high.
inline constexpr double kXm430StallTorqueNm = 4.1;
inline constexpr double kXm430StallCurrentA = 2.3;
inline constexpr double kXm430NmPerAmp = kXm430StallTorqueNm / kXm430StallCurrentA;
// XL430-W250 has no current sensor: Present Load (address 126) is in 0.1 % of its maximum
// output. Its stall torque at 12 V is 1.5 N·m (ROBOTIS e-Manual, XL430-W250 specifications),
// so the load torque is taken as units · 0.001 · 1.5 N·m.
inline constexpr double kXl430StallTorqueNm = 1.5;
// Present Current (XM430) or Present Load (XL430) counts as the servo's output torque, N·m
// (signed as the servo reports it). Unknown models are read as XM430.
double EffortUnitsToNewtonMetres(uint16_t model_number, int16_t units);
// The servo's stall torque at 12 V, N·m (XM430-W350 4.1, XL430-W250 1.5).
double StallTorqueNm(uint16_t model_number);
// Servos driving robot joint `joint` (the primary and its shadows; the shoulder and the elbow
// have two XM430-W350s each, so they share the joint's load); 0 for an unknown joint.
int ServosOnJoint(int joint);

// PWM: 885 counts = 100 % duty (PWM Limit default).
inline constexpr int16_t kMaxPwm = 885;

// Gripper linkage (Interbotix driver, wx250s.yaml grippers: horn_radius 0.014 m, arm_length
// 0.024 m; shared/reference/widowx250s.md): the servo turns a horn of radius r that pushes
// each finger through an arm of length L, so a finger sits at
//   d(θ) = r·sin θ + sqrt(L² − r²·cos² θ)
// from the gripper centre (0.0195 m at θ = 0). Finger range from robot::Wx250s() gripper
// (finger_min_m 0.015, finger_max_m 0.037), mirrored here so this library does not link the
// robot model; the servo angles at the two ends follow from the inverse.
inline constexpr double kGripperHornRadiusM = 0.014;
inline constexpr double kGripperArmLengthM = 0.024;
inline constexpr double kFingerMinM = 0.015;
inline constexpr double kFingerMaxM = 0.037;
// Each finger's distance from the gripper centre for a gripper servo angle (the linkage
// formula, clamped to the finger range).
double GripperRadToFingerM(double q_rad);
// The inverse on the finger range (d clamped to [kFingerMinM, kFingerMaxM]).
double GripperFingerMToRad(double finger_m);
// Gripper servo angles at the closed (0.015 m, ≈ −0.378 rad) and open (0.037 m, ≈ 1.268 rad)
// ends of the finger travel.
double GripperClosedRad();
double GripperOpenRad();
// Finger velocity for a gripper servo angular velocity at angle q_rad (dd/dθ · ω).
double GripperRadPerSecToFingerMPerSec(double q_rad, double w_rad_s);

}  // namespace clasp::dynamixel
