#pragma once
// DxlTwin: a digital twin of the real arm for CI. It couples the servo emulator to another
// arm backend (the simulator's, SimArm): every period the emulated servos' joint angles and
// gripper PWM become the follower's goal, so the simulated arm moves as the emulated servos
// do, while the emulator still answers the bus for DynamixelArm (the real driver). Back from
// the follower: when its finger pads close on an object, the emulated gripper stops at that
// width (the driver's grasp sensing sees it). The follower's own physics (ODE) decides whether
// the grasp holds.
//
// Timing: the follower steps once per period (SimArm: 0.2 s of simulated time per step), paced
// in wall time, so the simulated arm trails the emulated servos by up to one period.

#include <array>
#include <atomic>
#include <cstdint>
#include <mutex>
#include <thread>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "services/controller/arm.h"
#include "services/controller/dynamixel/dxl_emulator.h"

namespace clasp::dynamixel {

struct TwinOptions {
  absl::Duration period = absl::Milliseconds(200);  // SimArm's step
  // Gripper PWM magnitudes mapped to the follower's effort fraction: |PWM| = pwm_min → 0,
  // pwm_max → 1 (DynamixelArmOptions' close_pwm_min / close_pwm_max).
  int pwm_min = 150;
  int pwm_max = 350;
  // How often the thread (Start) samples the gripper's Goal PWM between steps. The driver
  // opens with a positive PWM only until its fingers reach the open end, then writes 0 (hold):
  // on the emulator that can take less than one period, so a step that read the PWM only at
  // its own instant could miss the release and leave the simulated object held.
  absl::Duration gripper_sample_period = absl::Milliseconds(10);
};

class DxlTwin {
 public:
  // Neither is owned; both must outlive the twin.
  DxlTwin(EmulatorServer* emulator, controller::Arm* follower, TwinOptions options = {});
  ~DxlTwin();
  DxlTwin(const DxlTwin&) = delete;
  DxlTwin& operator=(const DxlTwin&) = delete;

  // Connects the follower and puts the emulated servos at its present pose (before the driver
  // connects, so that both start where the simulated arm is).
  absl::Status Sync();
  // One coupling step: emulator → follower goal, follower state → emulated gripper stop. The
  // gripper command is the PWM now, or, when that is 0 (hold), the last non-zero PWM sampled
  // since the previous step (SampleGripper), so a brief open or close still reaches the
  // follower.
  absl::Status Step();
  // Notes the gripper's Goal PWM if it is non-zero (Start calls it every
  // gripper_sample_period).
  void SampleGripper();
  // Steps every period on a thread until Stop() (idempotent). A failed step is kept
  // (last_error) and retried next period.
  void Start();
  void Stop();

  int64_t steps() const { return steps_; }
  absl::Status last_error() const;
  // The follower's state after the last step.
  controller::ArmState follower_state() const;

 private:
  EmulatorServer* emulator_;
  controller::Arm* follower_;
  TwinOptions options_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::atomic<int64_t> steps_{0};
  mutable std::mutex mu_;
  absl::Status last_error_;
  controller::ArmState state_;
  int latched_pwm_ = 0;  // guarded by mu_: last non-zero Goal PWM since the last step
};

}  // namespace clasp::dynamixel
