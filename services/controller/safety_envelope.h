#pragma once
// The controller's safety envelope: joint limits, a workspace box for the fingertip in the
// base frame B, minimum heights above the table, and velocity limits. Every plan is checked
// against it before anything is sent to the arm.

#include <vector>
#include "absl/strings/string_view.h"

#include "Eigen/Geometry"
#include "absl/status/status.h"
#include "absl/time/time.h"
#include "services/common/cell/cell.h"
#include "services/common/robot/wx250s.h"
#include "services/controller/trajectory.h"

namespace clasp::controller {

struct SafetyEnvelope {
  // The fingertip (frame F origin) stays inside this box of B, metres.
  Eigen::AlignedBox3d workspace_B{Eigen::Vector3d(-0.45, -0.65, 0.0),
                                  Eigen::Vector3d(0.70, 0.65, 0.75)};
  // Height of the table plane in B, metres.
  double table_z_m = cell::DefaultCell().table.surface_z_m;
  // The fingertip stays at least this far above the table, metres (> 0).
  double min_fingertip_height_m = cell::DefaultCell().floors.min_fingertip_height_m;
  // The forearm, wrist and wrist-rotate link frames stay at least this far above the table.
  double min_link_height_m = cell::DefaultCell().floors.min_link_height_m;
  // Joint positions stay this far inside the wx250s joint limits, radians (>= 0).
  double joint_limit_margin_rad = 0.0;
  // Fraction of the joints' maximum velocity (pi rad/s) and acceleration (5 rad/s^2) that
  // plans may use, in (0, 1].
  double velocity_scale = 0.5;
  double acceleration_scale = 1.0;
};

// INVALID_ARGUMENT naming the field for a malformed envelope (empty/non-finite box,
// non-positive heights, scales outside (0, 1], negative margin).
absl::Status ValidateEnvelope(const SafetyEnvelope& envelope);

// The joint limits plans must respect under this envelope.
JointLimits EnvelopeJointLimits(const SafetyEnvelope& envelope);

// Checks a fingertip position target `field` (used in messages): INVALID_ARGUMENT if not
// finite; FAILED_PRECONDITION with the reason if it is outside the workspace box or below
// the minimum fingertip height.
absl::Status CheckFingertipPosition(const SafetyEnvelope& envelope, const Eigen::Vector3d& p_BF,
                                    absl::string_view field);

// Checks one joint configuration: INVALID_ARGUMENT if not finite; FAILED_PRECONDITION with
// the reason if it violates a joint limit (with the margin), puts the fingertip outside the
// workspace box or too low, or a link frame below min_link_height_m.
absl::Status CheckConfiguration(const SafetyEnvelope& envelope, const robot::JointVector& q_rad);

// Checks a sequence of per-cycle joint goals starting from q_from_rad at the given control
// period: every goal and the straight joint-space path between consecutive goals (checked at
// a few points per cycle) pass CheckConfiguration, and no joint moves faster than the
// envelope's velocity limit from one goal to the next. FAILED_PRECONDITION naming `what` and
// the offending goal index; INVALID_ARGUMENT for non-finite values or a bad period.
absl::Status CheckGoalSequence(const SafetyEnvelope& envelope, const robot::JointVector& q_from_rad,
                               const std::vector<robot::JointVector>& goals, absl::Duration period,
                               absl::string_view what);

}  // namespace clasp::controller
