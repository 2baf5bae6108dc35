#include "services/controller/executor.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/cell/cell.h"
#include "services/common/status_macros.h"
#include "services/controller/controller_metrics.h"

namespace clasp::controller {
namespace {

using robot::JointVector;

// Plan and arm control periods may differ by this much.
constexpr absl::Duration kPeriodTolerance = absl::Microseconds(50);

double MaxAbs(const JointVector& v) { return v.cwiseAbs().maxCoeff(); }

absl::Status Prefixed(PhaseKind kind, const absl::Status& s) {
  return absl::Status(s.code(), absl::StrCat(PhaseName(kind), ": ", s.message()));
}

// The phases after CLOSE in which the pads hold or have just left the object: anything else
// they touch is in the way.
bool PadsGuarded(PhaseKind kind) {
  return kind == PhaseKind::kLift || kind == PhaseKind::kTransport ||
         kind == PhaseKind::kPlaceDescend || kind == PhaseKind::kRetreat ||
         kind == PhaseKind::kSleep;
}

bool SameContact(const ArmContact& a, const ArmContact& b) {
  return a.link == b.link && a.other == b.other && a.other_object_id == b.other_object_id;
}

bool HadContact(const ArmState& state, const ArmContact& c) {
  return std::any_of(state.contacts.begin(), state.contacts.end(),
                     [&](const ArmContact& p) { return SameContact(p, c); });
}

// The strongest contact in `state` that passes `keep`; null if none.
template <typename Pred>
const ArmContact* Strongest(const ArmState& state, Pred keep) {
  const ArmContact* best = nullptr;
  for (const ArmContact& c : state.contacts) {
    if (keep(c) && (best == nullptr || c.max_normal_force_n > best->max_normal_force_n)) {
      best = &c;
    }
  }
  return best;
}

std::string ContactText(const ArmContact& c) {
  return absl::StrFormat(
      "%s touched %s%s with %.1f N", c.link, c.other.empty() ? "?" : c.other,
      c.other_object_id != 0 ? absl::StrCat(" (id ", c.other_object_id, ")") : std::string(),
      c.max_normal_force_n);
}

}  // namespace

double DefaultSlipClosure_m() {
  const cell::Cell& cell = cell::DefaultCell();
  const double compression_m = cell.gripper.max_squeeze_force_n / cell.contact.pad_stiffness_n_m;
  return 2.0 * compression_m;
}

ExecutionOutcome DecidePhaseOutcome(const PhaseSignals& s, bool held,
                                    double close_finger_position_m, const ExecutorOptions& o) {
  if (!s.finished) {
    return s.guard_stopped ? ExecutionOutcome::kMotionStopped : ExecutionOutcome::kMotionFailed;
  }
  const double stop_m = robot::Wx250s().gripper.finger_min_m + o.empty_grasp_margin_m;
  switch (s.kind) {
    case PhaseKind::kClose:
      return s.end_finger_position_m <= stop_m ? ExecutionOutcome::kClosedOnNothing
                                               : ExecutionOutcome::kCompleted;
    case PhaseKind::kRelease:
      return s.gripper_arrived ? ExecutionOutcome::kCompleted : ExecutionOutcome::kReleaseBlocked;
    case PhaseKind::kLift:
    case PhaseKind::kTransport:
    case PhaseKind::kPlaceDescend: {
      if (!held) return ExecutionOutcome::kCompleted;
      // Closing further than the pads can compress, or to the stop: the object moved between
      // the pads (turned in the grip, or fell out).
      const bool at_stop = s.min_finger_position_m <= stop_m || s.sensed_closed_empty;
      const bool closed_in = close_finger_position_m - s.min_finger_position_m > o.slip_closure_m;
      if (!at_stop && !closed_in) return ExecutionOutcome::kCompleted;
      return s.kind == PhaseKind::kLift ? ExecutionOutcome::kSlippedInLift
                                        : ExecutionOutcome::kSlippedInTransport;
    }
    default:
      return ExecutionOutcome::kCompleted;
  }
}

std::string DescribeMotionStop(const MotionStop& stop) {
  const std::string during = absl::StrCat(" during ", PhaseName(stop.phase));
  if (stop.reason == MotionStop::Reason::kTorqueLimit) {
    const std::string joint = stop.joint >= 0 && stop.joint < robot::kNumArmJoints
                                  ? std::string(robot::Wx250s().joints[stop.joint].name)
                                  : absl::StrCat("joint ", stop.joint);
    return absl::StrFormat(
        "torque limit: %s stalled at %.1f N·m%s%s", joint, std::abs(stop.effort_n_m), during,
        stop.contact ? absl::StrCat(" (", ContactText(*stop.contact), ")") : std::string());
  }
  if (!stop.contact) {
    return absl::StrCat("unexpected contact: the arm's guard stopped it", during);
  }
  return absl::StrCat("unexpected contact: ", ContactText(*stop.contact), during);
}

std::vector<int> ObjectsBetweenPads(const ArmState& state) {
  std::vector<int> left, both;
  for (const ArmContact& c : state.contacts) {
    if (c.other_object_id != 0 && c.link == kFingerLeftLink) left.push_back(c.other_object_id);
  }
  for (const ArmContact& c : state.contacts) {
    if (c.other_object_id != 0 && c.link == kFingerRightLink &&
        std::find(left.begin(), left.end(), c.other_object_id) != left.end() &&
        std::find(both.begin(), both.end(), c.other_object_id) == both.end()) {
      both.push_back(c.other_object_id);
    }
  }
  return both;
}

std::optional<MotionStop> CheckMotionGuard(const ArmState& state, const ArmState& previous,
                                           PhaseKind phase, const std::vector<int>& held_object_ids,
                                           double pad_contact_min_force_n) {
  const auto held = [&](int id) {
    return std::find(held_object_ids.begin(), held_object_ids.end(), id) != held_object_ids.end();
  };
  // A link newly touching something; not the base (it does not move) nor the payload (held
  // between the pads, it may swing against the wrist).
  const ArmContact* new_link = Strongest(state, [&](const ArmContact& c) {
    return !c.is_finger_pad() && !c.is_base() && !held(c.other_object_id) &&
           !HadContact(previous, c);
  });
  const ArmContact* any_link =
      Strongest(state, [](const ArmContact& c) { return !c.is_finger_pad(); });
  const ArmContact* stray_pad =
      PadsGuarded(phase) ? Strongest(state,
                                     [&](const ArmContact& c) {
                                       return c.is_finger_pad() && c.other_object_id != 0 &&
                                              !held(c.other_object_id) &&
                                              c.max_normal_force_n >= pad_contact_min_force_n &&
                                              !HadContact(previous, c);
                                     })
                         : nullptr;
  int stalled_joint = -1;
  // Lifting, retreating and going to sleep move away from what loads the arm (pads that
  // pressed on an object or the table): a servo yielding to that load is not a collision.
  const bool leaving =
      phase == PhaseKind::kLift || phase == PhaseKind::kRetreat || phase == PhaseKind::kSleep;
  for (int j = 0; j < robot::kNumArmJoints && !leaving; ++j) {
    if (state.stalled[j] && (stalled_joint < 0 || std::abs(state.effort_n_m[j]) >
                                                      std::abs(state.effort_n_m[stalled_joint]))) {
      stalled_joint = j;
    }
  }

  MotionStop stop;
  stop.phase = phase;
  const auto contact = [&](const ArmContact* c) {
    stop.reason = MotionStop::Reason::kUnexpectedContact;
    if (c != nullptr) stop.contact = *c;
    return stop;
  };
  const auto torque = [&]() {
    stop.reason = MotionStop::Reason::kTorqueLimit;
    stop.joint = stalled_joint;
    stop.effort_n_m = state.effort_n_m[stalled_joint];
    if (const ArmContact* c = Strongest(state, [](const ArmContact&) { return true; })) {
      stop.contact = *c;
    }
    return stop;
  };
  if (state.contact_stop) {
    // The backend's guard fired: name what it most likely fired on.
    if (new_link != nullptr) return contact(new_link);
    if (stalled_joint >= 0) return torque();
    if (stray_pad != nullptr) return contact(stray_pad);
    return contact(any_link);
  }
  if (stalled_joint >= 0) return torque();
  if (stray_pad != nullptr) return contact(stray_pad);
  return std::nullopt;
}

absl::Status ValidateExecutorOptions(const ExecutorOptions& o) {
  auto positive = [](double x, const char* name) -> absl::Status {
    if (!std::isfinite(x) || x <= 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("executor options: ", name, " must be > 0, got ", x));
    }
    return absl::OkStatus();
  };
  RETURN_IF_ERROR(positive(o.start_tolerance_rad, "start_tolerance_rad"));
  RETURN_IF_ERROR(positive(o.settle_tolerance_rad, "settle_tolerance_rad"));
  RETURN_IF_ERROR(positive(o.finger_tolerance_m, "finger_tolerance_m"));
  RETURN_IF_ERROR(positive(o.stall_velocity_m_s, "stall_velocity_m_s"));
  RETURN_IF_ERROR(positive(o.stall_displacement_m, "stall_displacement_m"));
  RETURN_IF_ERROR(positive(o.empty_grasp_margin_m, "empty_grasp_margin_m"));
  RETURN_IF_ERROR(positive(o.slip_closure_m, "slip_closure_m"));
  if (!std::isfinite(o.pad_contact_min_force_n) || o.pad_contact_min_force_n < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "executor options: pad_contact_min_force_n must be >= 0, got ", o.pad_contact_min_force_n));
  }
  if (o.settle_timeout < absl::ZeroDuration()) {
    return absl::InvalidArgumentError("executor options: settle_timeout must be >= 0");
  }
  if (o.stall_cycles < 1 || o.min_gripper_cycles < 1) {
    return absl::InvalidArgumentError(
        "executor options: stall_cycles and min_gripper_cycles must be >= 1");
  }
  return absl::OkStatus();
}

