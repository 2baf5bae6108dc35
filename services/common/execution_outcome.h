#pragma once
// What one grasp-and-place motion came to, from the arm's own signals (finger gap, squeeze,
// stall), issue 11. Decided by the controller's executor, carried to the coordinator, given to
// the judger as evidence and kept with the verdict in the reasoner's feedback memory. Never
// "success": whether the object is where it belongs is for the camera (the judger) to tell.
// The values match clasp.v1.ExecutionOutcome numerically.

#include <string_view>

namespace clasp {

enum class ExecutionOutcome {
  kUnspecified = 0,         // not reported (an older controller, a test double)
  kCompleted = 1,           // every phase did what it should
  kClosedOnNothing = 2,     // CLOSE ended at the fully-closed stop
  kSlippedInLift = 3,       // the jaws closed further than at CLOSE while lifting
  kSlippedInTransport = 4,  // ... while carrying (TRANSPORT, PLACE_DESCEND)
  kReleaseBlocked = 5,      // RELEASE did not reach the opening commanded
  kMotionStopped = 6,       // the guard stopped the arm (unexpected contact, stalled joint)
  kMotionFailed = 7,        // another failed motion (pre-empted, cancelled, an arm error)
};
inline constexpr int kMaxExecutionOutcome = 7;

// "completed", "closed_on_nothing", "slipped_in_lift", "slipped_in_transport",
// "release_blocked", "motion_stopped", "motion_failed"; "unspecified".
inline const char* ExecutionOutcomeLabel(ExecutionOutcome o) {
  switch (o) {
    case ExecutionOutcome::kCompleted:
      return "completed";
    case ExecutionOutcome::kClosedOnNothing:
      return "closed_on_nothing";
    case ExecutionOutcome::kSlippedInLift:
      return "slipped_in_lift";
    case ExecutionOutcome::kSlippedInTransport:
      return "slipped_in_transport";
    case ExecutionOutcome::kReleaseBlocked:
      return "release_blocked";
    case ExecutionOutcome::kMotionStopped:
      return "motion_stopped";
    case ExecutionOutcome::kMotionFailed:
      return "motion_failed";
    case ExecutionOutcome::kUnspecified:
      break;
  }
  return "unspecified";
}

// The label in words, for rationales and prompts: "slipped in transport".
inline const char* ExecutionOutcomeText(ExecutionOutcome o) {
  switch (o) {
    case ExecutionOutcome::kCompleted:
      return "completed";
    case ExecutionOutcome::kClosedOnNothing:
      return "closed on nothing";
    case ExecutionOutcome::kSlippedInLift:
      return "slipped in lift";
    case ExecutionOutcome::kSlippedInTransport:
      return "slipped in transport";
    case ExecutionOutcome::kReleaseBlocked:
      return "release blocked";
    case ExecutionOutcome::kMotionStopped:
      return "motion stopped";
    case ExecutionOutcome::kMotionFailed:
      return "motion failed";
    case ExecutionOutcome::kUnspecified:
      break;
  }
  return "unspecified";
}

// The object left the jaws on the way (a slip), or never was between them.
inline bool ObjectLostInMotion(ExecutionOutcome o) {
  return o == ExecutionOutcome::kClosedOnNothing || o == ExecutionOutcome::kSlippedInLift ||
         o == ExecutionOutcome::kSlippedInTransport;
}

// The enum of a label (ExecutionOutcomeLabel); kUnspecified for any other text.
inline ExecutionOutcome ExecutionOutcomeFromLabel(std::string_view label) {
  for (int v = 1; v <= kMaxExecutionOutcome; ++v) {
    const auto o = static_cast<ExecutionOutcome>(v);
    if (label == ExecutionOutcomeLabel(o)) return o;
  }
  return ExecutionOutcome::kUnspecified;
}

// The enum of a wire value; kUnspecified for values this build does not know.
inline ExecutionOutcome ExecutionOutcomeFromInt(int v) {
  return v >= 0 && v <= kMaxExecutionOutcome ? static_cast<ExecutionOutcome>(v)
                                             : ExecutionOutcome::kUnspecified;
}

}  // namespace clasp
