#pragma once
// The analytic backend: antipodal contact pairs sampled on the target's mask contour, scored by
// the energy E = lambda_g E_geo + lambda_s E_sem (paper, Definition 1), filtered by the
// constraint predicates. Deterministic: the same scene and config give the same decision.

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/grasp.h"
#include "services/reasoner/feedback_memory.h"
#include "services/reasoner/reasoner_config.h"
#include "services/reasoner/target_view.h"

namespace clasp::reasoner {

// The normalised energy terms of one candidate, each in [0, 1] (lower is better).
struct EnergyTerms {
  double antipodal = 0.0;  // mean contact-normal angle / friction half-angle
  double contact = 0.0;    // 1 - fraction of the pads touching a face within 3 mm
  double clearance = 0.0;  // occupied footprint, or neighbours within 3 cm of it
  double com = 0.0;        // grasp centre to the mask centroid / half length
  double torque = 0.0;     // centroid to the jaw line / half length (gravity lever)
  double width = 0.0;      // closeness of the width to the gripper limits
  double geo = 0.0;        // weighted mean of the above
  double sem = 0.0;        // functional affordance of the object's class
  double bias = 0.0;       // distance to a requested pose (heuristic correction), else 0
  double total = 0.0;      // lambda_g geo + lambda_s sem + bias_weight bias
};

struct ScoredCandidate {
  ImageGrasp grasp;
  double width_m = 0.0;
  EnergyTerms terms;
  std::string affordance;  // short description of the semantic term, e.g. "handle near head"
};

// Called per scored candidate as it is evaluated; returning false cancels the search.
using CandidateCallback = std::function<bool(const ScoredCandidate&)>;

// A pose the search should stay close to (the heuristic correction's shifted grasp).
struct PoseBias {
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();
  double angle_rad = 0.0;
  double width_change_m = 0.0;  // added to the decision's width_m, bounded by the gripper
  std::string reason;
};

struct PlanRequest {
  std::optional<PoseBias> bias;
  std::vector<ImageGrasp> forbidden;  // failed grasps in this image; close candidates rejected
  CandidateCallback on_candidate;
  std::function<bool()> cancelled;
  std::optional<absl::Time> deadline;
  // Optional zone override from the instruction; empty = the class's category zone.
  std::string instruction;
};

// Semantic (affordance) energy of closing along `grasp` on a target of class `cls`, in [0, 1],
// with a short description. Uses the principal axis and width profile of `view`.
double SemanticEnergy(const TargetView& view, ObjectClass cls, const ImageGrasp& grasp,
                      std::string* description);

// Every antipodal, width-feasible candidate on the target's contour, scored, best (lowest
// energy) first. CANCELLED when the callback or `cancelled` asks, DEADLINE_EXCEEDED past the
// deadline.
absl::StatusOr<std::vector<ScoredCandidate>> ScoreCandidates(const TargetView& view,
                                                             const ReasonerConfig& config,
                                                             const PlanRequest& request);

// Destination for the target: a zone named in the instruction wins, else the zone of the
// class's category (or the category name when the scene lists no zones).
void ChooseDestination(const TargetView& view, const std::string& instruction, Category* category,
                       std::string* zone, std::string* reason);

// The best candidate that satisfies every constraint predicate and is not near a forbidden
// grasp, with up to config.sampler.top_k distinct feasible alternatives. FAILED_PRECONDITION
// (with counts of why candidates were rejected) when none is feasible.
absl::StatusOr<GraspDecision> PlanAnalytic(const TargetView& view, const ReasonerConfig& config,
                                           const PlanRequest& request);

// The feasible candidate closest to `wanted` (centre distance in metres plus angle), used to
// replace an invalid VLM reply. FAILED_PRECONDITION when no candidate is feasible.
absl::StatusOr<GraspDecision> NearestFeasible(const TargetView& view, const ReasonerConfig& config,
                                              const ImageGrasp& wanted, const PlanRequest& request);

// The heuristic correction H (paper: Failure -> Shift -> Execute -> Check) as a pose: the
// previous grasp's centre shifted by the correction (clamped to max_shift_m), rotated by the
// correction (clamped to max_rotate_rad), width change clamped to max_width_change_m. The pose is
// expressed in `view`'s image by mapping through the object frames of the attempt and the view.
PoseBias CorrectedPose(const FailedAttempt& attempt, const TargetView& view,
                       const HeuristicConfig& config);

}  // namespace clasp::reasoner
