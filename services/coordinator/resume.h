#pragma once
// Resuming a task after a coordinator restart (task_manager.h): the robot must be in a state
// the loop can start from — Algorithm 1 begins with the arm asleep (out of the camera's view)
// and the gripper empty — and the attempts the interrupted run began stay spent.

#include <vector>

#include "absl/status/status.h"
#include "services/coordinator/stages.h"
#include "services/coordinator/task_event.h"

namespace clasp::coordinator {

// How close to its sleep pose, how still, and how open or shut (on nothing) the gripper must
// be for an arm to count as asleep and empty.
struct RestTolerance {
  double joint_rad = 0.05;       // every joint within this of the sleep pose
  double velocity_rad_s = 0.05;  // and slower than this
  // Fingers within this of fully open or of fully shut: anything between may be an object.
  double finger_m = 0.003;
};

// OK when the reading shows the arm resting at the wx250s sleep pose with nothing between the
// fingers; FAILED_PRECONDITION naming the joint (and by how much) or the finger gap otherwise.
absl::Status CheckArmAsleepAndEmpty(const ArmReading& arm, const RestTolerance& tolerance = {});

// What an interrupted task's stored events say about the attempts its run(s) spent: an
// attempt is spent once it moved the arm (an execute or motion-phase event); one cut short
// while perceiving or reasoning runs again under the same number.
struct AttemptsSoFar {
  int attempts = 0;  // spent, over every earlier run
  // The highest spent attempt number on object 1 (a pick-and-place's only object; a resumed
  // run numbers on from it).
  int last_attempt = 0;
};
AttemptsSoFar CountAttemptsSoFar(const std::vector<TaskEvent>& events);

}  // namespace clasp::coordinator
