#include "services/reasoner/reasoner.h"

#include <numbers>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/status_macros.h"
#include "services/common/vlm/image_data_url.h"
#include "services/reasoner/constraint_predicates.h"
#include "services/reasoner/decision_json.h"

namespace clasp::reasoner {
namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// The plan request shared by both backends: memory of failed grasps, the latest correction.
PlanRequest MakeRequest(const TargetView& view, const std::string& instruction,
                        const FeedbackMemory& memory, const ReasonerConfig& config,
                        const ReasonOptions& options, const ReasonCallback& on_event) {
  PlanRequest req;
  req.instruction = instruction;
  req.deadline = options.deadline;
  req.cancelled = options.cancelled;
  const std::vector<const FailedAttempt*> attempts = memory.AttemptsFor(view);
  for (const FailedAttempt* a : attempts) {
    for (const ImageGrasp& g : FeedbackMemory::MapInto(*a, view)) req.forbidden.push_back(g);
  }
  if (!attempts.empty() && attempts.back()->judgement.verdict == Verdict::kAdjustmentNeeded) {
    req.bias = CorrectedPose(*attempts.back(), view, config.heuristic);
  }
  if (on_event) {
    req.on_candidate = [&on_event](const ScoredCandidate& c) {
      ReasonEvent e;
      e.kind = ReasonEvent::Kind::kCandidate;
      e.candidate = c;
      return on_event(e);
    };
  }
  return req;
}

// PlanAnalytic, and when the memory rules out every candidate, once more without it.
absl::StatusOr<GraspDecision> PlanWithMemory(const TargetView& view, const ReasonerConfig& config,
                                             const PlanRequest& req) {
  auto d = PlanAnalytic(view, config, req);
  if (d.ok() || req.forbidden.empty() ||
      d.status().code() != absl::StatusCode::kFailedPrecondition) {
    return d;
  }
  PlanRequest relaxed = req;
  relaxed.forbidden.clear();
  auto again = PlanAnalytic(view, config, relaxed);
  if (again.ok())
    absl::StrAppend(&again->rationale,
                    "; every other grasp was infeasible, so a "
                    "remembered failed grasp is retried");
  return again;
}

}  // namespace

std::string VlmSystemPrompt(const ReasonerConfig& config) {
  return absl::StrFormat(
      "You are the grasp reasoner of a WidowX 250S arm with a parallel-jaw gripper looking at a "
      "tabletop through the attached image. Choose ONE planar grasp on the requested target as two "
      "contact points p1, p2 in image pixels (u right, v down, origin at the top-left corner).\n"
      "Reply with exactly one JSON object and nothing else (a ```json fence is tolerated):\n"
      "{\"target_id\": int, \"target_class\": string, \"center_px\": [u, v] (midpoint of p1 and "
      "p2), \"angle_rad\": number (direction p1->p2 from +u toward +v, in (-pi/2, pi/2]), "
      "\"width_m\": number (object width between the contacts, metres), \"p1_px\": [u, v], "
      "\"p2_px\": [u, v], \"category\": \"toys\"|\"blocks\"|\"tools\", \"zone\": string, "
      "\"score\": number in [0, 1], \"rationale\": string, \"alternatives\": [{\"p1_px\": [u, v], "
      "\"p2_px\": [u, v]}]}\n"
      "Rules: all numbers finite; both contacts on the target's outline and inside the image; the "
      "centre on the target; width between %.3f and %.3f m; the fingers (%.0f mm wide, %.0f mm "
      "thick) need free table beside both contacts; close roughly along the surface normals "
      "(friction coefficient %.2f); prefer the centre of mass and functional parts (tool "
      "handles, the middle of a banana, the narrow side of blocks).",
      config.gripper.min_object_width_m, config.gripper.max_object_width_m,
      1000 * config.gripper.finger_width_m, 1000 * config.gripper.finger_thickness_m,
      config.gripper.friction_coefficient);
}

