#pragma once
// What one control cycle asks of the arm, shared by the simulator (a simulated step) and the
// controller's backends (simulated or real): joint position goals, the gripper, and whether
// the motion is guarded.

#include "services/common/robot/wx250s.h"

namespace clasp::robot {

// kOpen drives both fingers outward to their stop, kClose squeezes inward with
// effort_fraction of the gripper's maximum squeeze, kHold keeps the previous command.
struct GripperCommand {
  enum class Mode { kHold = 0, kOpen = 1, kClose = 2 };
  Mode mode = Mode::kHold;
  // Squeeze as a fraction of the maximum, in [0, 1] (kClose only). Full by default, as on
  // the wire (clasp.v1.JointCommand: 0 = full).
  double effort_fraction = 1.0;
};

struct ArmGoal {
  // Joint position goals (the servos track them within their velocity and acceleration
  // profiles), inside the wx250s limits.
  JointVector position_rad = JointVector::Zero();
  GripperCommand gripper;
  // A guarded goal: from the first instant an arm link other than the finger pads touches
  // something it was not touching when the cycle began, every joint holds where it is and
  // the state reports contact_stop. Stalls are reported, not stopped on. Backends without
  // contact sensing (the real arm) ignore it; the executor then stops on stalls.
  bool stop_on_contact = false;
};

}  // namespace clasp::robot
