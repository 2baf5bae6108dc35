#pragma once
// SerializedArm: wraps any Arm so that calls from several threads (a running motion, a
// Stop or a GetJointState from another client) reach the backend one at a time.

#include <memory>
#include <mutex>

#include "services/controller/arm.h"

namespace clasp::controller {

class SerializedArm final : public Arm {
 public:
  explicit SerializedArm(std::unique_ptr<Arm> inner) : inner_(std::move(inner)) {}

  absl::Status Connect() override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->Connect();
  }
  absl::StatusOr<ArmState> ReadState() override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->ReadState();
  }
  absl::Status WriteGoal(const ArmGoal& goal) override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->WriteGoal(goal);
  }
  absl::Status Halt() override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->Halt();
  }
  absl::Status Release() override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->Release();
  }
  absl::Duration control_period() const override { return inner_->control_period(); }
  absl::StatusOr<ArmHealth> ReadHealth() override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->ReadHealth();
  }
  absl::StatusOr<std::vector<int>> RebootServo(int servo_id) override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->RebootServo(servo_id);
  }
  absl::Status Reconnect() override {
    std::lock_guard<std::mutex> lock(mu_);
    return inner_->Reconnect();
  }

 private:
  std::mutex mu_;
  std::unique_ptr<Arm> inner_;
};

}  // namespace clasp::controller
