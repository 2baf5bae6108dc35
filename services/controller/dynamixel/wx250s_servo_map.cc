#include "services/controller/dynamixel/wx250s_servo_map.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace clasp::dynamixel {
namespace {

constexpr uint8_t kArmDrive = kDriveModeTimeBasedProfile;
constexpr uint8_t kArmDriveReversed = kDriveModeTimeBasedProfile | kDriveModeReverse;

// Interbotix wx250s.yaml: IDs, shadows (Secondary ID), reversed drive modes, PWM gripper,
// position limits. Interbotix writes Drive Mode 0/1 and selects the time-based profile (bit 2)
// at run time; it is written here with the rest so one read-back verifies it.
constexpr std::array<ServoSpec, 9> kServos = {{
    {1, "waist", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId, robot::kWaist,
     0, 4095},
    {2, "shoulder", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId,
     robot::kShoulder, 819, 3345},
    {3, "shoulder_shadow", kModelXm430W350, kOperatingModePosition, kArmDriveReversed, 2,
     robot::kShoulder, 819, 3345},
    {4, "elbow", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId, robot::kElbow,
     648, 3094},
    {5, "elbow_shadow", kModelXm430W350, kOperatingModePosition, kArmDriveReversed, 4,
     robot::kElbow, 648, 3094},
    {6, "forearm_roll", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId,
     robot::kForearmRoll, 0, 4095},
    {7, "wrist_angle", kModelXm430W350, kOperatingModePosition, kArmDriveReversed, kNoSecondaryId,
     robot::kWristAngle, 910, 3447},
    {8, "wrist_rotate", kModelXl430W250, kOperatingModePosition, kArmDrive, kNoSecondaryId,
     robot::kWristRotate, 0, 4095},
    {9, "gripper", kModelXl430W250, kOperatingModePwm, 0, kNoSecondaryId, kGripperJoint, 0, 4095},
}};

// ROBOTIS e-Manual control tables of the XM430-W350 and XL430-W250 (address, size, access,
// power-up value XM430 / XL430). Baud Rate 3 (1 Mbps) is how Interbotix ships the arm; Return
// Delay Time is the factory 250 (500 µs): Connect writes 0.
constexpr ControlField kTable[] = {
    {0, 2, false, false, kModelXm430W350, kModelXl430W250, "Model Number"},
    {2, 4, false, false, 0, 0, "Model Information"},
    {6, 1, false, false, 46, 46, "Firmware Version"},
    {7, 1, true, false, 1, 1, "ID"},
    {8, 1, true, false, 3, 3, "Baud Rate"},
    {9, 1, true, false, 250, 250, "Return Delay Time"},
    {10, 1, true, false, 0, 0, "Drive Mode"},
    {11, 1, true, false, 3, 3, "Operating Mode"},
    {12, 1, true, false, 255, 255, "Secondary ID"},
    {13, 1, true, false, 2, 2, "Protocol Type"},
    {20, 4, true, false, 0, 0, "Homing Offset"},
    {24, 4, true, false, 10, 10, "Moving Threshold"},
    {31, 1, true, false, 80, 72, "Temperature Limit"},
    {32, 2, true, false, 160, 140, "Max Voltage Limit"},
    {34, 2, true, false, 95, 60, "Min Voltage Limit"},
    {36, 2, true, false, 885, 885, "PWM Limit"},
    {38, 2, true, true, 1193, 0, "Current Limit"},
    {44, 4, true, false, 200, 265, "Velocity Limit"},
    {48, 4, true, false, 4095, 4095, "Max Position Limit"},
    {52, 4, true, false, 0, 0, "Min Position Limit"},
    {63, 1, true, false, 52, 52, "Shutdown"},
    {64, 1, true, false, 0, 0, "Torque Enable"},
    {65, 1, true, false, 0, 0, "LED"},
    {68, 1, true, false, 2, 2, "Status Return Level"},
    {69, 1, false, false, 0, 0, "Registered Instruction"},
    {70, 1, false, false, 0, 0, "Hardware Error Status"},
    {76, 2, true, false, 1920, 1000, "Velocity I Gain"},
    {78, 2, true, false, 100, 100, "Velocity P Gain"},
    {80, 2, true, false, 0, 4000, "Position D Gain"},
    {82, 2, true, false, 0, 0, "Position I Gain"},
    {84, 2, true, false, 800, 640, "Position P Gain"},
    {88, 2, true, false, 0, 0, "Feedforward 2nd Gain"},
    {90, 2, true, false, 0, 0, "Feedforward 1st Gain"},
    {98, 1, true, false, 0, 0, "Bus Watchdog"},
    {100, 2, true, false, 885, 885, "Goal PWM"},
    {102, 2, true, true, 1193, 0, "Goal Current"},
    {104, 4, true, false, 0, 0, "Goal Velocity"},
    {108, 4, true, false, 0, 0, "Profile Acceleration"},
    {112, 4, true, false, 0, 0, "Profile Velocity"},
    {116, 4, true, false, 2048, 2048, "Goal Position"},
    {120, 2, false, false, 0, 0, "Realtime Tick"},
    {122, 1, false, false, 0, 0, "Moving"},
    {123, 1, false, false, 0, 0, "Moving Status"},
    {124, 2, false, false, 0, 0, "Present PWM"},
    {126, 2, false, false, 0, 0, "Present Current / Load"},
    {128, 4, false, false, 0, 0, "Present Velocity"},
    {132, 4, false, false, 2048, 2048, "Present Position"},
    {136, 4, false, false, 0, 0, "Velocity Trajectory"},
    {140, 4, false, false, 0, 0, "Position Trajectory"},
    {144, 2, false, false, 120, 120, "Present Input Voltage"},
    {146, 1, false, false, 35, 35, "Present Temperature"},
};

}  // namespace

