#include "tests/controller/fake_arm.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace clasp::controller::testing {

FakeArm::FakeArm() : FakeArm(Options{}) {}

FakeArm::FakeArm(Options options) : options_(options) {
  state_.position_rad = options_.initial_position_rad;
  state_.finger_position_m = options_.initial_finger_m;
  state_.torque_enabled = true;
  state_.stamp = absl::Now();
}

void FakeArm::SetObjectWidth(std::optional<double> width_m) {
  absl::MutexLock lock(&mu_);
  object_width_m_ = width_m;
}

void FakeArm::FeelFromGoal(int goal_index, Feel feel) {
  absl::MutexLock lock(&mu_);
  feels_.emplace_back(goal_index, std::move(feel));
  std::sort(feels_.begin(), feels_.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
}

void FakeArm::DropObjectAfterGoals(int goals) {
  absl::MutexLock lock(&mu_);
  drop_after_ = static_cast<int>(goals_.size()) + goals;
}

void FakeArm::FailWriteAt(int goal_index, absl::Status status) {
  absl::MutexLock lock(&mu_);
  fail_at_ = goal_index;
  fail_status_ = std::move(status);
}

std::vector<ArmGoal> FakeArm::goals() const {
  absl::MutexLock lock(&mu_);
  return goals_;
}

int FakeArm::num_goals() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(goals_.size());
}

int FakeArm::halt_count() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(goals_at_halt_.size());
}

std::vector<int> FakeArm::goals_at_halt() const {
  absl::MutexLock lock(&mu_);
  return goals_at_halt_;
}

std::vector<absl::Time> FakeArm::halt_times() const {
  absl::MutexLock lock(&mu_);
  return halt_times_;
}

bool FakeArm::WaitForGoals(int n, absl::Duration timeout) const {
  absl::MutexLock lock(&mu_);
  auto reached = [this, n]() ABSL_SHARED_LOCKS_REQUIRED(mu_) {
    return static_cast<int>(goals_.size()) >= n;
  };
  return mu_.AwaitWithTimeout(absl::Condition(&reached), timeout);
}

ArmState FakeArm::state() const {
  absl::MutexLock lock(&mu_);
  return state_;
}

absl::Status FakeArm::Connect() { return absl::OkStatus(); }

absl::StatusOr<ArmState> FakeArm::ReadState() {
  absl::MutexLock lock(&mu_);
  state_.stamp = absl::Now();
  return state_;
}

absl::Status FakeArm::WriteGoal(const ArmGoal& goal) {
  absl::MutexLock lock(&mu_);
  if (!goal.position_rad.allFinite()) return absl::InvalidArgumentError("goal: not finite");
  if (fail_at_ == static_cast<int>(goals_.size())) return fail_status_;
  goals_.push_back(goal);
  if (drop_after_ >= 0 && static_cast<int>(goals_.size()) >= drop_after_) {
    object_width_m_.reset();
  }
  // What the arm feels in this cycle (the last scripted feel at or before this goal).
  const int index = static_cast<int>(goals_.size()) - 1;
  const Feel* feel = nullptr;
  for (const auto& [from, f] : feels_) {
    if (from <= index) feel = &f;
  }
  state_.contacts = feel ? feel->contacts : std::vector<ArmContact>{};
  state_.stalled = feel ? feel->stalled : std::array<bool, robot::kNumArmJoints>{};
  state_.effort_n_m = feel ? feel->effort_n_m : robot::JointVector::Zero();
  state_.contact_stop = feel != nullptr && feel->contact_stop && goal.stop_on_contact;
  // Joints: move toward the goal as if one control period passed (a guard stop holds them).
  const double dt = absl::ToDoubleSeconds(options_.control_period);
  const robot::JointVector before = state_.position_rad;
  const double tracking = state_.contact_stop ? 0.0 : options_.tracking_fraction;
  state_.position_rad += tracking * (goal.position_rad - before);
  state_.velocity_rad_s = (state_.position_rad - before) / dt;
  // Fingers: toward the end of travel, stopping on the object when closing.
  const robot::GripperDescription& g = robot::Wx250s().gripper;
  const double f0 = state_.finger_position_m;
  const double step = options_.finger_speed_m_s * dt;
  double f = f0;
  switch (goal.gripper.mode) {
    case GripperCommand::Mode::kOpen:
      f = std::min(g.finger_max_m, f0 + step);
      break;
    case GripperCommand::Mode::kClose: {
      const double stop =
          object_width_m_ ? std::max(g.finger_min_m, 0.5 * *object_width_m_) : g.finger_min_m;
      f = f0 > stop ? std::max(stop, f0 - step) : f0;
      break;
    }
    case GripperCommand::Mode::kHold:
      break;
  }
  state_.finger_position_m = f;
  state_.finger_velocity_m_s = (f - f0) / dt;
  return absl::OkStatus();
}

absl::Status FakeArm::Halt() {
  absl::MutexLock lock(&mu_);
  state_.velocity_rad_s.setZero();
  state_.finger_velocity_m_s = 0.0;
  goals_at_halt_.push_back(static_cast<int>(goals_.size()));
  halt_times_.push_back(absl::Now());
  return absl::OkStatus();
}

absl::Status FakeArm::Release() {
  absl::MutexLock lock(&mu_);
  state_.torque_enabled = false;
  return absl::OkStatus();
}

}  // namespace clasp::controller::testing