Executor::Executor(Arm* arm, ExecutorOptions options) : arm_(arm), options_(options) {}

bool Executor::running() const {
  absl::MutexLock lock(&mu_);
  return running_;
}

absl::Status Executor::Stop() {
  {
    absl::MutexLock lock(&mu_);
    stop_requested_ = running_;
  }
  // Halt after any in-flight arm call; Run writes nothing more once stop_requested_ is set.
  absl::MutexLock arm_lock(&arm_mu_);
  return arm_->Halt();
}

absl::StatusOr<ArmState> Executor::ReadState() {
  absl::MutexLock lock(&arm_mu_);
  return arm_->ReadState();
}

absl::StatusOr<Executor::Interrupt> Executor::Write(const ArmGoal& goal) {
  absl::MutexLock arm_lock(&arm_mu_);
  {
    absl::MutexLock lock(&mu_);
    if (stop_requested_) return Interrupt::kStop;
  }
  RETURN_IF_ERROR(arm_->WriteGoal(goal));
  return Interrupt::kNone;
}

void Executor::WaitUntil(absl::Time until, const std::atomic<bool>* cancel) {
  // Wakes at once on Stop; the cancel flag is polled every kCancelPollPeriod.
  constexpr absl::Duration kCancelPollPeriod = absl::Milliseconds(5);
  absl::MutexLock lock(&mu_);
  while (!stop_requested_ && absl::Now() < until) {
    if (cancel != nullptr && cancel->load()) return;
    mu_.AwaitWithDeadline(absl::Condition(&stop_requested_),
                          std::min(until, absl::Now() + kCancelPollPeriod));
  }
}

