#pragma once
// Executor: runs a MotionPlan against an Arm backend, one goal per control cycle, with phase
// reports, gripper stall detection, cancellation, deadlines and an immediate Stop.

#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "services/common/execution_outcome.h"
#include "services/controller/arm.h"
#include "services/controller/motion_plan.h"

namespace clasp::controller {

// The most each finger can close on a held object without the object moving between the pads,
// metres: the pad's compression under the full squeeze (cell model: max_squeeze_force_n /
// pad_stiffness_n_m = 20 N / 2e4 N/m = 1 mm), plus the same again for the squeeze's swing
// when the load shifts between the pads as the arm accelerates.
double DefaultSlipClosure_m();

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
  // (true), or carry on with the whole plan (false). The same after the object slipped out
  // during LIFT (the fingers reached their stop): the recovery phases follow the LIFT.
  bool abort_on_empty_grasp = true;
  // Slip: after a CLOSE that held something, LIFT, TRANSPORT or PLACE_DESCEND ends failed
  // with a slip when the fingers closed more than this beyond where CLOSE left them (metres,
  // each finger), or reached the closed stop (within empty_grasp_margin_m), or the gripper's
  // current sensing reports it closed empty (the real arm).
  double slip_closure_m = DefaultSlipClosure_m();
  // Refuse (DEADLINE_EXCEEDED, nothing moves) when the plan's nominal duration does not fit
  // before the deadline.
  bool refuse_if_deadline_too_short = true;
  // Guarded motion: every goal of a guarded phase (Phase::guarded; all but a rise out of
  // contact on the way to sleep) goes out with ArmGoal::stop_on_contact, and after every cycle
  // of a moving phase (gripper phases hold the arm still and are not checked) the run stops
  // (the arm is halted, Run returns ABORTED, the phase's report carries a MotionStop) when
  // the state reports contact_stop, a stalled joint, or, in the phases that carry or leave
  // the object (LIFT, TRANSPORT, PLACE_DESCEND, RETREAT, SLEEP), a finger pad newly touching
  // an object other than the held one. See CheckMotionGuard.
  bool guard_motion = true;
  // A finger pad touching another object with less than this normal force does not stop the
  // run, N: 0.5 N is below the friction that holds a 100 g object on the table (μ ≈ 0.5), so
  // such a touch cannot have pushed it.
  double pad_contact_min_force_n = 0.5;
};

// INVALID_ARGUMENT naming the field for malformed options.
absl::Status ValidateExecutorOptions(const ExecutorOptions& options);

// Why a guarded run stopped on its own, from what the arm felt.
struct MotionStop {
  enum class Reason { kUnexpectedContact = 1, kTorqueLimit = 2 };
  Reason reason = Reason::kUnexpectedContact;
  PhaseKind phase = PhaseKind::kUnspecified;  // the phase that was running
  // kUnexpectedContact: the contact that stopped the arm (none if the backend's guard stopped
  // it without naming one). kTorqueLimit: the strongest contact at the time, if any.
  std::optional<ArmContact> contact;
  // kTorqueLimit: the stalled joint (robot::JointIndex) and its load torque, N·m.
  int joint = -1;
  double effort_n_m = 0.0;
};

// "unexpected contact: forearm_roll touched banana (id 3) with 4.2 N during TRANSPORT",
// "torque limit: shoulder stalled at 4.1 N·m during DESCEND".
std::string DescribeMotionStop(const MotionStop& stop);

// The objects held between the finger pads in `state`: those both pads touch.
std::vector<int> ObjectsBetweenPads(const ArmState& state);

// The guard's verdict on one measured cycle, `state`, given the cycle before it (`previous`)
// and the ids of the objects the gripper holds (`held_object_ids`). A stop when:
//  - state.contact_stop (the backend's guard fired): it names the strongest non-pad contact
//    that `previous` did not have, else a stalled joint, else a stray pad contact, else the
//    strongest non-pad contact;
//  - a joint stalled (kTorqueLimit, the stalled joint with the largest |effort|), except
//    in LIFT, RETREAT and SLEEP (moving away from what loaded the arm);
//  - during LIFT, TRANSPORT, PLACE_DESCEND, RETREAT or SLEEP, a finger pad touches an object
//    that is neither held nor touched by that pad in `previous`, with at least
//    pad_contact_min_force_n (kUnexpectedContact).
// nullopt otherwise.
std::optional<MotionStop> CheckMotionGuard(const ArmState& state, const ArmState& previous,
                                           PhaseKind phase, const std::vector<int>& held_object_ids,
                                           double pad_contact_min_force_n);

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
  // kFinished: the guard stopped the arm in this phase (Run then returns ABORTED).
  std::optional<MotionStop> stop;
  // kFinished: what the run has come to so far (DecideOutcome): kCompleted while nothing went
  // wrong; the first other outcome is kept from the phase that decided it (outcome_phase).
  ExecutionOutcome outcome = ExecutionOutcome::kUnspecified;
  PhaseKind outcome_phase = PhaseKind::kUnspecified;
  // Finger position at the end of CLOSE, metres from the centre (0 before CLOSE).
  double close_finger_position_m = 0.0;
};

// The arm's signals over one finished phase, as the executor saw them.
struct PhaseSignals {
  PhaseKind kind = PhaseKind::kUnspecified;
  // The phase ended on its own (not stopped by the guard, an interrupt or an arm error).
  bool finished = true;
  bool guard_stopped = false;  // the guard stopped the arm in this phase
  // Gripper phases: the fingers reached the end commanded (CLOSE: stalled on something;
  // OPEN/RELEASE: fully open).
  bool gripper_arrived = false;
  // The smallest finger position over the phase and at its end, metres from the centre.
  double min_finger_position_m = 0.0;
  double end_finger_position_m = 0.0;
  // The gripper's current sensing reported it closed on nothing during the phase (the real
  // arm; the simulator never does).
  bool sensed_closed_empty = false;
};

// What one phase came to by the arm's own signals: kMotionStopped (guard), kMotionFailed
// (interrupted or an arm error), kClosedOnNothing (CLOSE ended within empty_grasp_margin_m of
// the closed stop, or sensed empty), kReleaseBlocked (RELEASE did not open fully),
// kSlippedInLift / kSlippedInTransport (LIFT, or TRANSPORT / PLACE_DESCEND, after a CLOSE that
// held something at `close_finger_position_m`: the fingers closed more than slip_closure_m
// beyond it, reached the stop, or were sensed empty), else kCompleted. `held` is false once
// the object is known lost (no slip check then).
ExecutionOutcome DecidePhaseOutcome(const PhaseSignals& signals, bool held,
                                    double close_finger_position_m, const ExecutorOptions& options);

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
  // What the motion came to by the arm's own signals (see PhaseReport::outcome) and the phase
  // that decided it (kUnspecified for kCompleted); detail in words.
  ExecutionOutcome outcome = ExecutionOutcome::kUnspecified;
  PhaseKind outcome_phase = PhaseKind::kUnspecified;
  std::string outcome_detail;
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
  // ABORTED with DescribeMotionStop's message when the guard stops the arm (the failed
  // phase's report carries the MotionStop; nothing is written after the halt), CANCELLED
  // after the cancel flag, DEADLINE_EXCEEDED after the deadline (the arm is halted in each
  // case), or the arm's own error (prefixed with the phase) after a halt attempt. An empty
  // grasp is not an error: see ExecutionResult.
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
  class PlanRun;  // one Run's state and phases (executor.cc)
  enum class Interrupt { kNone, kStop, kCancel, kDeadline, kGuard };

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
