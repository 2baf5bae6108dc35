#include "services/coordinator/modelled_latency.h"

#include <memory>
#include <mutex>
#include <random>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"

namespace clasp::coordinator {
namespace {

// Draws the waits; shared by a robot's reasoner and judger.
class Delay {
 public:
  explicit Delay(const ModelledLatency& latency) : latency_(latency), rng_(latency.seed) {}

  // OK after the wait; CANCELLED or DEADLINE_EXCEEDED if either comes first.
  absl::Status Wait(const char* stage, absl::Time deadline, const CancelToken& cancel) {
    absl::Duration wait;
    {
      std::lock_guard<std::mutex> lock(mu_);
      std::uniform_real_distribution<double> u(absl::ToDoubleSeconds(latency_.lo),
                                               absl::ToDoubleSeconds(latency_.hi));
      wait = absl::Seconds(u(rng_));
    }
    const absl::Duration left = deadline - absl::Now();
    if (!cancel.SleepFor(std::min(wait, std::max(left, absl::ZeroDuration())))) {
      return absl::CancelledError(absl::StrCat(stage, ": cancelled"));
    }
    if (wait > left) {
      return absl::DeadlineExceededError(absl::StrCat(stage, ": modelled latency past deadline"));
    }
    return absl::OkStatus();
  }

 private:
  const ModelledLatency latency_;
  std::mutex mu_;
  std::mt19937_64 rng_;
};

class DelayedReasoner final : public Reasoner {
 public:
  DelayedReasoner(std::shared_ptr<Reasoner> inner, std::shared_ptr<Delay> delay)
      : inner_(std::move(inner)), delay_(std::move(delay)) {}
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const std::string& instruction,
                                       const FeedbackMemory& memory, absl::Time deadline,
                                       const CancelToken& cancel) override {
    if (absl::Status s = delay_->Wait("reasoner", deadline, cancel); !s.ok()) return s;
    return inner_->Reason(scene, target_id, instruction, memory, deadline, cancel);
  }

 private:
  std::shared_ptr<Reasoner> inner_;
  std::shared_ptr<Delay> delay_;
};

class DelayedJudger final : public Judger {
 public:
  DelayedJudger(std::shared_ptr<Judger> inner, std::shared_ptr<Delay> delay)
      : inner_(std::move(inner)), delay_(std::move(delay)) {}
  absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after,
                                  const GraspDecision& decision, double final_finger_opening_m,
                                  const std::vector<Zone>& zones, absl::Time deadline,
                                  const CancelToken& cancel) override {
    if (absl::Status s = delay_->Wait("judger", deadline, cancel); !s.ok()) return s;
    return inner_->Judge(before, after, decision, final_finger_opening_m, zones, deadline,
                         cancel);
  }
  absl::StatusOr<Judgement> JudgeExecution(const Scene& before, const Scene& after,
                                           const GraspDecision& decision,
                                           const ExecutionEvidence& execution,
                                           const std::vector<Zone>& zones, absl::Time deadline,
                                           const CancelToken& cancel) override {
    if (absl::Status s = delay_->Wait("judger", deadline, cancel); !s.ok()) return s;
    return inner_->JudgeExecution(before, after, decision, execution, zones, deadline, cancel);
  }

 private:
  std::shared_ptr<Judger> inner_;
  std::shared_ptr<Delay> delay_;
};

}  // namespace

absl::StatusOr<std::optional<ModelledLatency>> ParseModelledLatency(const std::string& value,
                                                                    const std::string& flag_name) {
  if (value.empty()) return std::nullopt;
  const std::vector<std::string> parts = absl::StrSplit(value, ',');
  double lo = 0.0, hi = 0.0;
  if (parts.size() != 2 || !absl::SimpleAtod(parts[0], &lo) || !absl::SimpleAtod(parts[1], &hi) ||
      !(lo >= 0.0 && lo <= hi && hi < 3600.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        flag_name, ": expected LO,HI seconds with 0 <= LO <= HI < 3600, got \"", value, "\""));
  }
  return ModelledLatency{absl::Seconds(lo), absl::Seconds(hi)};
}

void AddModelledLatency(RobotStages& stages, const ModelledLatency& latency) {
  auto delay = std::make_shared<Delay>(latency);
  stages.reasoner = std::make_shared<DelayedReasoner>(stages.reasoner, delay);
  stages.judger = std::make_shared<DelayedJudger>(stages.judger, delay);
}

}  // namespace clasp::coordinator
