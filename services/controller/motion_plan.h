#pragma once
// Motion plans: a command (grasp-and-place, move-to, sleep) turned into phases of per-cycle
// joint goals (ArmGoal), time-parameterised within the arm's limits and checked against the
// safety envelope before anything moves. Base frame B, metres, radians, seconds.
//
// Grasp-and-place phases, in order:
//   OPEN -> PRE_GRASP (joint space to the hover pose above the grasp) -> DESCEND (straight
//   line, top-down) -> CLOSE (squeeze until the fingers stall or close) -> LIFT (straight up)
//   -> TRANSPORT (joint space to the hover above the place point) -> PLACE_DESCEND (straight
//   line) -> RELEASE (open) -> RETREAT (straight up) -> SLEEP (joint space to the sleep pose).

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/cell/cell.h"
#include "services/common/robot/wx250s.h"
#include "services/common/scene.h"
#include "services/controller/arm.h"
#include "services/controller/object_footprint.h"
#include "services/controller/safety_envelope.h"
#include "services/controller/scene_clearance.h"
#include "services/controller/trajectory.h"

namespace clasp::controller {

enum class PhaseKind {
  kUnspecified = 0,
  kOpen = 1,
  kPreGrasp = 2,
  kDescend = 3,
  kClose = 4,
  kLift = 5,
  kTransport = 6,
  kPlaceDescend = 7,
  kRelease = 8,
  kRetreat = 9,
  kSleep = 10,
  kMove = 11,  // MoveTo
};

// "OPEN", "PRE_GRASP", ..., "SLEEP", "MOVE"; "UNSPECIFIED".
const char* PhaseName(PhaseKind kind);

// One phase of a plan.
struct Phase {
  PhaseKind kind = PhaseKind::kUnspecified;
  // Motion phases: one goal per control cycle, the last one at q_end_rad. Gripper phases
  // (OPEN, CLOSE, RELEASE): empty; the executor holds q_end_rad and drives the gripper with
  // `gripper` until the fingers stop, reach their end of travel, or gripper_timeout passes.
  std::vector<ArmGoal> goals;
  robot::JointVector q_start_rad = robot::JointVector::Zero();
  robot::JointVector q_end_rad = robot::JointVector::Zero();
  // Gripper command held through the phase (also copied into each goal).
  GripperCommand gripper;
  absl::Duration gripper_timeout = absl::ZeroDuration();
  // Nominal duration (motion phases: goals x period; gripper phases: the timeout).
  absl::Duration nominal_duration = absl::ZeroDuration();
  // The executor's motion guard watches this phase (ExecutorOptions::guard_motion); false
  // only for a straight rise out of contact on the way to sleep.
  bool guarded = true;

  bool is_gripper_phase() const { return goals.empty(); }
};

// The release a grasp-and-place plan ends with.
struct Placement {
  // Fingertip at the release, B, metres.
  Eigen::Vector3d p_BRelease = Eigen::Vector3d::Zero();
  // Jaw yaw at the release as the wrist realises it (robot::TopDownRotation convention, not
  // folded: yaw and yaw + pi differ by which finger is where).
  double yaw_rad = 0.0;
  // How far the held object turns about +z of B between the grasp and the release, radians.
  double turn_rad = 0.0;
  // GraspPlaceCommand::object set: where its footprint centre is expected to land (the
  // object moves rigidly with the fingers), and how far a length x width rectangle there
  // overhangs the zone (0 when it fits or the length is unknown), metres.
  std::optional<Eigen::Vector2d> p_BObject_xy;
  double overhang_m = 0.0;
  // The object's centre was put at the place point (false: the grasp point was, either
  // because no object was given or because no turn put both the centre on the place point
  // and the fingertip inside the zone and the envelope).
  bool object_centred = false;
  // With GraspPlaceCommand::scene (else 0): the fingertip height of LIFT's end and TRANSPORT
  // and of RETREAT's end, z in B, metres, and how far the release still meets something in the
  // scene (0: the object's footprint and the open pads are clear of it), metres; the release
  // is then raised by that much (a short drop instead of a push).
  double transport_z_m = 0.0;
  double retreat_z_m = 0.0;
  double release_blocked_m = 0.0;
  // How far the release was moved off the requested place point to clear the scene, metres.
  double release_offset_m = 0.0;
};

struct MotionPlan {
  std::vector<Phase> phases;
  absl::Duration control_period = absl::Milliseconds(200);
  // The measured joint positions the plan starts from.
  robot::JointVector q_start_rad = robot::JointVector::Zero();
  // Recovery after a CLOSE that grasped nothing: phases planned from the end of LIFT (the
  // phase right after CLOSE), run instead of the rest of the plan (grasp-and-place: SLEEP).
  std::vector<Phase> on_empty_grasp;
  // PlanGraspAndPlace only: the release it plans.
  Placement placement;