std::string HardwareErrorName(uint8_t status) {
  if (status == 0) return "none";
  std::vector<std::string> names;
  if (status & kHwErrorInputVoltage) names.push_back("input voltage");
  if (status & kHwErrorOverheating) names.push_back("overheating");
  if (status & kHwErrorMotorEncoder) names.push_back("motor encoder");
  if (status & kHwErrorElectricalShock) names.push_back("electrical shock");
  if (status & kHwErrorOverload) names.push_back("overload");
  if (status & 0xC2) names.push_back("unknown bits");
  return absl::StrJoin(names, "|");
}

std::span<const ServoSpec> Wx250sServos() { return kServos; }

std::span<const ControlField> ControlTable() { return kTable; }

const ControlField* FindField(uint16_t model_number, uint16_t address) {
  for (const ControlField& f : kTable) {
    if (f.xm430_only && model_number != kModelXm430W350) continue;
    if (address >= f.address && address < f.address + f.size) return &f;
  }
  return nullptr;
}

bool ModelDefines(uint16_t model_number, uint16_t address, uint16_t length) {
  for (uint32_t a = address; a < static_cast<uint32_t>(address) + length; ++a) {
    if (FindField(model_number, static_cast<uint16_t>(a)) == nullptr) return false;
  }
  return length > 0;
}

const ServoSpec* FindServo(uint8_t id) {
  for (const ServoSpec& s : kServos) {
    if (s.id == id) return &s;
  }
  return nullptr;
}

std::string ServoLabel(uint8_t id) {
  const ServoSpec* s = FindServo(id);
  if (s == nullptr) return absl::StrCat("servo ", static_cast<int>(id));
  return absl::StrCat("servo ", static_cast<int>(id), " (", std::string(s->name), ")");
}

int32_t RadToTick(double q_rad) {
  return kCenterTick + static_cast<int32_t>(std::lround(q_rad * kTicksPerRad));
}

double TickToRad(int32_t tick) { return (tick - kCenterTick) / kTicksPerRad; }

double VelocityUnitsToRadPerSec(int32_t units) { return units * kRadPerSecPerVelocityUnit; }

double EffortUnitsToNewtonMetres(uint16_t model_number, int16_t units) {
  if (model_number == kModelXl430W250) return units * 0.001 * kXl430StallTorqueNm;
  return units * kAmpsPerCurrentUnit * kXm430NmPerAmp;
}

double StallTorqueNm(uint16_t model_number) {
  return model_number == kModelXl430W250 ? kXl430StallTorqueNm : kXm430StallTorqueNm;
}

int ServosOnJoint(int joint) {
  int n = 0;
  for (const ServoSpec& s : kServos) n += s.joint == joint && joint != kGripperJoint;
  return n;
}

namespace {
// The linkage d(θ) = r·sin θ + sqrt(L² − r²·cos² θ) (widowx250s.md, Interbotix driver).
double LinkageFingerM(double q_rad) {
  const double r = kGripperHornRadiusM;
  const double l = kGripperArmLengthM;
  const double rc = r * std::cos(q_rad);
  return r * std::sin(q_rad) + std::sqrt(std::max(0.0, l * l - rc * rc));
}
}  // namespace

double GripperFingerMToRad(double finger_m) {
  // θ = π/2 − acos((r² + d² − L²) / (2·r·d)): the law of cosines in the horn-arm-finger
  // triangle (Interbotix' inverse), for d on the finger range.
  const double d = std::clamp(finger_m, kFingerMinM, kFingerMaxM);
  const double r = kGripperHornRadiusM;
  const double l = kGripperArmLengthM;
  const double c = std::clamp((r * r + d * d - l * l) / (2.0 * r * d), -1.0, 1.0);
  return 0.5 * std::numbers::pi - std::acos(c);
}

double GripperClosedRad() { return GripperFingerMToRad(kFingerMinM); }
double GripperOpenRad() { return GripperFingerMToRad(kFingerMaxM); }

double GripperRadToFingerM(double q_rad) {
  return std::clamp(LinkageFingerM(q_rad), kFingerMinM, kFingerMaxM);
}

double GripperRadPerSecToFingerMPerSec(double q_rad, double w_rad_s) {
  constexpr double kH = 1e-5;  // central difference of the linkage, rad
  const double slope = (LinkageFingerM(q_rad + kH) - LinkageFingerM(q_rad - kH)) / (2.0 * kH);
  return slope * w_rad_s;
}

}  // namespace clasp::dynamixel
