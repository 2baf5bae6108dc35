#pragma once
// Executor: runs a MotionPlan against an Arm backend, one goal per control cycle, with phase
// reports, gripper stall detection, cancellation, deadlines and an immediate Stop.

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "services/controller/arm.h"
#include "services/controller/motion_plan.h"

namespace clasp::controller {

struct ExecutorOptions {
  enum class Pacing {
    // Sleep so that one goal goes out per control period of wall time (hardware).
    kRealTime = 0,
    // Send the next goal as soon as the previous cycle is done: the backend paces itself
    // (a simulator that steps one control period per goal, or a test double).
    kBackend = 1,
  };
  Pacing pacing = Pacing::kRealTime;
  // The measured start must be within this of the plan's start (max over joints), radians.
  double start_tolerance_rad = 0.05;
  // After a motion phase's last goal, keep holding it until every joint is within this of it
  // (radians) or settle_timeout passes (the phase then reports settled = false).
  double settle_tolerance_rad = 0.02;
  absl::Duration settle_timeout = absl::Seconds(1);
  // Gripper phases: a finger within this of its end of travel has arrived, metres.
  double finger_tolerance_m = 0.001;
  // The fingers have stalled when, for stall_cycles consecutive cycles (and at least
  // min_gripper_cycles into the phase), |finger velocity| < stall_velocity_m_s and the finger
  // moved less than stall_displacement_m since the previous cycle.
  double stall_velocity_m_s = 0.005;
  double stall_displacement_m = 0.0005;
  int stall_cycles = 2;
  int min_gripper_cycles = 2;
  // CLOSE ending with the fingers within this of fully closed grasped nothing, metres.
  double empty_grasp_margin_m = 0.003;
  // After a CLOSE on nothing: finish the LIFT, then run the plan's on_empty_grasp phases
  // (true), or carry on with the whole plan (false).
  bool abort_on_empty_grasp = true;
  // Refuse (DEADLINE_EXCEEDED, nothing moves) when the plan's nominal duration does not fit
  // before the deadline.
  bool refuse_if_deadline_too_short = true;
};

// INVALID_ARGUMENT naming the field for malformed options.
absl::Status ValidateExecutorOptions(const ExecutorOptions& options);

// One phase event, delivered on the thread that called Run.
struct PhaseReport {
  enum class Event { kStarted = 0, kFinished = 1 };
  Event event = Event::kStarted;
  int phase_index = 0;  // index into MotionPlan::phases (recovery phases continue the count)
  PhaseKind kind = PhaseKind::kUnspecified;
  // kFinished: the phase did what it should (a CLOSE on nothing, a stop, a cancel, a deadline
  // or an arm error are failures); detail says why.
  bool success = false;
  std::string detail;
  // Motion phases (kFinished): the arm reached the last goal within settle_tolerance_rad.
  bool settled = false;
  // CLOSE (kFinished): the fingers stopped on an object.
  bool object_grasped = false;
  ArmState state;  // measured at the event
  int cycles = 0;  // control cycles spent in the phase so far
};

using PhaseCallback = std::function<void(const PhaseReport&)>;

// Per-run controls.
struct RunControl {
  // The run halts the arm and returns DEADLINE_EXCEEDED once this passes.
  absl::Time deadline = absl::InfiniteFuture();
  // Polled every cycle and every 5 ms while waiting for the next cycle; when it becomes true
  // the run halts the arm and returns CANCELLED. May be null.
  const std::atomic<bool>* cancel = nullptr;
};

struct ExecutionResult {
  // Every planned phase ran (false after an empty grasp took the recovery path).
  bool completed = false;
  // A CLOSE phase ended on an object (false if the plan has no CLOSE).
  bool object_grasped = false;
  // The fingers still held something when RELEASE started (false if there is no RELEASE).
  bool object_held_at_release = false;
  // Finger position at the end of CLOSE, metres from the centre (0 if no CLOSE).
  double grasp_finger_position_m = 0.0;
  int cycles = 0;
  absl::Duration elapsed = absl::ZeroDuration();  // wall time
  std::vector<PhaseKind> phases_run;
  ArmState final_state;
};

class Executor {
 public:
  // `arm` must outlive the executor; it must already be connected. The executor serialises
  // its own calls to the arm with Stop()'s Halt(), so the backend sees one caller at a time.
  explicit Executor(Arm* arm, ExecutorOptions options = {});
  Executor(const Executor&) = delete;
  Executor& operator=(const Executor&) = delete;

  // Runs `plan` to the end, calling on_phase (if set) at every phase start and finish.
  // Before anything moves: FAILED_PRECONDITION if another Run is active, the plan's control
  // period differs from the arm's, the plan fails CheckPlan-style continuity, or the measured
  // start is farther than start_tolerance_rad from the plan's start; DEADLINE_EXCEEDED if the
  // plan cannot finish before the deadline (option). During the run: ABORTED after Stop(),
  // CANCELLED after the cancel flag, DEADLINE_EXCEEDED after the deadline (the arm is halted
  // in each case), or the arm's own error (prefixed with the phase) after a halt attempt.
  // An empty grasp is not an error: see ExecutionResult.
  absl::StatusOr<ExecutionResult> Run(const MotionPlan& plan, const PhaseCallback& on_phase = {},
                                      const RunControl& control = {});

  // Halts the arm at its present position now (Arm::Halt), from any thread, at any time; a
  // running Run sends no further goal and returns ABORTED. Returns Halt's status.
  absl::Status Stop();

  // True while Run is executing.
  bool running() const;

  // The arm's measured state, serialised with the arm calls of a running plan (safe from any
  // thread). The arm's error on failure.
  absl::StatusOr<ArmState> ReadState();

 private:
  enum class Interrupt { kNone, kStop, kCancel, kDeadline };

  // Writes one goal unless a stop was requested (then returns kStop without writing).
  absl::StatusOr<Interrupt> Write(const ArmGoal& goal);
  // Waits until `until` (real-time pacing), returning early on Stop or cancel.
  void WaitUntil(absl::Time until, const std::atomic<bool>* cancel);
  Interrupt Poll(const RunControl& control);
  absl::Status InterruptStatus(Interrupt why, PhaseKind kind);

  Arm* const arm_;
  const ExecutorOptions options_;
  absl::Mutex arm_mu_;  // serialises calls into the arm
  mutable absl::Mutex mu_;
  bool running_ ABSL_GUARDED_BY(mu_) = false;
  bool stop_requested_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace clasp::controller
