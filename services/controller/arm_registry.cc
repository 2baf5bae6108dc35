#include "services/controller/arm_registry.h"

#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace clasp::controller {

// One arm: its backend, the lock held for the length of a motion, and the motion controller
// of the running motion (for Stop).
struct ArmRegistry::Slot {
  std::unique_ptr<Arm> arm;
  absl::Time last_used;  // guarded by ArmRegistry::mu_
  std::mutex run_mu;     // held for the length of one motion
  std::mutex active_mu;  // guards `active`
  MotionController* active = nullptr;
};

Arm& ArmRegistry::Lease::arm() const { return *slot_->arm; }

ArmRegistry::ArmRegistry(ArmFactory factory, ArmRegistryOptions options)
    : factory_(std::move(factory)), options_(std::move(options)) {}

ArmRegistry::~ArmRegistry() {
  std::lock_guard<std::mutex> lock(mu_);
  for (auto& [id, slot] : slots_) slot->arm->Release().IgnoreError();
}

absl::StatusOr<ArmRegistry::Lease> ArmRegistry::Acquire(const std::string& session_id) {
  const std::string id = session_id.empty() ? options_.default_session : session_id;
  if (id.size() > kMaxSessionIdBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("sim_session_id: ", id.size(), " bytes, at most ", kMaxSessionIdBytes));
  }
  // Released after the lock: releasing a simulated arm closes its stream, which takes a while.
  std::vector<std::shared_ptr<Slot>> idle;
  absl::StatusOr<Lease> found;
  {
    std::lock_guard<std::mutex> lock(mu_);
    const absl::Time now = options_.clock();
    if (options_.arm_idle_timeout > absl::ZeroDuration()) {
      // Only slots no lease holds (a running motion holds its slot).
      for (auto it = slots_.begin(); it != slots_.end();) {
        if (it->first != id && it->second.use_count() == 1 &&
            now - it->second->last_used > options_.arm_idle_timeout) {
          idle.push_back(std::move(it->second));
          it = slots_.erase(it);
        } else {
          ++it;
        }
      }
    }
    if (auto it = slots_.find(id); it != slots_.end()) {
      found = Lease(it->second);
    } else if (absl::StatusOr<std::unique_ptr<Arm>> arm = factory_(id); arm.ok()) {
      auto slot = std::make_shared<Slot>();
      slot->arm = std::move(arm).value();
      slots_[id] = slot;
      found = Lease(std::move(slot));
    } else {
      found = arm.status();
    }
    if (found.ok()) found->slot_->last_used = now;
  }
  for (const std::shared_ptr<Slot>& slot : idle) slot->arm->Release().IgnoreError();
  return found;
}

absl::StatusOr<ExecutionResult> ArmRegistry::RunMotion(const Lease& lease,
                                                       const PlannerConfig& planner,
                                                       const RunControl& control,
                                                       const Motion& motion) {
  Slot& slot = *lease.slot_;
  std::unique_lock<std::mutex> run(slot.run_mu, std::try_to_lock);
  if (!run.owns_lock()) {
    return absl::FailedPreconditionError("the arm is busy with another motion");
  }
  MotionController controller(slot.arm.get(), planner, options_.executor);
  {
    std::lock_guard<std::mutex> lock(slot.active_mu);
    slot.active = &controller;
  }
  absl::StatusOr<ExecutionResult> result = motion(controller, control);
  {
    std::lock_guard<std::mutex> lock(slot.active_mu);
    slot.active = nullptr;
  }
  return result;
}

absl::Status ArmRegistry::Stop(const Lease& lease) {
  Slot& slot = *lease.slot_;
  std::lock_guard<std::mutex> lock(slot.active_mu);
  return slot.active != nullptr ? slot.active->Stop() : slot.arm->Halt();
}

std::size_t ArmRegistry::size() const {
  std::lock_guard<std::mutex> lock(mu_);
  return slots_.size();
}

}  // namespace clasp::controller
