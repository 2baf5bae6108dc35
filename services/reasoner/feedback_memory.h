#pragma once
// Per-task memory of failed grasps (paper: feedback F). Each failed attempt is stored with the
// target's object frame at the time, so a failed grasp can be recognised again after the object
// moved: grasps are compared in the object's own frame (centroid + principal axis), in metres.

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "services/common/grasp.h"
#include "services/reasoner/target_view.h"

namespace clasp::reasoner {

struct FailedAttempt {
  GraspDecision decision;  // as executed, in the image of the scene it was reasoned on
  // The judger's verdict and correction for it, and (judgement.execution_outcome) what the
  // arm felt during the motion.
  Judgement judgement;
  ObjectFrame frame;  // the target's frame in that image
  double metres_per_px = 0.0;
};

class FeedbackMemory {
 public:
  // Records a failed attempt. `before` is the scene `decision` was reasoned on; INVALID_ARGUMENT
  // when the decision's target is not in it (naming "decision.target_id").
  // The arm's outcome makes the next decision react (issue 11): after a slip or a close on
  // nothing whose judgement carries no shift (a judger that did not react to the outcome),
  // the recorded correction shifts the grasp toward the target's centroid in `before` (at
  // most kOutcomeShiftMax_m), so that the heuristic's next grasp sits nearer the centre of
  // mass.
  absl::Status Record(const Scene& before, const GraspDecision& decision,
                      const Judgement& judgement);
  const std::vector<FailedAttempt>& attempts() const { return attempts_; }
  bool empty() const { return attempts_.empty(); }
  void Clear() { attempts_.clear(); }

  // The attempts that concern `view`'s target: same class when the class is known, else the
  // same id. Oldest first.
  std::vector<const FailedAttempt*> AttemptsFor(const TargetView& view) const;

  // A failed grasp mapped into `view`'s image through the object frame. Because the principal
  // axis has no sign, both mappings (axis and its opposite) are returned.
  static std::vector<ImageGrasp> MapInto(const FailedAttempt& attempt, const TargetView& view);

  // Text for a VLM prompt: one line per attempt with its grasp, verdict and rationale.
  std::string Describe() const;

 private:
  std::vector<FailedAttempt> attempts_;
};

// The largest shift toward the centroid FeedbackMemory::Record adds after a slip or a miss,
// metres on the target's top: the judger's own bound (JudgerConfig::max_shift_m).
inline constexpr double kOutcomeShiftMax_m = 0.02;

}  // namespace clasp::reasoner
