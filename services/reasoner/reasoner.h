#pragma once
// The reasoner facade: one call from a perceived scene, a target and an instruction (plus the
// task's feedback memory) to a structured grasp decision. The analytic backend is the embedded
// default; the VLM backend asks an OpenAI-compatible endpoint and falls back to the nearest
// feasible analytic candidate when its replies stay invalid. Every decision, from any backend,
// satisfies every constraint predicate (constraint_predicates.h).
//
// Thread-safe: Reason/ReasonStream are const and may run concurrently.

#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "nlohmann/json.hpp"
#include "services/common/grasp.h"
#include "services/common/vlm/chat_client.h"
#include "services/reasoner/analytic_planner.h"
#include "services/reasoner/feedback_memory.h"
#include "services/reasoner/reasoner_config.h"

namespace clasp::reasoner {

struct ReasonOptions {
  std::optional<absl::Time> deadline;  // DEADLINE_EXCEEDED once passed
  std::function<bool()> cancelled;     // CANCELLED when it returns true
};

// A progress event of ReasonStream.
struct ReasonEvent {
  enum class Kind { kCandidate = 0, kVlmReply = 1 };
  Kind kind = Kind::kCandidate;
  ScoredCandidate candidate;  // kCandidate: one scored analytic candidate
  int vlm_attempt = 0;        // kVlmReply: 1-based ask number
  std::string vlm_reply;      // kVlmReply: the raw reply text
  std::string violations;     // kVlmReply: why it was rejected ("" = accepted)
};
// Returning false cancels the reasoning (CANCELLED).
using ReasonCallback = std::function<bool(const ReasonEvent&)>;

class Reasoner {
 public:
  // INVALID_ARGUMENT (naming the field) for an invalid config.
  static absl::StatusOr<std::unique_ptr<Reasoner>> Create(const ReasonerConfig& config);

  // The decision for `target_id` in `scene`. `instruction` may name a destination zone;
  // `memory` holds this task's failed attempts (a correction of the latest one is applied by the
  // heuristic H; grasps near failed ones are not repeated). Errors: INVALID_ARGUMENT for an
  // empty scene ("scene.objects"), an unknown target ("target_id"), bad masks/camera/images;
  // FAILED_PRECONDITION when no grasp on the target is feasible; DEADLINE_EXCEEDED; CANCELLED;
  // VLM transport errors (UNAVAILABLE, ...) only when vlm.fallback_on_unavailable is false.
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const std::string& instruction, const FeedbackMemory& memory,
                                       const ReasonOptions& options = {}) const;

  // As Reason, calling `on_event` for every scored candidate (analytic) or VLM reply as it is
  // evaluated, before returning the decision.
  absl::StatusOr<GraspDecision> ReasonStream(const Scene& scene, int target_id,
                                             const std::string& instruction,
                                             const FeedbackMemory& memory,
                                             const ReasonOptions& options,
                                             const ReasonCallback& on_event) const;

  // The chat messages the VLM backend sends first (system contract + user text and image).
  absl::StatusOr<nlohmann::json> BuildVlmMessages(const Scene& scene, int target_id,
                                                  const std::string& instruction,
                                                  const FeedbackMemory& memory) const;

  const ReasonerConfig& config() const { return config_; }
  // HTTP requests sent to the VLM endpoint so far.
  int vlm_requests_sent() const { return client_ ? client_->requests_sent() : 0; }

 private:
  explicit Reasoner(const ReasonerConfig& config);
  absl::StatusOr<GraspDecision> ReasonVlm(const TargetView& view, const std::string& instruction,
                                          const FeedbackMemory& memory, const PlanRequest& request,
                                          const ReasonOptions& options,
                                          const ReasonCallback& on_event) const;

  ReasonerConfig config_;
  std::unique_ptr<vlm::ChatClient> client_;
};

// The system prompt of the VLM backend: the JSON contract and the gripper limits.
std::string VlmSystemPrompt(const ReasonerConfig& config);
// The perception prior P as text: one line per instance with class, score, centroid, box,
// principal axis, size and width profile; then the zones.
std::string PerceptionPriorText(const Scene& scene);

}  // namespace clasp::reasoner
