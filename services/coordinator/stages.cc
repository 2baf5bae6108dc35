#include "services/coordinator/stages.h"

#include "absl/strings/str_cat.h"

namespace clasp::coordinator {

const char* MotionPhaseName(MotionPhase phase) {
  switch (phase) {
    case MotionPhase::kApproach:
      return "approach";
    case MotionPhase::kDescend:
      return "descend";
    case MotionPhase::kClose:
      return "close";
    case MotionPhase::kLift:
      return "lift";
    case MotionPhase::kTransport:
      return "transport";
    case MotionPhase::kPlace:
      return "place";
    case MotionPhase::kRelease:
      return "release";
    case MotionPhase::kRetreat:
      return "retreat";
    case MotionPhase::kSleep:
      return "sleep";
  }
  return "unknown";
}

absl::Status RobotStages::Validate() const {
  if (robot_name.empty()) return absl::InvalidArgumentError("robot_name is empty");
  const auto missing = [this](const char* field) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " is not set for robot '", robot_name, "'"));
  };
  if (!camera) return missing("camera");
  if (!perception) return missing("perception");
  if (!reasoner) return missing("reasoner");
  if (!judger) return missing("judger");
  if (!controller) return missing("controller");
  return absl::OkStatus();
}

}  // namespace clasp::coordinator