Executor::Interrupt Executor::Poll(const RunControl& control) {
  {
    absl::MutexLock lock(&mu_);
    if (stop_requested_) return Interrupt::kStop;
  }
  if (control.cancel != nullptr && control.cancel->load()) return Interrupt::kCancel;
  if (absl::Now() >= control.deadline) return Interrupt::kDeadline;
  return Interrupt::kNone;
}

absl::Status Executor::InterruptStatus(Interrupt why, PhaseKind kind) {
  // Stop() has halted the arm already; cancel and deadline halt here.
  absl::Status halt = absl::OkStatus();
  if (why != Interrupt::kStop) {
    absl::MutexLock lock(&arm_mu_);
    halt = arm_->Halt();
  }
  const std::string where = absl::StrCat(" during ", PhaseName(kind));
  std::string halt_note = halt.ok() ? "" : absl::StrCat(" (halt failed: ", halt.message(), ")");
  switch (why) {
    case Interrupt::kStop:
      CountMotionStop(MotionStopCause::kStopRequested);
      return absl::AbortedError(absl::StrCat("stopped", where, halt_note));
    case Interrupt::kCancel:
      CountMotionStop(MotionStopCause::kCancelled);
      return absl::CancelledError(absl::StrCat("cancelled", where, halt_note));
    case Interrupt::kDeadline:
      CountMotionStop(MotionStopCause::kDeadline);
      return absl::DeadlineExceededError(absl::StrCat("deadline passed", where, halt_note));
    case Interrupt::kGuard:
      // The caller words the message from the MotionStop.
      return absl::AbortedError(halt_note);
    case Interrupt::kNone:
      break;
  }
  return absl::InternalError("no interrupt");
}

