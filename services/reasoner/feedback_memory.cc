#include "services/reasoner/feedback_memory.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/status_macros.h"

namespace clasp::reasoner {
namespace {

Eigen::Vector2d MapPoint(const Eigen::Vector2d& p, const FailedAttempt& a, const TargetView& view,
                         double sign) {
  const Eigen::Vector2d q_m = a.frame.ToFrame(p) * a.metres_per_px;
  return view.frame.FromFrame(sign * q_m / view.metres_per_px);
}

}  // namespace

absl::Status FeedbackMemory::Record(const Scene& before, const GraspDecision& decision,
                                    const Judgement& judgement) {
  auto view = BuildTargetView(before, decision.target_id);
  if (!view.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("decision.target_id: ", view.status().message()));
  }
  FailedAttempt a;
  a.decision = decision;
  if (a.decision.target_class == ObjectClass::kUnknown) {
    a.decision.target_class = view->target->best_class;
  }
  a.judgement = judgement;
  a.frame = view->frame;
  a.metres_per_px = view->metres_per_px;
  // The object left the jaws (or never was between them) and the judger gave no shift: move
  // the next grasp toward the centroid, where the squeeze resists the object's weight best.
  GraspCorrection& c = a.judgement.correction;
  if (ObjectLostInMotion(judgement.execution_outcome) && c.shift_px.norm() < 1e-9 &&
      view->metres_per_px > 0.0) {
    const Eigen::Vector2d to_centroid_px = view->frame.centroid_px - decision.grasp.center_px();
    const double offset_m = to_centroid_px.norm() * view->metres_per_px;
    if (offset_m > 1e-4) {
      const double step_m = std::min(offset_m, kOutcomeShiftMax_m);
      c.shift_px = to_centroid_px * (step_m / offset_m);
    }
  }
  attempts_.push_back(std::move(a));
  return absl::OkStatus();
}

std::vector<const FailedAttempt*> FeedbackMemory::AttemptsFor(const TargetView& view) const {
  std::vector<const FailedAttempt*> out;
  const ObjectClass cls = view.target->best_class;
  for (const FailedAttempt& a : attempts_) {
    const bool same = cls != ObjectClass::kUnknown ? a.decision.target_class == cls
                                                   : a.decision.target_id == view.target->id;
    if (same) out.push_back(&a);
  }
  return out;
}

std::vector<ImageGrasp> FeedbackMemory::MapInto(const FailedAttempt& a, const TargetView& view) {
  std::vector<ImageGrasp> out;
  for (const double sign : {1.0, -1.0}) {
    ImageGrasp g;
    g.p1_px = MapPoint(a.decision.grasp.p1_px, a, view, sign);
    g.p2_px = MapPoint(a.decision.grasp.p2_px, a, view, sign);
    out.push_back(g);
  }
  return out;
}

std::string FeedbackMemory::Describe() const {
  std::string out;
  for (size_t i = 0; i < attempts_.size(); ++i) {
    const FailedAttempt& a = attempts_[i];
    const ImageGrasp& g = a.decision.grasp;
    absl::StrAppend(
        &out, absl::StrFormat(
                  "attempt %d on %s (id %d): p1=(%.1f, %.1f) p2=(%.1f, %.1f) width %.3f m "
                  "-> %s%s: %s\n",
                  static_cast<int>(i + 1), ObjectClassName(a.decision.target_class),
                  a.decision.target_id, g.p1_px.x(), g.p1_px.y(), g.p2_px.x(), g.p2_px.y(),
                  a.decision.width_m, VerdictName(a.judgement.verdict),
                  a.judgement.execution_outcome == ExecutionOutcome::kUnspecified
                      ? std::string()
                      : absl::StrCat(" (execution outcome: ",
                                     ExecutionOutcomeText(a.judgement.execution_outcome), ")"),
                  a.judgement.rationale));
  }
  return out;
}

}  // namespace clasp::reasoner
