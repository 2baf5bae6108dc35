#include "services/controller/dynamixel/wx250s_servo_map.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace clasp::dynamixel {
namespace {

constexpr uint8_t kArmDrive = kDriveModeTimeBasedProfile;
constexpr uint8_t kArmDriveReversed = kDriveModeTimeBasedProfile | kDriveModeReverse;

// Interbotix wx250s.yaml: IDs, shadows (Secondary ID), reversed drive modes, PWM gripper.
constexpr std::array<ServoSpec, 9> kServos = {{
    {1, "waist", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId, robot::kWaist},
    {2, "shoulder", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId,
     robot::kShoulder},
    {3, "shoulder_shadow", kModelXm430W350, kOperatingModePosition, kArmDriveReversed, 2,
     robot::kShoulder},
    {4, "elbow", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId, robot::kElbow},
    {5, "elbow_shadow", kModelXm430W350, kOperatingModePosition, kArmDriveReversed, 4,
     robot::kElbow},
    {6, "forearm_roll", kModelXm430W350, kOperatingModePosition, kArmDrive, kNoSecondaryId,
     robot::kForearmRoll},
    {7, "wrist_angle", kModelXm430W350, kOperatingModePosition, kArmDriveReversed, kNoSecondaryId,
     robot::kWristAngle},
    {8, "wrist_rotate", kModelXl430W250, kOperatingModePosition, kArmDrive, kNoSecondaryId,
     robot::kWristRotate},
    {9, "gripper", kModelXl430W250, kOperatingModePwm, 0, kNoSecondaryId, kGripperJoint},
}};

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

double GripperRadToFingerM(double q_rad) {
  const double s =
      std::clamp((q_rad - kGripperClosedRad) / (kGripperOpenRad - kGripperClosedRad), 0.0, 1.0);
  return kFingerMinM + s * (kFingerMaxM - kFingerMinM);
}

double GripperRadPerSecToFingerMPerSec(double w_rad_s) {
  return w_rad_s * (kFingerMaxM - kFingerMinM) / (kGripperOpenRad - kGripperClosedRad);
}

}  // namespace clasp::dynamixel