// One Run of a plan: the state the control cycles share, and the phases as named steps.
class Executor::PlanRun {
 public:
  PlanRun(Executor* ex, const MotionPlan& plan, const PhaseCallback& on_phase,
          const RunControl& control, ArmState state, absl::Time t0)
      : ex_(*ex),
        o_(ex->options_),
        plan_(plan),
        on_phase_(on_phase),
        control_(control),
        period_(ex->arm_->control_period()),
        t0_(t0),
        next_tick_(absl::Now()),
        state_(std::move(state)),
        held_ids_(ObjectsBetweenPads(state_)),
        phase_min_finger_(state_.finger_position_m) {}

  // Runs every phase (the recovery after an empty grasp or a lost object instead of the rest).
  absl::StatusOr<ExecutionResult> Execute() {
    for (int i = 0; i < static_cast<int>(plan_.phases.size()); ++i) {
      const Phase& phase = plan_.phases[i];
      if (phase.kind == PhaseKind::kRelease) {
        result_.object_held_at_release = state_.finger_position_m > AtStop();
      }
      bool empty = false;
      RETURN_IF_ERROR(RunPhase(i, phase, &empty));
      if (empty && o_.abort_on_empty_grasp) {
        // Finish the lift (the phase after CLOSE; done already if the object fell out during
        // it), then the recovery phases.
        const int next = i + 1;
        bool unused = false;
        if (phase.kind == PhaseKind::kClose && next < static_cast<int>(plan_.phases.size())) {
          RETURN_IF_ERROR(RunPhase(next, plan_.phases[next], &unused));
        }
        for (size_t k = 0; k < plan_.on_empty_grasp.size(); ++k) {
          RETURN_IF_ERROR(RunPhase(static_cast<int>(plan_.phases.size() + k),
                                   plan_.on_empty_grasp[k], &unused));
        }
        return Finish(false);
      }
    }
    return Finish(true);
  }

 private:
  // The fingers at or below this have closed on nothing, metres from the centre.
  double AtStop() const { return gripper_.finger_min_m + o_.empty_grasp_margin_m; }

  ExecutionResult Finish(bool completed) {
    result_.completed = completed;
    result_.elapsed = absl::Now() - t0_;
    result_.final_state = state_;
    result_.outcome = outcome_;
    result_.outcome_phase = outcome_phase_;
    result_.outcome_detail = outcome_detail_;
    return result_;
  }

  // One control cycle: write, wait for the period, read back, check the guard.
  absl::StatusOr<Interrupt> Cycle(const ArmGoal& goal) {
    if (Interrupt why = ex_.Poll(control_); why != Interrupt::kNone) return why;
    ArmGoal guarded = goal;
    guarded.stop_on_contact = o_.guard_motion && running_guarded_;
    ASSIGN_OR_RETURN(Interrupt why, ex_.Write(guarded));
    if (why != Interrupt::kNone) return why;
    ++result_.cycles;
    if (o_.pacing == ExecutorOptions::Pacing::kRealTime) {
      next_tick_ = std::max(next_tick_ + period_, absl::Now() - period_);
      ex_.WaitUntil(std::min(next_tick_, control_.deadline), control_.cancel);
    }
    const ArmState previous = state_;
    ASSIGN_OR_RETURN(state_, ex_.ReadState());
    phase_min_finger_ = std::min(phase_min_finger_, state_.finger_position_m);
    phase_sensed_empty_ =
        phase_sensed_empty_ || state_.gripper_sense == ArmState::GripperSense::kClosedEmpty;
    // Gripper phases hold the arm still: the pads squeezing (even a flat object pinned on
    // the table) load it, and there is no motion to stop.
    const bool arm_moving = running_ != PhaseKind::kOpen && running_ != PhaseKind::kClose &&
                            running_ != PhaseKind::kRelease;
    if (o_.guard_motion && running_guarded_ && arm_moving) {
      stop_ = CheckMotionGuard(state_, previous, running_, held_ids_, o_.pad_contact_min_force_n);
      if (stop_) return Interrupt::kGuard;
    }
    return ex_.Poll(control_);
  }

