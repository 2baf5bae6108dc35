#include "services/coordinator/resume.h"

#include <cmath>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/robot/wx250s.h"

namespace clasp::coordinator {

absl::Status CheckArmAsleepAndEmpty(const ArmReading& arm, const RestTolerance& tolerance) {
  const robot::ArmDescription& wx = robot::Wx250s();
  if (arm.position_rad.size() != static_cast<size_t>(robot::kNumArmJoints)) {
    return absl::FailedPreconditionError(absl::StrCat("the arm reported ", arm.position_rad.size(),
                                                      " joint positions, not ",
                                                      robot::kNumArmJoints));
  }
  for (int j = 0; j < robot::kNumArmJoints; ++j) {
    const double off_rad = arm.position_rad[j] - wx.sleep_pose_rad[j];
    if (std::abs(off_rad) > tolerance.joint_rad) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "the arm is not asleep: %s is %.3f rad from its sleep pose", wx.joints[j].name, off_rad));
    }
    if (j < static_cast<int>(arm.velocity_rad_s.size()) &&
        std::abs(arm.velocity_rad_s[j]) > tolerance.velocity_rad_s) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "the arm is moving: %s at %.3f rad/s", wx.joints[j].name, arm.velocity_rad_s[j]));
    }
  }
  const double finger_m = arm.finger_position_m;
  const bool open = finger_m >= wx.gripper.finger_max_m - tolerance.finger_m;
  const bool shut_on_nothing = finger_m <= wx.gripper.finger_min_m + tolerance.finger_m;
  if (!open && !shut_on_nothing) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the gripper may be holding something: its fingers are %.1f mm apart", 2e3 * finger_m));
  }
  return absl::OkStatus();
}

AttemptsSoFar CountAttemptsSoFar(const std::vector<TaskEvent>& events) {
  AttemptsSoFar so_far;
  std::set<std::pair<int, int>> run;  // (object, attempt) of the current run
  for (const TaskEvent& e : events) {
    if (e.stage == EventStage::kTaskResumed) {
      so_far.attempts += static_cast<int>(run.size());
      run.clear();
    }
    // An attempt is spent once it moved the arm; one cut short before that runs again.
    const bool moved = e.stage == EventStage::kExecute || e.stage == EventStage::kMotionPhase;
    if (e.attempt <= 0 || !moved) continue;
    run.emplace(e.object_index, e.attempt);
    if (e.object_index <= 1) so_far.last_attempt = std::max(so_far.last_attempt, e.attempt);
  }
  so_far.attempts += static_cast<int>(run.size());
  return so_far;
}

}  // namespace clasp::coordinator
