#pragma once
// FakeArm: an ideal arm for unit tests. Each WriteGoal moves the joints to the goal (or a
// fraction of the way, to model lag) as if one control period had passed, and moves the
// fingers toward open/closed at a fixed speed; closing stops (stalls) on a scripted object.
// Records every goal and every Halt. What the arm feels (contacts, stalls, a guard stop) can be
// scripted per goal. Thread-safe.

#include <array>
#include <optional>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "services/controller/arm.h"

namespace clasp::controller::testing {

class FakeArm : public Arm {
 public:
  struct Options {
    absl::Duration control_period = absl::Milliseconds(200);
    robot::JointVector initial_position_rad = robot::Wx250s().sleep_pose_rad;
    double initial_finger_m = 0.015;  // closed
    double finger_speed_m_s = 0.05;
    // Fraction of the remaining distance to the goal covered per cycle (1 = ideal tracking).
    double tracking_fraction = 1.0;
  };

  // What the arm feels after a goal: copied into the state that ReadState reports.
  struct Feel {
    std::vector<ArmContact> contacts;
    std::array<bool, robot::kNumArmJoints> stalled{};
    robot::JointVector effort_n_m = robot::JointVector::Zero();
    // As a backend whose guard fired: the joints also stay where they were (the goal of
    // that cycle is not tracked) when the goal asked for a guard.
    bool contact_stop = false;
  };

  FakeArm();
  explicit FakeArm(Options options);

  // From goal `goal_index` (0-based, counting all goals) on, the state reports `feel`, until a
  // later scripted index replaces it. Before the first scripted index it feels nothing.
  void FeelFromGoal(int goal_index, Feel feel);

  // Scripts the gripper: closing stalls at half the object's width (nullopt: no object).
  void SetObjectWidth(std::optional<double> width_m);
  // The object slips out after this many more goals (the fingers then close fully).
  void DropObjectAfterGoals(int goals);
  // The goal with this index (0-based, counting all goals) fails with `status`.
  void FailWriteAt(int goal_index, absl::Status status);

  // Records.
  std::vector<ArmGoal> goals() const;
  int num_goals() const;
  int halt_count() const;
  // Number of goals written before each Halt, and when each Halt happened.
  std::vector<int> goals_at_halt() const;
  std::vector<absl::Time> halt_times() const;
  // Blocks until at least n goals were written or the timeout passes; true if reached.
  bool WaitForGoals(int n, absl::Duration timeout) const;
  ArmState state() const;

  // Arm.
  absl::Status Connect() override;
  absl::StatusOr<ArmState> ReadState() override;
  absl::Status WriteGoal(const ArmGoal& goal) override;
  absl::Status Halt() override;
  absl::Status Release() override;
  absl::Duration control_period() const override { return options_.control_period; }

 private:
  const Options options_;
  mutable absl::Mutex mu_;
  ArmState state_ ABSL_GUARDED_BY(mu_);
  std::optional<double> object_width_m_ ABSL_GUARDED_BY(mu_);
  int drop_after_ ABSL_GUARDED_BY(mu_) = -1;
  int fail_at_ ABSL_GUARDED_BY(mu_) = -1;
  absl::Status fail_status_ ABSL_GUARDED_BY(mu_);
  std::vector<ArmGoal> goals_ ABSL_GUARDED_BY(mu_);
  std::vector<int> goals_at_halt_ ABSL_GUARDED_BY(mu_);
  std::vector<absl::Time> halt_times_ ABSL_GUARDED_BY(mu_);
  std::vector<std::pair<int, Feel>> feels_ ABSL_GUARDED_BY(mu_);  // by goal index
};

}  // namespace clasp::controller::testing