std::string PerceptionPriorText(const Scene& scene) {
  std::string out = "Perception prior P (from the geometric pathway):\n";
  for (const ObjectInstance& o : scene.objects) {
    absl::StrAppend(
        &out,
        absl::StrFormat("- id %d: %s (score %.2f), centroid (%.1f, %.1f) px, box [%d, %d, %d, %d], "
                        "principal axis %.0f deg, length %.3f m, width %.3f m, height %.3f m",
                        o.id, ObjectClassName(o.best_class), o.best_score, o.centroid_px.x(),
                        o.centroid_px.y(), o.box.x_px, o.box.y_px, o.box.width_px, o.box.height_px,
                        o.principal_angle_rad * kRadToDeg, o.length_m, o.width_m, o.height_m));
    if (!o.width_profile_m.empty()) {
      absl::StrAppend(&out, ", width profile [");
      for (size_t i = 0; i < o.width_profile_m.size(); ++i) {
        absl::StrAppend(&out, i ? ", " : "", absl::StrFormat("%.3f", o.width_profile_m[i]));
      }
      absl::StrAppend(&out, "] m");
    }
    absl::StrAppend(&out, "\n");
  }
  for (const Zone& z : scene.zones) {
    absl::StrAppend(&out,
                    absl::StrFormat("- zone \"%s\" (%s) at base (%.2f, %.2f) m\n", z.name,
                                    CategoryName(z.category), z.center_B.x(), z.center_B.y()));
  }
  if (!scene.summary.empty()) absl::StrAppend(&out, "Scene summary: ", scene.summary, "\n");
  return out;
}

Reasoner::Reasoner(const ReasonerConfig& config) : config_(config) {
  if (config_.backend == Backend::kVlm) client_ = std::make_unique<vlm::ChatClient>(config_.vlm);
}

absl::StatusOr<std::unique_ptr<Reasoner>> Reasoner::Create(const ReasonerConfig& config) {
  RETURN_IF_ERROR(ValidateConfig(config));
  return std::unique_ptr<Reasoner>(new Reasoner(config));
}

absl::StatusOr<GraspDecision> Reasoner::Reason(const Scene& scene, int target_id,
                                               const std::string& instruction,
                                               const FeedbackMemory& memory,
                                               const ReasonOptions& options) const {
  return ReasonStream(scene, target_id, instruction, memory, options, nullptr);
}

absl::StatusOr<GraspDecision> Reasoner::ReasonStream(const Scene& scene, int target_id,
                                                     const std::string& instruction,
                                                     const FeedbackMemory& memory,
                                                     const ReasonOptions& options,
                                                     const ReasonCallback& on_event) const {
  ASSIGN_OR_RETURN(const TargetView view, BuildTargetView(scene, target_id));
  const PlanRequest req = MakeRequest(view, instruction, memory, config_, options, on_event);
  if (config_.backend == Backend::kVlm) {
    return ReasonVlm(view, instruction, memory, req, options, on_event);
  }
  return PlanWithMemory(view, config_, req);
}

absl::StatusOr<nlohmann::json> Reasoner::BuildVlmMessages(const Scene& scene, int target_id,
                                                          const std::string& instruction,
                                                          const FeedbackMemory& memory) const {
  ASSIGN_OR_RETURN(const TargetView view, BuildTargetView(scene, target_id));
  if (scene.rgb.empty()) {
    return absl::InvalidArgumentError("scene.rgb is empty: the VLM backend needs the image");
  }
  std::string text = absl::StrFormat(
      "Instruction: %s\nTarget: id %d (%s), image %dx%d px, about %.2f mm per pixel at the "
      "target.\n",
      instruction, target_id, ObjectClassName(view.target->best_class), view.width_px,
      view.height_px, 1000 * view.metres_per_px);
  if (config_.vlm.include_perception_prior) absl::StrAppend(&text, PerceptionPriorText(scene));
  if (!memory.empty()) {
    absl::StrAppend(&text, "Feedback from previous attempts (do not repeat a failed grasp):\n",
                    memory.Describe());
  }
  nlohmann::json user_content = nlohmann::json::array();
  user_content.push_back({{"type", "text"}, {"text", text}});
  user_content.push_back(
      {{"type", "image_url"}, {"image_url", {{"url", vlm::PngDataUrl(scene.rgb)}}}});
  nlohmann::json messages = nlohmann::json::array();
  messages.push_back({{"role", "system"}, {"content", VlmSystemPrompt(config_)}});
  messages.push_back({{"role", "user"}, {"content", user_content}});
  return messages;
}