  void Report(PhaseReport r) {
    r.state = state_;
    if (on_phase_) on_phase_(r);
  }

  // A finished phase's outcome from its signals, folded into the run's and into `r`.
  ExecutionOutcome Decide(PhaseReport& r, PhaseSignals signals) {
    signals.kind = r.kind;
    signals.min_finger_position_m = phase_min_finger_;
    signals.end_finger_position_m = state_.finger_position_m;
    signals.sensed_closed_empty = phase_sensed_empty_;
    const ExecutionOutcome o =
        DecidePhaseOutcome(signals, held_, result_.grasp_finger_position_m, o_);
    if (o == ExecutionOutcome::kSlippedInLift || o == ExecutionOutcome::kSlippedInTransport) {
      const bool out = phase_min_finger_ <= AtStop() || phase_sensed_empty_;
      r.success = false;
      r.detail = out ? absl::StrFormat(
                           "slipped: the object fell out, the fingers closed from %.4f m to "
                           "their stop (%.4f m)",
                           result_.grasp_finger_position_m, phase_min_finger_)
                     : absl::StrFormat(
                           "slipped: the fingers closed from %.4f m to %.4f m (more than "
                           "%.4f m: the object moved between the pads)",
                           result_.grasp_finger_position_m, phase_min_finger_, o_.slip_closure_m);
      held_ = false;  // reported once; what is left between the pads is not watched further
    }
    if (o != ExecutionOutcome::kCompleted && outcome_ == ExecutionOutcome::kCompleted) {
      outcome_ = o;
      outcome_phase_ = r.kind;
      outcome_detail_ = absl::StrCat(PhaseName(r.kind), ": ", r.detail);
    }
    r.outcome = outcome_;
    r.outcome_phase = outcome_phase_;
    r.close_finger_position_m = result_.grasp_finger_position_m;
    return o;
  }

  // A failure report, then the status.
  absl::Status Fail(PhaseReport& r, absl::Status s) {
    r.success = false;
    r.detail = std::string(s.message());
    PhaseSignals signals;
    signals.finished = false;
    signals.guard_stopped = r.stop.has_value();
    Decide(r, signals);
    Report(r);
    return s;
  }

  // The failure to end the phase with after a cycle, if any.
  std::optional<absl::Status> Interrupted(PhaseReport& r, const absl::StatusOr<Interrupt>& why) {
    if (!why.ok()) {
      // An arm error: try to halt, keep the original error (noting a failed halt).
      absl::Status halt;
      {
        absl::MutexLock lock(&ex_.arm_mu_);
        halt = ex_.arm_->Halt();
      }
      absl::Status error = Prefixed(r.kind, why.status());
      if (!halt.ok()) {
        error = absl::Status(error.code(),
                             absl::StrCat(error.message(), " (halt failed: ", halt.message(), ")"));
      }
      return Fail(r, error);
    }
    if (*why == Interrupt::kGuard) {
      // Halted by InterruptStatus; the status names what the arm felt.
      const absl::Status halted = ex_.InterruptStatus(*why, r.kind);
      r.stop = stop_;
      return Fail(r,
                  absl::AbortedError(absl::StrCat(DescribeMotionStop(*stop_), halted.message())));
    }
    if (*why != Interrupt::kNone) return Fail(r, ex_.InterruptStatus(*why, r.kind));
    return std::nullopt;
  }

