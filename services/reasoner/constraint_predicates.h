#pragma once
// Constraint predicates checked on EVERY grasp decision, whichever backend produced it: the grasp
// lies in the image, its centre in the target's mask and its contacts on the mask boundary, its
// width fits the gripper, both finger footprints are clear of neighbours and deep enough, and
// the grasp centre projects into the arm's reachable workspace.

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "services/common/grasp.h"
#include "services/reasoner/reasoner_config.h"
#include "services/reasoner/target_view.h"

namespace clasp::reasoner {

enum class Predicate {
  kTarget = 0,          // decision.target_id is the view's target
  kInImage,             // contacts and centre inside the image
  kCenterInMask,        // centre inside the target mask
  kContactsOnBoundary,  // each contact within tolerance of the mask boundary
  kWidthFeasible,       // measured and reported widths within the gripper limits, consistent
  kClearance,           // finger footprints free of neighbours and deep enough, and nothing
                        // under the palm reaches up to it
  kInWorkspace,         // centre on the table plane inside the reachable radius and box
  kZone,                // zone is one of the scene's zones and matches the category
};
const char* PredicateName(Predicate p);

struct Violation {
  Predicate predicate;
  std::string message;  // names the quantity and its value, e.g. "width 0.071 m > 0.055 m"
};

// Occupancy of one finger's footprint: the rectangle swept by a finger that closes onto
// `contact_px` from outside along `outward` (unit vector pointing away from the object).
struct FootprintCheck {
  double blocked_fraction = 0.0;  // samples hitting neighbours / the target / shallow depth / edge
  int neighbour_hits = 0;         // samples on another instance's mask (never allowed)
  double min_neighbour_distance_px = 1e9;  // closest other-instance pixel to the footprint
};
// The footprint reaches from the contact to the outer face of the fully open pad (the
// contact is `half_width_px` from the grasp centre): the pad comes down there and sweeps in.
// `step_px` is the sampling pitch (the predicate uses 0.5 px, the energy a coarser 1 px).
FootprintCheck CheckFootprint(const TargetView& view, const Eigen::Vector2d& contact_px,
                              const Eigen::Vector2d& outward, double half_width_px,
                              const GripperConfig& gripper, double step_px = 0.5);

// Fraction of the palm's footprint (the rectangle under the gripper's body, centred on the
// grasp centre and along the jaw axis `jaw_dir`) where the depth image shows something at or
// above the palm's underside when the fingertips are at their grasp depth: a neighbour the
// palm would land on. 0 without a depth image.
double PalmBlockedFraction(const TargetView& view, const Eigen::Vector2d& centre_px,
                           const Eigen::Vector2d& jaw_dir, const GripperConfig& gripper,
                           double step_px = 1.0);

// Object width between the two contacts in metres: the chord between the boundary pixel centres
// plus one pixel (half a pixel beyond each), scaled by metres per pixel at the object's depth.
double MeasuredWidthM(const TargetView& view, const ImageGrasp& grasp);

// Every violated predicate of `decision` on `view` (empty iff the decision is feasible).
std::vector<Violation> CheckDecision(const TargetView& view, const GraspDecision& decision,
                                     const ReasonerConfig& config);

// "centre_in_mask: ...; width_feasible: ..." (empty string for no violations).
std::string DescribeViolations(const std::vector<Violation>& violations);

}  // namespace clasp::reasoner
