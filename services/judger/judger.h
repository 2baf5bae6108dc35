#pragma once
// The judger (paper: the evaluator): compares the observation before and after a grasp attempt
// and returns SUCCESS (the target lies in its category's zone), ADJUSTMENT_NEEDED (the target is
// still on the table, moved or not, or in the wrong zone) or OBJECT_REMOVED (the target is not
// visible anywhere on the table), with a rationale that cites the measured evidence and a bounded
// correction for the reasoner's heuristic H (shift toward the centre of mass, rotation, width).

#include <cmath>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "services/common/cell/cell.h"
#include "services/common/grasp.h"
#include "services/common/scene.h"

namespace clasp::judger {

struct JudgerConfig {
  // The table top in the base frame; a target whose centre is outside it is off the table.
  cell::TableLayout table = cell::DefaultCell().table;
  // Below these the target counts as not moved.
  double still_distance_m = 0.005;
  double still_angle_rad = 5.0 * std::numbers::pi / 180.0;
  // Target matching: the largest cost still accepted (see MatchCost in judger.cc).
  double max_match_cost = 1.0;
  // Placement: the footprint centre inside the expected zone counts as placed (as the
  // simulator scores it); additionally at least this fraction of the target's mask inside the
  // zone. 0 by default: a 25 cm spatula centred in a 12 cm zone covers it by less than half.
  double min_zone_coverage = 0.0;
  // Correction bounds and the gripper's closed opening (below it the jaws closed on nothing).
  double max_shift_m = 0.02;
  double max_rotate_rad = 0.5;
  double closed_opening_m = 0.010;
  double widen_step_m = 0.008;
};

struct JudgeInput {
  const Scene* before = nullptr;  // the scene the decision was reasoned on
  const Scene* after = nullptr;   // the observation after the attempt
  GraspDecision decision;         // the executed decision (target id in `before`)
  // Final opening between the finger pads reported by the controller, metres; NaN if unknown.
  double final_opening_m = std::nan("");
  // Zones to judge placement against; empty = after->zones, else before->zones.
  std::vector<Zone> zones;
  // What the motion came to by the arm's own signals (the controller's outcome, issue 11) and
  // its words for it; kUnspecified = not reported. A slip names the diagnosis and asks for a
  // grasp nearer the centre of mass; closed on nothing counts as a miss whatever the opening.
  ExecutionOutcome execution_outcome = ExecutionOutcome::kUnspecified;
  std::string execution_message;
};

// Extra evidence beside the Judgement, for logs and the coordinator's events.
struct JudgeEvidence {
  int matched_after_id = 0;  // 0 when the target was not found
  double match_cost = 0.0;
  Eigen::Vector2d displacement_m = Eigen::Vector2d::Zero();  // base-frame x, y
  double along_jaw_m = 0.0;       // displacement along the jaw-closing axis
  double across_jaw_m = 0.0;      // ... and across it
  double rotation_rad = 0.0;      // change of the principal axis, folded into (-pi/2, pi/2]
  double contact_offset_m = 0.0;  // grasp centre to the target's centre of mass (before)
  double zone_coverage = 0.0;     // fraction of the target footprint inside the expected zone
  std::string zone_found;         // zone containing the target centre, "" if none
};

// "execution outcome: slipped in transport" (with the controller's message in parentheses when
// there is one); empty for kUnspecified.
std::string ExecutionOutcomeLine(const JudgeInput& input);

// Judges one attempt; the judgement echoes input.execution_outcome, and its rationale starts
// with ExecutionOutcomeLine when the outcome is neither unspecified nor completed.
// INVALID_ARGUMENT naming the field when: before/after are null, the cameras
// differ ("after.camera"), `before` has no objects ("before.objects"; an empty `after` is valid:
// everything was removed), the decision's target is not in `before` ("decision.target_id"), or
// a mask does not match its camera. `evidence` is optional.
absl::StatusOr<Judgement> Judge(const JudgeInput& input, const JudgerConfig& config = {},
                                JudgeEvidence* evidence = nullptr);

// Index into after.objects of the instance that is `target` (class + position + appearance),
// or -1. Instances already better matched to another "before" object are not taken.
int MatchTarget(const Scene& before, const ObjectInstance& target, const Scene& after,
                double max_cost, double* cost);

}  // namespace clasp::judger
