#include "services/controller/executor.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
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

  const robot::GripperDescription& gripper = robot::Wx250s().gripper;
  ExecutionResult result;
  absl::Time next_tick = absl::Now();
  // The guard's context: the running phase, the objects held between the pads (those both
  // pads touch at the start and at the end of each CLOSE), and the stop once it fires.
  PhaseKind running = PhaseKind::kUnspecified;
  bool running_guarded = true;
  std::vector<int> held_ids = ObjectsBetweenPads(state);
  std::optional<MotionStop> stop;

  // One control cycle: write, wait for the period, read back, check the guard.
  auto cycle = [&](const ArmGoal& goal) -> absl::StatusOr<Interrupt> {
    if (Interrupt why = Poll(control); why != Interrupt::kNone) return why;
    ArmGoal guarded = goal;
    guarded.stop_on_contact = options_.guard_motion && running_guarded;
    ASSIGN_OR_RETURN(Interrupt why, Write(guarded));
    if (why != Interrupt::kNone) return why;
    ++result.cycles;
    if (options_.pacing == ExecutorOptions::Pacing::kRealTime) {
      next_tick = std::max(next_tick + period, absl::Now() - period);
      WaitUntil(std::min(next_tick, control.deadline), control.cancel);
    }
    const ArmState previous = state;
    ASSIGN_OR_RETURN(state, ReadState());
    // Gripper phases hold the arm still: the pads squeezing (even a flat object pinned on
    // the table) load it, and there is no motion to stop.
    const bool arm_moving = running != PhaseKind::kOpen && running != PhaseKind::kClose &&
                            running != PhaseKind::kRelease;
    if (options_.guard_motion && running_guarded && arm_moving) {
      stop = CheckMotionGuard(state, previous, running, held_ids, options_.pad_contact_min_force_n);
      if (stop) return Interrupt::kGuard;
    }
    return Poll(control);
  };

  auto report = [&](PhaseReport r) {
    r.state = state;
    if (on_phase) on_phase(r);
  };

  // Runs one phase; returns false in `*empty` when a CLOSE grasped nothing.
  auto run_phase = [&](int index, const Phase& phase, bool* empty) -> absl::Status {
    PhaseReport r;
    r.phase_index = index;
    r.kind = phase.kind;
    r.event = PhaseReport::Event::kStarted;
    report(r);
    r.event = PhaseReport::Event::kFinished;
    result.phases_run.push_back(phase.kind);
    running = phase.kind;
    running_guarded = phase.guarded;

    // A failure report, then the status.
    auto fail = [&](absl::Status s) {
      r.success = false;
      r.detail = std::string(s.message());
      report(r);
      return s;
    };
    auto interrupted = [&](const absl::StatusOr<Interrupt>& why) -> std::optional<absl::Status> {
      if (!why.ok()) {
        // An arm error: try to halt, keep the original error (noting a failed halt).
        absl::Status halt;
        {
          absl::MutexLock lock(&arm_mu_);
          halt = arm_->Halt();
        }
        absl::Status error = Prefixed(phase.kind, why.status());
        if (!halt.ok()) {
          error = absl::Status(
              error.code(), absl::StrCat(error.message(), " (halt failed: ", halt.message(), ")"));
        }
        return fail(error);
      }
      if (*why == Interrupt::kGuard) {
        // Halted by InterruptStatus; the status names what the arm felt.
        const absl::Status halted = InterruptStatus(*why, phase.kind);
        r.stop = stop;
        return fail(absl::AbortedError(absl::StrCat(DescribeMotionStop(*stop), halted.message())));
      }
      if (*why != Interrupt::kNone) return fail(InterruptStatus(*why, phase.kind));
      return std::nullopt;
    };

    if (!phase.is_gripper_phase()) {
      // Stream the goals, then hold the last one until the arm settles.
      for (const ArmGoal& goal : phase.goals) {
        ++r.cycles;
        if (auto s = interrupted(cycle(goal))) return *s;
      }
      const int settle_cycles =
          static_cast<int>(std::ceil(absl::FDivDuration(options_.settle_timeout, period) - 1e-9));
      int extra = 0;
      while (MaxAbs(state.position_rad - phase.q_end_rad) > options_.settle_tolerance_rad &&
             extra < settle_cycles) {
        ++extra;
        ++r.cycles;
        if (auto s = interrupted(cycle(phase.goals.back()))) return *s;
      }
      r.settled = MaxAbs(state.position_rad - phase.q_end_rad) <= options_.settle_tolerance_rad;
      r.success = true;
      r.detail = r.settled ? "reached"
                           : absl::StrFormat("not settled: %.4f rad from the last goal",
                                             MaxAbs(state.position_rad - phase.q_end_rad));
      report(r);
      return absl::OkStatus();
    }

    // Gripper phase: hold the arm, drive the gripper until it arrives, stalls or times out.
    ArmGoal goal;
    goal.position_rad = phase.q_end_rad;
    goal.gripper = phase.gripper;
    const bool closing = phase.gripper.mode == GripperCommand::Mode::kClose;
    const int max_cycles = std::max(
        1, static_cast<int>(std::ceil(absl::FDivDuration(phase.gripper_timeout, period) - 1e-9)));
    int still = 0;
    bool arrived = false;
    bool stalled = false;
    double last_finger = state.finger_position_m;
    while (r.cycles < max_cycles) {
      ++r.cycles;
      if (auto s = interrupted(cycle(goal))) return *s;
      const double f = state.finger_position_m;
      arrived = closing ? f <= gripper.finger_min_m + options_.finger_tolerance_m
                        : f >= gripper.finger_max_m - options_.finger_tolerance_m;
      const bool quiet = std::abs(state.finger_velocity_m_s) < options_.stall_velocity_m_s &&
                         std::abs(f - last_finger) < options_.stall_displacement_m;
      still = quiet ? still + 1 : 0;
      last_finger = f;
      if (phase.gripper.mode == GripperCommand::Mode::kHold) break;
      if (arrived) break;
      if (still >= options_.stall_cycles && r.cycles >= options_.min_gripper_cycles) {
        stalled = true;
        break;
      }
    }
    const double f = state.finger_position_m;
    if (closing) {
      // What the pads now hold is expected to stay in contact through the rest of the plan.
      for (int id : ObjectsBetweenPads(state)) {
        if (std::find(held_ids.begin(), held_ids.end(), id) == held_ids.end()) {
          held_ids.push_back(id);
        }
      }
      r.object_grasped = f > gripper.finger_min_m + options_.empty_grasp_margin_m;
      result.object_grasped = r.object_grasped;
      result.grasp_finger_position_m = f;
      *empty = !r.object_grasped;
      r.success = r.object_grasped;
      r.detail = r.object_grasped ? absl::StrFormat("holding: fingers stalled at %.4f m", f)
                                  : absl::StrFormat("closed on nothing: fingers at %.4f m", f);
    } else {
      r.success = arrived || phase.gripper.mode == GripperCommand::Mode::kHold;
      r.detail = arrived   ? absl::StrFormat("open: fingers at %.4f m", f)
                 : stalled ? absl::StrFormat("blocked: fingers stalled at %.4f m", f)
                           : absl::StrFormat("timed out: fingers at %.4f m", f);
    }
    report(r);
    return absl::OkStatus();
  };

  for (int i = 0; i < static_cast<int>(plan.phases.size()); ++i) {
    const Phase& phase = plan.phases[i];
    if (phase.kind == PhaseKind::kRelease) {
      result.object_held_at_release =
          state.finger_position_m > gripper.finger_min_m + options_.empty_grasp_margin_m;
    }
    bool empty = false;
    RETURN_IF_ERROR(run_phase(i, phase, &empty));
    if (empty && options_.abort_on_empty_grasp) {
      // Finish the lift (the phase after CLOSE), then the recovery phases.
      int next = i + 1;
      if (next < static_cast<int>(plan.phases.size())) {
        bool unused = false;
        RETURN_IF_ERROR(run_phase(next, plan.phases[next], &unused));
      }
      for (size_t k = 0; k < plan.on_empty_grasp.size(); ++k) {
        bool unused = false;
        RETURN_IF_ERROR(
            run_phase(static_cast<int>(plan.phases.size() + k), plan.on_empty_grasp[k], &unused));
      }
      result.completed = false;
      result.elapsed = absl::Now() - t0;
      result.final_state = state;
      return result;
    }
  }
  result.completed = true;
  result.elapsed = absl::Now() - t0;
  result.final_state = state;
  return result;
}

}  // namespace clasp::controller
