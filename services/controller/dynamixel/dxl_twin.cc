#include "services/controller/dynamixel/dxl_twin.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "services/common/status_macros.h"

namespace clasp::dynamixel {

DxlTwin::DxlTwin(EmulatorServer* emulator, controller::Arm* follower, TwinOptions options)
    : emulator_(emulator), follower_(follower), options_(options) {}

DxlTwin::~DxlTwin() { Stop(); }

absl::Status DxlTwin::Sync() {
  RETURN_IF_ERROR(follower_->Connect());
  ASSIGN_OR_RETURN(const controller::ArmState state, follower_->ReadState());
  std::array<double, 6> q{};
  for (int j = 0; j < 6; ++j) q[j] = state.position_rad[j];
  emulator_->WithMutableEmulator([&](Wx250sBusEmulator& e) { e.SetJointAnglesRad(q); });
  std::lock_guard<std::mutex> lock(mu_);
  state_ = state;
  return absl::OkStatus();
}

absl::Status DxlTwin::Step() {
  std::array<double, 6> q{};
  int pwm = 0;
  emulator_->WithMutableEmulator([&](Wx250sBusEmulator& e) {
    q = e.JointAnglesRad();
    pwm = e.GripperPwm();
  });
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (pwm == 0) pwm = latched_pwm_;
    latched_pwm_ = 0;
  }
  controller::ArmGoal goal;
  for (int j = 0; j < 6; ++j) goal.position_rad[j] = q[j];
  // The driver closes with negative PWM (squeeze ∝ |PWM|), opens with positive, 0 holds.
  if (pwm < 0) {
    goal.gripper.mode = controller::GripperCommand::Mode::kClose;
    goal.gripper.effort_fraction =
        std::clamp(static_cast<double>(std::abs(pwm) - options_.pwm_min) /
                       std::max(1, options_.pwm_max - options_.pwm_min),
                   0.05, 1.0);
  } else if (pwm > 0) {
    goal.gripper.mode = controller::GripperCommand::Mode::kOpen;
  } else {
    goal.gripper.mode = controller::GripperCommand::Mode::kHold;
  }
  RETURN_IF_ERROR(follower_->WriteGoal(goal));
  ASSIGN_OR_RETURN(const controller::ArmState state, follower_->ReadState());
  // Closing on an object in the simulation: the emulated fingers stop where the simulated
  // ones did. Opening clears it.
  bool pads_on_object = false;
  for (const controller::ArmContact& c : state.contacts) {
    pads_on_object |= c.is_finger_pad() && c.other_object_id != 0;
  }
  emulator_->WithMutableEmulator([&](Wx250sBusEmulator& e) {
    if (pwm < 0 && pads_on_object) {
      e.SetGripperObstacleWidth(2.0 * state.finger_position_m);
    } else if (pwm > 0) {
      e.SetGripperObstacleWidth(0.0);
    }
  });
  std::lock_guard<std::mutex> lock(mu_);
  state_ = state;
  ++steps_;
  return absl::OkStatus();
}

void DxlTwin::SampleGripper() {
  int pwm = 0;
  emulator_->WithMutableEmulator([&](Wx250sBusEmulator& e) { pwm = e.GripperPwm(); });
  if (pwm == 0) return;
  std::lock_guard<std::mutex> lock(mu_);
  latched_pwm_ = pwm;
}

void DxlTwin::Start() {
  if (thread_.joinable()) return;
  stop_ = false;
  thread_ = std::thread([this] {
    absl::Time next = absl::Now();
    while (!stop_) {
      absl::Status s = Step();
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (!s.ok()) last_error_ = s;
      }
      next += options_.period;
      if (next <= absl::Now()) next = absl::Now();  // behind (a loaded machine): no catch-up
      // Until the next step, watch the gripper's PWM (see TwinOptions::gripper_sample_period).
      while (!stop_) {
        const absl::Time now = absl::Now();
        if (now >= next) break;
        absl::SleepFor(std::min(next - now, options_.gripper_sample_period));
        SampleGripper();
      }
    }
  });
}

void DxlTwin::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

absl::Status DxlTwin::last_error() const {
  std::lock_guard<std::mutex> lock(mu_);
  return last_error_;
}

controller::ArmState DxlTwin::follower_state() const {
  std::lock_guard<std::mutex> lock(mu_);
  return state_;
}

}  // namespace clasp::dynamixel