  // Runs one phase; sets `*empty` when a CLOSE grasped nothing or the object fell out of the
  // jaws during LIFT.
  absl::Status RunPhase(int index, const Phase& phase, bool* empty) {
    PhaseReport r;
    r.phase_index = index;
    r.kind = phase.kind;
    r.event = PhaseReport::Event::kStarted;
    Report(r);
    r.event = PhaseReport::Event::kFinished;
    result_.phases_run.push_back(phase.kind);
    running_ = phase.kind;
    running_guarded_ = phase.guarded;
    phase_min_finger_ = state_.finger_position_m;
    phase_sensed_empty_ = false;
    return phase.is_gripper_phase() ? RunGripperPhase(r, phase, empty)
                                    : RunMotionPhase(r, phase, empty);
  }

  // Streams the goals, then holds the last one until the arm settles.
  absl::Status RunMotionPhase(PhaseReport& r, const Phase& phase, bool* empty) {
    for (const ArmGoal& goal : phase.goals) {
      ++r.cycles;
      if (auto s = Interrupted(r, Cycle(goal))) return *s;
    }
    const int settle_cycles =
        static_cast<int>(std::ceil(absl::FDivDuration(o_.settle_timeout, period_) - 1e-9));
    int extra = 0;
    while (MaxAbs(state_.position_rad - phase.q_end_rad) > o_.settle_tolerance_rad &&
           extra < settle_cycles) {
      ++extra;
      ++r.cycles;
      if (auto s = Interrupted(r, Cycle(phase.goals.back()))) return *s;
    }
    r.settled = MaxAbs(state_.position_rad - phase.q_end_rad) <= o_.settle_tolerance_rad;
    r.success = true;
    r.detail = r.settled ? "reached"
                         : absl::StrFormat("not settled: %.4f rad from the last goal",
                                           MaxAbs(state_.position_rad - phase.q_end_rad));
    const ExecutionOutcome o = Decide(r, PhaseSignals{});
    // The object fell out while lifting: nothing is left to carry.
    if (o == ExecutionOutcome::kSlippedInLift && state_.finger_position_m <= AtStop()) {
      *empty = true;
    }
    Report(r);
    return absl::OkStatus();
  }

  // Holds the arm and drives the gripper until it arrives, stalls or times out.
  absl::Status RunGripperPhase(PhaseReport& r, const Phase& phase, bool* empty) {
    ArmGoal goal;
    goal.position_rad = phase.q_end_rad;
    goal.gripper = phase.gripper;
    const bool closing = phase.gripper.mode == GripperCommand::Mode::kClose;
    const int max_cycles = std::max(
        1, static_cast<int>(std::ceil(absl::FDivDuration(phase.gripper_timeout, period_) - 1e-9)));
    int still = 0;
    bool arrived = false;
    bool stalled = false;
    double last_finger = state_.finger_position_m;
    while (r.cycles < max_cycles) {
      ++r.cycles;
      if (auto s = Interrupted(r, Cycle(goal))) return *s;
      const double f = state_.finger_position_m;
      arrived = closing ? f <= gripper_.finger_min_m + o_.finger_tolerance_m
                        : f >= gripper_.finger_max_m - o_.finger_tolerance_m;
      const bool quiet = std::abs(state_.finger_velocity_m_s) < o_.stall_velocity_m_s &&
                         std::abs(f - last_finger) < o_.stall_displacement_m;
      still = quiet ? still + 1 : 0;
      last_finger = f;
      if (phase.gripper.mode == GripperCommand::Mode::kHold) break;
      if (arrived) break;
      if (still >= o_.stall_cycles && r.cycles >= o_.min_gripper_cycles) {
        stalled = true;
        break;
      }
    }
    const double f = state_.finger_position_m;
    if (closing) {
      NoteClose(r, f);
      *empty = !r.object_grasped;
    } else {
      r.success = arrived || phase.gripper.mode == GripperCommand::Mode::kHold;
      r.detail = arrived   ? absl::StrFormat("open: fingers at %.4f m", f)
                 : stalled ? absl::StrFormat("blocked: fingers stalled at %.4f m", f)
                           : absl::StrFormat("timed out: fingers at %.4f m", f);
    }
    PhaseSignals signals;
    signals.gripper_arrived = arrived;
    Decide(r, signals);
    Report(r);
    return absl::OkStatus();
  }