  absl::Duration nominal_duration() const;
  int num_goals() const;
};

// Planner settings; the service fills them from its flags.
struct PlannerConfig {
  // Control period the goals are sampled at (the arm backend's control_period()).
  absl::Duration control_period = absl::Milliseconds(200);
  SafetyEnvelope envelope;
  // Straight-line (DESCEND, LIFT, PLACE_DESCEND, RETREAT) fingertip limits.
  CartesianLimits cartesian;
  // Category zones on the table (name -> rectangle); place points must lie in one.
  std::vector<Zone> zones;
  // Hover above the grasp point before descending, metres above the grasp height.
  double pre_grasp_height_m = 0.08;
  // Straight-up lift after closing, metres above the grasp height.
  double lift_height_m = 0.10;
  // Hover above the place point before the place descent, metres above the release height.
  double place_hover_height_m = 0.08;
  // The release fingertip height is the grasp height plus this (a short drop), metres.
  double place_clearance_m = 0.01;
  // Straight-up retreat after the release, metres.
  double retreat_height_m = 0.08;
  // Going to sleep from lower than this above the table (PlanSleep, the empty-grasp
  // recovery), a top-down gripper first rises straight up to it, metres: above the objects
  // of a desktop scene (the simulator's are at most 8 cm tall), so that the joint move to
  // the sleep pose sweeps nothing.
  double sleep_clearance_m = 0.10;
  // The jaws must open at least this much wider than the object on each side, metres.
  double width_clearance_m = cell::DefaultCell().gripper.jaw_clearance_m;
  // Thickness of each finger pad inward of its finger frame, metres: the free gap between
  // the pads is 2 * (finger position - pad), each finger 0.015-0.037 m from the centre
  // (widowx250s.md). 0 compares widths with the finger frames' travel directly.
  double finger_pad_thickness_m = cell::DefaultCell().gripper.pad.inward_m();
  // Squeeze effort during CLOSE .. RELEASE, fraction of the gripper's maximum, (0, 1].
  double squeeze_effort_fraction = 0.5;
  // Upper bound on each gripper phase.
  absl::Duration gripper_timeout = absl::Seconds(2);
  // Scene clearance (GraspPlaceCommand::scene): every path keeps this far above the highest
  // point of the scene under the fingers and what they carry, metres (> 0)...
  double scene_margin_m = 0.02;
  // ... with "under" grown sideways by this, metres (>= 0).
  double scene_xy_margin_m = 0.01;
  // A friction grip off an object's centre lets it swing in the jaws: its far end may drop by
  // this fraction (the sine of the tilt) of its distance from the grasp point, [0, 1].
  double carried_tilt_fraction = 0.5;
  // Paths are raised to clear the scene up to this far above the table and no higher
  // (beyond it a path keeps its best height), metres (> 0).
  double max_clearance_height_m = 0.30;
  // false: GraspPlaceCommand::scene is ignored (the fixed heights only; for comparisons).
  bool use_scene_clearance = true;
};

// INVALID_ARGUMENT naming the field for malformed settings.
absl::Status ValidatePlannerConfig(const PlannerConfig& config);

// A grasp-and-place command in the base frame.
struct GraspPlaceCommand {
  // Fingertip target at the grasp (frame F origin), metres, B.
  Eigen::Vector3d p_BG = Eigen::Vector3d::Zero();
  // Jaw-closing direction about +z of B (robot::TopDownRotation), radians.
  double yaw_rad = 0.0;
  // Object width at the contacts (jaw opening needed), metres.
  double width_m = 0.0;
  // Destination zone name (one of PlannerConfig::zones).
  std::string zone;
  // Place point (x, y) in B; the zone centre if unset. Must lie inside the zone. Without
  // `object` the fingertip (grasp point) goes there, with it the object's centre.
  std::optional<Eigen::Vector2d> p_BPlace_xy;
  // Jaw yaw while placing; yaw_rad if unset (without `object`). With `object` and no
  // place_yaw_rad the planner chooses the turn (see PlanGraspAndPlace).
  std::optional<double> place_yaw_rad;
  // The grasped object's footprint on the table at the grasp (its centre and long axis in
  // B). If set, the release puts the object's centre, not the fingertip, on the place point.
  std::optional<BaseFootprint> object;
  // Extra velocity scaling for this command in (0, 1] (on top of the envelope's).
  double velocity_scale = 1.0;
  // Go to the sleep pose at the end (the camera then sees the table unoccluded).
  bool end_at_sleep = true;
  // The scene the command was decided on (the decision frame's depth as a height map), or
  // null. With it the planner (PlanGraspAndPlace) keeps the fingers and the carried object
  // above everything else on the table: the approach, the lift and transport and the retreat
  // and the move to sleep are raised until their swept paths clear the highest point under
  // them by scene_margin_m, and the release moves within the zone to where neither the
  // object's footprint nor the open pads meet anything.
  std::shared_ptr<const SceneHeightMap> scene;
};

// Checks a command without planning: INVALID_ARGUMENT naming the field for non-finite
// values, an unknown zone, a place point outside its zone or a bad velocity_scale;
// OUT_OF_RANGE for a width outside the jaws' travel: [2 (finger_min - pad),
// 2 (finger_max - pad - width_clearance_m)] with each finger 0.015-0.037 m from the centre;
// FAILED_PRECONDITION when a target is outside the safety envelope.
absl::Status ValidateGraspPlaceCommand(const GraspPlaceCommand& command,
                                       const PlannerConfig& config);

// Plans the whole grasp-and-place motion from the measured joint positions q_start_rad.
// With command.object the object is assumed to move rigidly with the fingers: turning the
// jaws by d about +z turns the offset r = centre - grasp point by d, so the fingertip is
// released at place point - R(d) r. The turn d is chosen among: keep (0), long axis onto
// either zone axis or diagonal (only when the object's length is known; a rectangle of
// length x width then decides which fits best), each with its half-turn twin; candidates whose
// fingertip point leaves the zone or the envelope, or has no top-down IK, are dropped; the
// least overhang wins, then the least wrist-rotate travel. place_yaw_rad, if set, fixes d
// (and its twin). If no candidate survives, the grasp point goes to the place point as
// without an object (Placement::object_centred = false). The wrist is held to the chosen
// jaw direction (not the IK's nearer half-turn) so the object turns exactly by d.
// With command.scene (and use_scene_clearance), every swept path is checked against the scene
// at control_period / 8: PRE_GRASP (a top-down start lower than the scene around it first
// rises straight up, unguarded; the hover is raised until the joint move's open pads clear the
// whole scene); LIFT and TRANSPORT at one height, raised until the carried object (its
// footprint's reach around the fingertip, its hang below it: its height under the grasp point
// plus carried_tilt_fraction of its reach) clears the scene without it; the release moves
// within the zone, ring by ring (2..8 cm), to where neither the object's footprint nor the open
// pads meet the scene, else lets go above it (Placement::release_blocked_m); RETREAT rises
// until the move to sleep clears the scene with the placed object; the empty-grasp recovery
// likewise from LIFT's end. Each raise stops at max_clearance_height_m above the table (the
// highest feasible height is kept). Placement reports the heights chosen.
// Errors: those of ValidateGraspPlaceCommand and ValidatePlannerConfig; INVALID_ARGUMENT for
// a non-finite q_start_rad; FAILED_PRECONDITION if the start or any goal would leave the
// safety envelope; OUT_OF_RANGE ("unreachable: ...") if IK fails for a target.
absl::StatusOr<MotionPlan> PlanGraspAndPlace(const GraspPlaceCommand& command,
                                             const robot::JointVector& q_start_rad,
                                             const PlannerConfig& config);

// A single joint-space move (phase MOVE) to q_goal_rad, holding the gripper command.
// FAILED_PRECONDITION if the goal or path leaves the envelope; INVALID_ARGUMENT for
// non-finite input or a velocity_scale outside (0, 1].
absl::StatusOr<MotionPlan> PlanMoveToJoints(const robot::JointVector& q_goal_rad,
                                            const robot::JointVector& q_start_rad,
                                            const PlannerConfig& config,
                                            GripperCommand gripper = {},
                                            double velocity_scale = 1.0);

// A joint-space move (phase MOVE) to the fingertip pose X_BF (general IK nearest the start).
// As PlanMoveToJoints, plus FAILED_PRECONDITION if X_BF is outside the envelope and
// OUT_OF_RANGE if it is unreachable.
absl::StatusOr<MotionPlan> PlanMoveToPose(const Eigen::Isometry3d& X_BF,
                                          const robot::JointVector& q_start_rad,
                                          const PlannerConfig& config, GripperCommand gripper = {},
                                          double velocity_scale = 1.0);

// To the wx250s sleep pose from wherever the arm is, including where a guard stop left it:
// a top-down gripper below sleep_clearance_m first rises straight up to it (an unguarded
// SLEEP phase), then a joint-space move (SLEEP). A start below the envelope's height floors
// is accepted; the plan goes no lower than it starts.
absl::StatusOr<MotionPlan> PlanSleep(const robot::JointVector& q_start_rad,
                                     const PlannerConfig& config, double velocity_scale = 1.0);

// Re-checks a whole plan against the envelope (start, every goal, every path between goals,
// velocities, continuity between phases). FAILED_PRECONDITION with the phase and the reason.
absl::Status CheckPlan(const MotionPlan& plan, const SafetyEnvelope& envelope);

// Finds a zone by name: INVALID_ARGUMENT ("unknown zone ...") if absent.
absl::StatusOr<Zone> FindZone(const std::vector<Zone>& zones, const std::string& name);

}  // namespace clasp::controller