absl::StatusOr<GraspDecision> Reasoner::ReasonVlm(
    const TargetView& view, const std::string& instruction, const FeedbackMemory& memory,
    const PlanRequest& req, const ReasonOptions& options, const ReasonCallback& on_event) const {
  ASSIGN_OR_RETURN(nlohmann::json messages,
                   BuildVlmMessages(*view.scene, view.target->id, instruction, memory));
  vlm::ChatCallOptions call;
  call.deadline = options.deadline;
  call.cancelled = options.cancelled;
  std::optional<ImageGrasp> last_grasp;
  std::string last_violation;
  auto fallback = [&](const std::string& why) -> absl::StatusOr<GraspDecision> {
    PlanRequest quiet = req;
    quiet.on_candidate = nullptr;
    absl::StatusOr<GraspDecision> d = last_grasp
                                          ? NearestFeasible(view, config_, *last_grasp, quiet)
                                          : PlanWithMemory(view, config_, quiet);
    if (!d.ok()) return d;
    d->source = DecisionSource::kVlmFallbackAnalytic;
    d->rationale = absl::StrCat("VLM fallback (", why, "); analytic: ", d->rationale);
    return d;
  };
  for (int ask = 1; ask <= config_.vlm.max_reasks + 1; ++ask) {
    absl::StatusOr<std::string> reply = client_->Complete(messages, call);
    std::string violation;
    if (!reply.ok()) {
      const absl::StatusCode code = reply.status().code();
      if (code == absl::StatusCode::kDataLoss) {
        violation = std::string(reply.status().message());
      } else if ((code == absl::StatusCode::kUnavailable ||
                  code == absl::StatusCode::kResourceExhausted) &&
                 config_.vlm.fallback_on_unavailable) {
        return fallback(absl::StrCat("endpoint unavailable: ", reply.status().message()));
      } else {
        return reply.status();
      }
    } else {
      absl::StatusOr<GraspDecision> d = DecisionFromJson(*reply);
      if (!d.ok()) {
        violation = std::string(d.status().message());
      } else {
        last_grasp = d->grasp;
        if (d->target_class == ObjectClass::kUnknown) d->target_class = view.target->best_class;
        const std::vector<Violation> v = CheckDecision(view, *d, config_);
        violation = DescribeViolations(v);
        if (v.empty()) {
          d->source = DecisionSource::kVlm;
          if (on_event) {
            ReasonEvent e;
            e.kind = ReasonEvent::Kind::kVlmReply;
            e.vlm_attempt = ask;
            e.vlm_reply = *reply;
            if (!on_event(e)) return absl::CancelledError("reasoning cancelled by the callback");
          }
          return *d;
        }
      }
    }
    last_violation = violation;
    if (on_event) {
      ReasonEvent e;
      e.kind = ReasonEvent::Kind::kVlmReply;
      e.vlm_attempt = ask;
      e.vlm_reply = reply.ok() ? *reply : "";
      e.violations = violation;
      if (!on_event(e)) return absl::CancelledError("reasoning cancelled by the callback");
    }
    // Re-ask with the violation stated.
    messages.push_back({{"role", "assistant"}, {"content", reply.ok() ? *reply : ""}});
    messages.push_back(
        {{"role", "user"},
         {"content", absl::StrCat("Your reply violates the contract: ", violation,
                                  ". Reply again with one corrected JSON object only.")}});
  }
  return fallback(
      absl::StrCat(config_.vlm.max_reasks + 1, " invalid replies, last: ", last_violation));
}

}  // namespace clasp::reasoner