  // The end of a CLOSE with the fingers at `f`: what the pads hold from now on.
  void NoteClose(PhaseReport& r, double f) {
    // What the pads now hold is expected to stay in contact through the rest of the plan.
    for (int id : ObjectsBetweenPads(state_)) {
      if (std::find(held_ids_.begin(), held_ids_.end(), id) == held_ids_.end()) {
        held_ids_.push_back(id);
      }
    }
    r.object_grasped = f > AtStop();
    result_.object_grasped = r.object_grasped;
    result_.grasp_finger_position_m = f;
    held_ = r.object_grasped;
    r.success = r.object_grasped;
    r.detail = r.object_grasped ? absl::StrFormat("holding: fingers stalled at %.4f m", f)
                                : absl::StrFormat("closed on nothing: fingers at %.4f m", f);
  }

  Executor& ex_;
  const ExecutorOptions& o_;
  const MotionPlan& plan_;
  const PhaseCallback& on_phase_;
  const RunControl& control_;
  const absl::Duration period_;
  const absl::Time t0_;
  const robot::GripperDescription& gripper_ = robot::Wx250s().gripper;
  absl::Time next_tick_;
  ArmState state_;
  ExecutionResult result_;
  // The guard's context: the running phase, the objects held between the pads (those both
  // pads touch at the start and at the end of each CLOSE), and the stop once it fires.
  PhaseKind running_ = PhaseKind::kUnspecified;
  bool running_guarded_ = true;
  std::vector<int> held_ids_;
  std::optional<MotionStop> stop_;
  // The outcome's context: the gripper's signals over the running phase, whether the pads
  // still hold what CLOSE caught, and the run's outcome so far (the first that is not
  // kCompleted is kept).
  double phase_min_finger_;
  bool phase_sensed_empty_ = false;
  bool held_ = false;
  ExecutionOutcome outcome_ = ExecutionOutcome::kCompleted;
  PhaseKind outcome_phase_ = PhaseKind::kUnspecified;
  std::string outcome_detail_;
};

absl::StatusOr<ExecutionResult> Executor::Run(const MotionPlan& plan, const PhaseCallback& on_phase,
                                              const RunControl& control) {
  RETURN_IF_ERROR(ValidateExecutorOptions(options_));
  {
    absl::MutexLock lock(&mu_);
    if (running_) return absl::FailedPreconditionError("the executor is already running a plan");
    running_ = true;
    stop_requested_ = false;
  }
  struct Done {
    Executor* self;
    ~Done() {
      absl::MutexLock lock(&self->mu_);
      self->running_ = false;
      self->stop_requested_ = false;
    }
  } done{this};

  // Checks before anything moves.
  const absl::Duration period = arm_->control_period();
  if (absl::AbsDuration(period - plan.control_period) > kPeriodTolerance) {
    return absl::FailedPreconditionError(
        absl::StrCat("the plan is sampled every ", absl::FormatDuration(plan.control_period),
                     " but the arm runs every ", absl::FormatDuration(period)));
  }
  if (plan.phases.empty()) return absl::InvalidArgumentError("the plan has no phases");
  {
    JointVector q = plan.q_start_rad;
    for (const Phase& phase : plan.phases) {
      if (MaxAbs(phase.q_start_rad - q) > 1e-6) {
        return absl::FailedPreconditionError(absl::StrCat(
            "phase ", PhaseName(phase.kind), " does not start where the previous one ended"));
      }
      q = phase.q_end_rad;
    }
  }
  const absl::Time t0 = absl::Now();
  if (options_.refuse_if_deadline_too_short && t0 + plan.nominal_duration() > control.deadline) {
    return absl::DeadlineExceededError(
        absl::StrCat("the plan needs ", absl::FormatDuration(plan.nominal_duration()),
                     " but the deadline is in ", absl::FormatDuration(control.deadline - t0)));
  }
  ASSIGN_OR_RETURN(ArmState state, ReadState());
  if (MaxAbs(state.position_rad - plan.q_start_rad) > options_.start_tolerance_rad) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the arm is %.4f rad from the plan's start (tolerance %.4f rad): replan from the present "
        "position",
        MaxAbs(state.position_rad - plan.q_start_rad), options_.start_tolerance_rad));
  }
  PlanRun run(this, plan, on_phase, control, std::move(state), t0);
  return run.Execute();
}

}  // namespace clasp::controller
