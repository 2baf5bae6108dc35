#include "services/controller/motion_plan.h"

#include <cmath>
#include <numbers>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/robot/kinematics.h"
#include "services/common/status_macros.h"

namespace clasp::controller {
namespace {

using robot::JointVector;

// Largest joint mismatch tolerated between the end of one phase and the start of the next.
constexpr double kContinuityTolRad = 1e-6;

bool InUnitInterval(double x) { return std::isfinite(x) && x > 0.0 && x <= 1.0; }

absl::Status CheckVelocityScale(double s) {
  if (!InUnitInterval(s)) {
    return absl::InvalidArgumentError(absl::StrCat("velocity_scale must be in (0, 1], got ", s));
  }
  return absl::OkStatus();
}

// Joint limits for one command: the envelope's, further scaled by the command.
JointLimits CommandLimits(const PlannerConfig& config, double velocity_scale) {
  return ArmJointLimits(config.envelope.velocity_scale * velocity_scale,
                        config.envelope.acceleration_scale);
}

std::vector<ArmGoal> ToGoals(const std::vector<JointVector>& q, const GripperCommand& gripper) {
  std::vector<ArmGoal> goals(q.size());
  for (size_t k = 0; k < q.size(); ++k) {
    goals[k].position_rad = q[k];
    goals[k].gripper = gripper;
  }
  return goals;
}

// Builds phases one after another, each starting where the previous one ended.
class PlanBuilder {
 public:
  PlanBuilder(const PlannerConfig& config, const JointVector& q_start, double velocity_scale)
      : config_(config), limits_(CommandLimits(config, velocity_scale)), q_(q_start) {
    plan_.control_period = config.control_period;
    plan_.q_start_rad = q_start;
  }

  const JointVector& q() const { return q_; }

  absl::Status AddJointMove(PhaseKind kind, const JointVector& q_goal,
                            const GripperCommand& gripper) {
    ASSIGN_OR_RETURN(const JointMove move, JointMove::Create(q_, q_goal, limits_));
    ASSIGN_OR_RETURN(const std::vector<JointVector> q,
                     SampleJointMove(move, config_.control_period));
    return AddMotion(kind, q, gripper);
  }

  absl::Status AddLine(PhaseKind kind, const Eigen::Vector3d& p_BGoal, double yaw_rad,
                       const GripperCommand& gripper, bool guarded = true) {
    const Eigen::Vector3d p_BStart = robot::FingertipPose(q_).translation();
    ASSIGN_OR_RETURN(const CartesianLine line, CartesianLine::Create(p_BStart, p_BGoal, yaw_rad, q_,
                                                                     limits_, config_.cartesian));
    ASSIGN_OR_RETURN(const std::vector<JointVector> q,
                     SampleCartesianLine(line, config_.control_period));
    return AddMotion(kind, q, gripper, guarded);
  }

  // The joint move q_from -> q_goal under this command's limits, sampled every
  // control_period / kCheckSamplesPerCycle (checks of what it sweeps need more than the goals).
  absl::StatusOr<std::vector<JointVector>> SweepOf(const JointVector& q_from,
                                                   const JointVector& q_goal) const {
    constexpr int kCheckSamplesPerCycle = 8;
    ASSIGN_OR_RETURN(const JointMove move, JointMove::Create(q_from, q_goal, limits_));
    return SampleJointMove(move, config_.control_period / kCheckSamplesPerCycle);
  }

  // To the sleep pose from wherever the arm is, as a recovery: a top-down gripper below
  // sleep_clearance_m first rises straight up to it (defined below).
  absl::Status AddSleepFromHere(const GripperCommand& gripper);

  void AddGripper(PhaseKind kind, const GripperCommand& gripper) {
    Phase phase;
    phase.kind = kind;
    phase.q_start_rad = q_;
    phase.q_end_rad = q_;
    phase.gripper = gripper;
    phase.gripper_timeout = config_.gripper_timeout;
    phase.nominal_duration = config_.gripper_timeout;
    phases_->push_back(std::move(phase));
  }

  // Phases added between BeginRecovery and EndRecovery are the empty-grasp recovery
  // (MotionPlan::on_empty_grasp), from the present end; the main line then goes on from there.
  void BeginRecovery() {
    main_q_ = q_;
    phases_ = &plan_.on_empty_grasp;
  }
  void EndRecovery() {
    q_ = main_q_;
    phases_ = &plan_.phases;
  }

  absl::StatusOr<MotionPlan> Finish() {
    RETURN_IF_ERROR(CheckPlan(plan_, config_.envelope));
    return std::move(plan_);
  }

 private:
  absl::Status AddMotion(PhaseKind kind, const std::vector<JointVector>& q,
                         const GripperCommand& gripper, bool guarded = true) {
    Phase phase;
    phase.kind = kind;
    phase.q_start_rad = q_;
    phase.q_end_rad = q.back();
    phase.gripper = gripper;
    phase.goals = ToGoals(q, gripper);
    phase.nominal_duration = config_.control_period * static_cast<int64_t>(q.size());
    phase.guarded = guarded;
    q_ = q.back();
    phases_->push_back(std::move(phase));
    return absl::OkStatus();
  }

  const PlannerConfig& config_;
  JointLimits limits_;
  JointVector q_;
  JointVector main_q_;
  MotionPlan plan_;
  std::vector<Phase>* phases_ = &plan_.phases;
};

// Prefixes a planning error with the phase it happened in, keeping the code.
absl::Status InPhase(PhaseKind kind, const absl::Status& s) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(PhaseName(kind), ": ", s.message()));
}

absl::Status CheckStart(const PlannerConfig& config, const JointVector& q_start) {
  if (!q_start.allFinite()) return absl::InvalidArgumentError("q_start_rad: not finite");
  if (absl::Status s = CheckConfiguration(config.envelope, q_start); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("start configuration: ", s.message()));
  }
  return absl::OkStatus();
}

GripperCommand Gripper(GripperCommand::Mode mode, double effort) {
  GripperCommand g;
  g.mode = mode;
  g.effort_fraction = effort;
  return g;
}

constexpr double kPi = std::numbers::pi;

// Angle wrapped into [-pi, pi].
double WrapAngle(double a) { return std::remainder(a, 2.0 * kPi); }

Eigen::Vector2d Rotate(double angle_rad, const Eigen::Vector2d& v) {
  return Eigen::Rotation2Dd(angle_rad) * v;
}

// The jaw yaw a configuration realises (inverse of robot::TopDownRotation, not folded).
double JawYaw(const JointVector& q) {
  const Eigen::Vector3d jaw = robot::FingertipPose(q).linear().col(1);
  return std::atan2(-jaw.x(), jaw.y());
}

// A gripper within this angle of pointing straight down counts as top-down.
constexpr double kTopDownTolRad = 10.0 * kPi / 180.0;

absl::Status PlanBuilder::AddSleepFromHere(const GripperCommand& gripper) {
  const Eigen::Isometry3d X_BF = robot::FingertipPose(q_);
  const double yaw = JawYaw(q_);
  const Eigen::AngleAxisd tilt(robot::TopDownRotation(yaw).transpose() * X_BF.linear());
  const double clear_z = config_.envelope.table_z_m + config_.sleep_clearance_m;
  if (tilt.angle() < kTopDownTolRad && X_BF.translation().z() < clear_z) {
    // Straight up and unguarded: it leaves what the arm touches (a stop leaves the pads or a
    // link against an object), and nothing on a table is above the gripper. Where no
    // straight line is feasible (near the workspace's edge), the joint move goes directly.
    Eigen::Vector3d p_BClear = X_BF.translation();
    p_BClear.z() = clear_z;
    (void)AddLine(PhaseKind::kSleep, p_BClear, yaw, gripper, /*guarded=*/false);
  }
  return AddJointMove(PhaseKind::kSleep, robot::Wx250s().sleep_pose_rad, gripper);
}

// The envelope for a recovery from q: a stop can leave the arm below the height floors (a
// servo back-driven by the load it stalled on), so the floors are lowered to where the arm
// is; the recovery then never takes it lower than it started.
PlannerConfig RecoveryFrom(const PlannerConfig& config, const JointVector& q) {
  PlannerConfig c = config;
  if (!q.allFinite()) return c;
  constexpr double kMarginM = 1e-4;
  SafetyEnvelope& e = c.envelope;
  const robot::LinkPoses poses = robot::ForwardKinematics(q);
  const double fingertip_m = poses.X_BF.translation().z() - e.table_z_m;
  e.min_fingertip_height_m = std::clamp(fingertip_m - kMarginM, kMarginM, e.min_fingertip_height_m);
  for (int i : {robot::kForearmRoll, robot::kWristAngle, robot::kWristRotate}) {
    const double link_m = poses.X_BL[i].translation().z() - e.table_z_m;
    e.min_link_height_m = std::clamp(link_m - kMarginM, kMarginM, e.min_link_height_m);
  }
  return c;
}

// Top-down IK whose jaw axis points along yaw_rad itself, not its half-turn (robot's
// SolveTopDownIk picks whichever is nearer the seed): a held object then turns by exactly
// the yaw change. The fingertip lies on the wrist-rotate axis, so a half-turn of that joint
// swaps the two without moving the fingertip.
absl::StatusOr<JointVector> SolveTopDownIkExactYaw(const Eigen::Vector3d& p_BF, double yaw_rad,
                                                   const JointVector& q_seed) {
  ASSIGN_OR_RETURN(JointVector q, robot::SolveTopDownIk(p_BF, yaw_rad, q_seed));
  if (std::cos(JawYaw(q) - yaw_rad) < 0.0) {
    q[robot::kWristRotate] = WrapAngle(q[robot::kWristRotate] + kPi);
    RETURN_IF_ERROR(robot::CheckJointLimits(q));
    if ((robot::FingertipPose(q).translation() - p_BF).norm() > 1e-6) {
      return absl::InternalError("a wrist half-turn moved the fingertip");
    }
  }
  return q;
}

// A point in the zone's own frame (centre, rotated by its yaw).
Eigen::Vector2d InZone(const Zone& zone, const Eigen::Vector2d& p_B) {
  return Rotate(-zone.yaw_rad, p_B - zone.center_B);
}

bool InsideZone(const Zone& zone, const Eigen::Vector2d& p_B) {
  const Eigen::Vector2d local = InZone(zone, p_B);
  return std::abs(local.x()) <= 0.5 * zone.size_m.x() + 1e-9 &&
         std::abs(local.y()) <= 0.5 * zone.size_m.y() + 1e-9;
}

// How far a length x width rectangle centred at p_B with its length along axis_rad reaches
// beyond the zone rectangle (0 if inside), metres.
double Overhang(const Zone& zone, const Eigen::Vector2d& p_B, double axis_rad, double length_m,
                double width_m) {
  const Eigen::Vector2d a =
      0.5 * length_m * Eigen::Vector2d(std::cos(axis_rad), std::sin(axis_rad));
  const Eigen::Vector2d b =
      0.5 * width_m * Eigen::Vector2d(-std::sin(axis_rad), std::cos(axis_rad));
  double overhang = 0.0;
  const Eigen::Vector2d corners[] = {p_B + a + b, p_B + a - b, p_B - a + b, p_B - a - b};
  for (const Eigen::Vector2d& corner : corners) {
    const Eigen::Vector2d local = InZone(zone, corner);
    overhang = std::max({overhang, std::abs(local.x()) - 0.5 * zone.size_m.x(),
                         std::abs(local.y()) - 0.5 * zone.size_m.y()});
  }
  return overhang;
}

// What PlanGraspAndPlace knows of the scene (GraspPlaceCommand::scene) for one command.
struct SceneContext {
  SceneHeightMap others;  // the scene without the carried object
  // How far below the fingertip the carried object may reach: its height under the grasp
  // point plus the swing of its far end (carried_tilt_fraction), metres.
  double hang_m = 0.0;
  // Around the fingertip, horizontally: the carried object and the closed pads, and the open
  // pads (each grown by scene_xy_margin_m), metres.
  double carried_radius_m = 0.0;
  double open_radius_m = 0.0;
  // The open pads as a rectangle along the jaw axis: half extents (ReleasePenetration grows
  // them by a cell), metres.
  double open_half_span_m = 0.0;
  double pad_half_width_m = 0.0;
  // The carried object's top at the grasp, z in B.
  double carried_top_z_m = 0.0;
  double margin_m = 0.0;
  double max_z_m = 0.0;  // table + max_clearance_height_m
};

SceneContext MakeSceneContext(const GraspPlaceCommand& cmd, const PlannerConfig& config) {
  const cell::PadGeometry& pad = cell::DefaultCell().gripper.pad;
  const robot::GripperDescription& g = robot::Wx250s().gripper;
  const double table_z = config.envelope.table_z_m;
  const double xy = config.scene_xy_margin_m;
  SceneContext s{*cmd.scene};
  s.margin_m = config.scene_margin_m;
  s.max_z_m = table_z + config.max_clearance_height_m;
  const Eigen::Vector2d grasp_xy = cmd.p_BG.head<2>();
  // The carried object: its footprint when known, else a disc around the grasp point of half
  // the jaw opening or 4 cm, whichever is more (a guess at a desktop object's half length).
  double reach_m = std::max(0.5 * cmd.width_m, 0.04);
  if (cmd.object && cmd.object->length_m > 0.0) {
    const BaseFootprint& o = *cmd.object;
    const Eigen::Vector2d a =
        0.5 * o.length_m * Eigen::Vector2d(std::cos(o.axis_angle_rad), std::sin(o.axis_angle_rad));
    const Eigen::Vector2d b =
        0.5 * o.width_m * Eigen::Vector2d(-std::sin(o.axis_angle_rad), std::cos(o.axis_angle_rad));
    reach_m = 0.5 * cmd.width_m;
    const Eigen::Vector2d corners[] = {o.p_BCenter_xy + a + b, o.p_BCenter_xy + a - b,
                                       o.p_BCenter_xy - a + b, o.p_BCenter_xy - a - b};
    for (const Eigen::Vector2d& corner : corners) {
      reach_m = std::max(reach_m, (corner - grasp_xy).norm());
    }
    s.carried_top_z_m = s.others.MaxZInRectangle(o.p_BCenter_xy, o.axis_angle_rad, 0.5 * o.length_m,
                                                 0.5 * o.width_m);
    s.others.ClearRectangle(o.p_BCenter_xy, o.axis_angle_rad, 0.5 * o.length_m + xy,
                            0.5 * o.width_m + xy);
  } else {
    s.carried_top_z_m = s.others.MaxZInDisc(grasp_xy, reach_m);
    s.others.ClearDisc(grasp_xy, reach_m + xy);
  }
  s.carried_top_z_m = std::max(s.carried_top_z_m, cmd.p_BG.z());
  s.hang_m = std::max(0.0, cmd.p_BG.z() - table_z) + config.carried_tilt_fraction * reach_m;
  // Each pad is centred on its finger frame: closed on the object its outer face stands
  // width / 2 + pad thickness from the centre, open finger_max + thickness / 2.
  s.pad_half_width_m = 0.5 * pad.width_m;
  s.open_half_span_m = g.finger_max_m + 0.5 * pad.thickness_m;
  const double closed_half_span = 0.5 * cmd.width_m + pad.thickness_m;
  s.carried_radius_m = std::max(reach_m, std::hypot(closed_half_span, s.pad_half_width_m)) + xy;
  s.open_radius_m = std::hypot(s.open_half_span_m, s.pad_half_width_m) + xy;
  return s;
}

// How far a release would press into the scene, metres (<= 0: clear): the open pads (a
// rectangle along the jaw axis at the fingertip p_release, whose lowest point is the
// fingertip) and, with a footprint, the object (its rectangle at p_object_xy along
// object_axis_rad, its bottom as far below the fingertip as at the grasp).
double ReleasePenetration(const SceneContext& s, const GraspPlaceCommand& cmd,
                          const Eigen::Vector3d& p_release, double jaw_yaw_rad,
                          const std::optional<Eigen::Vector2d>& p_object_xy,
                          double object_axis_rad) {
  // Both footprints grown by a cell: a perceived footprint comes out a few millimetres short of
  // the object (its mask's edge pixels), so does a neighbour's in the height map.
  constexpr double kGrowM = 0.005;
  // The jaw (closing) axis of robot::TopDownRotation at yaw points along yaw + pi/2 from +x.
  const double pads_top =
      s.others.MaxZInRectangle(p_release.head<2>(), jaw_yaw_rad + std::numbers::pi / 2,
                               s.open_half_span_m + kGrowM, s.pad_half_width_m + kGrowM);
  double penetration = pads_top - p_release.z();
  if (p_object_xy && cmd.object && cmd.object->length_m > 0.0) {
    const double bottom_z = p_release.z() - (cmd.p_BG.z() - s.others.table_z_m());
    const double object_top =
        s.others.MaxZInRectangle(*p_object_xy, object_axis_rad, 0.5 * cmd.object->length_m + kGrowM,
                                 0.5 * cmd.object->width_m + kGrowM);
    if (object_top > s.others.table_z_m()) {
      penetration = std::max(penetration, object_top - bottom_z);
    }
  }
  return penetration;
}

// A candidate release that puts the object's centre on the place point.
struct CentredRelease {
  double turn_rad = 0.0;                              // object turn, grasp -> release
  Eigen::Vector2d p_BF_xy = Eigen::Vector2d::Zero();  // fingertip at the release
  JointVector q_hover = JointVector::Zero();          // place hover, jaw held at the turn
  double jaw_yaw_rad = 0.0;                           // the jaw yaw held from the hover down
  double overhang_m = 0.0;
  double wrist_travel_rad = 0.0;  // from the lift pose
  // With a scene: how far the release presses into it (<= 0 clear), and how far the object's
  // centre lies from the requested place point.
  double penetration_m = -1.0;
  Eigen::Vector2d offset_xy = Eigen::Vector2d::Zero();
};

// Offsets of the place point tried, ring by ring, when the requested one meets the scene:
// 8 directions at 2, 4, 6 and 8 cm.
std::vector<std::vector<Eigen::Vector2d>> PlaceOffsetRings(bool with_scene) {
  std::vector<std::vector<Eigen::Vector2d>> rings = {{Eigen::Vector2d::Zero()}};
  if (!with_scene) return rings;
  constexpr int kDirections = 8;
  for (double r : {0.02, 0.04, 0.06, 0.08}) {
    std::vector<Eigen::Vector2d> ring;
    for (int k = 0; k < kDirections; ++k) {
      const double a = 2.0 * kPi * k / kDirections;
      ring.emplace_back(r * std::cos(a), r * std::sin(a));
    }
    rings.push_back(std::move(ring));
  }
  return rings;
}

// The best release that centres cmd.object on target_xy (see PlanGraspAndPlace), or nullopt.
// With a scene, releases that meet it lose to those that do not, and when none at the
// requested point is clear the point moves out ring by ring within the zone.
std::optional<CentredRelease> ChooseCentredRelease(const GraspPlaceCommand& cmd,
                                                   const PlannerConfig& config, const Zone& zone,
                                                   const Eigen::Vector2d& target_xy,
                                                   double release_z, const JointVector& q_lift,
                                                   const SceneContext* scene) {
  const BaseFootprint& object = *cmd.object;
  const Eigen::Vector2d r = object.p_BCenter_xy - cmd.p_BG.head<2>();
  const double grasp_yaw = JawYaw(q_lift);
  std::vector<double> turns;
  if (cmd.place_yaw_rad) {
    turns = {*cmd.place_yaw_rad - cmd.yaw_rad};
  } else {
    turns = {0.0};
    // Turns are only worth their wrist travel when the fit can be judged.
    if (object.length_m > 0.0) {
      const double diagonal = std::atan2(zone.size_m.y(), zone.size_m.x());
      for (double axis : {zone.yaw_rad, zone.yaw_rad + kPi / 2, zone.yaw_rad + diagonal,
                          zone.yaw_rad - diagonal}) {
        turns.push_back(axis - object.axis_angle_rad);
      }
    }
  }
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  std::optional<CentredRelease> best;
  // Clear first (with a scene), then less overhang (1 mm resolution), then less wrist travel.
  const auto better = [](const CentredRelease& c, const CentredRelease& b) {
    const bool c_clear = c.penetration_m <= 0.0;
    const bool b_clear = b.penetration_m <= 0.0;
    if (c_clear != b_clear) return c_clear;
    if (!c_clear && std::abs(c.penetration_m - b.penetration_m) > 1e-3) {
      return c.penetration_m < b.penetration_m;
    }
    if (std::abs(c.overhang_m - b.overhang_m) > 1e-3) return c.overhang_m < b.overhang_m;
    return c.wrist_travel_rad < b.wrist_travel_rad;
  };
  for (const std::vector<Eigen::Vector2d>& ring : PlaceOffsetRings(scene != nullptr)) {
    for (const Eigen::Vector2d& offset : ring) {
      const Eigen::Vector2d place_xy = target_xy + offset;
      if (!InsideZone(zone, place_xy)) continue;
      for (double turn0 : turns) {
        for (double twin : {0.0, kPi}) {
          CentredRelease c;
          c.offset_xy = offset;
          c.turn_rad = WrapAngle(turn0 + twin);
          c.p_BF_xy = place_xy - Rotate(c.turn_rad, r);
          if (!InsideZone(zone, c.p_BF_xy)) continue;
          const Eigen::Vector3d p_release(c.p_BF_xy.x(), c.p_BF_xy.y(), release_z);
          const Eigen::Vector3d p_hover = p_release + config.place_hover_height_m * up;
          if (!CheckFingertipPosition(config.envelope, p_release, "place point").ok() ||
              !CheckFingertipPosition(config.envelope, p_hover, "place hover").ok()) {
            continue;
          }
          c.jaw_yaw_rad = grasp_yaw + c.turn_rad;
          absl::StatusOr<JointVector> q = SolveTopDownIkExactYaw(p_hover, c.jaw_yaw_rad, q_lift);
          if (!q.ok()) continue;
          c.q_hover = *q;
          c.wrist_travel_rad =
              std::abs(c.q_hover[robot::kWristRotate] - q_lift[robot::kWristRotate]);
          c.overhang_m =
              object.length_m > 0.0
                  ? std::max(0.0, Overhang(zone, place_xy, object.axis_angle_rad + c.turn_rad,
                                           object.length_m, object.width_m))
                  : 0.0;
          if (scene != nullptr) {
            c.penetration_m = ReleasePenetration(*scene, cmd, p_release, c.jaw_yaw_rad, place_xy,
                                                 object.axis_angle_rad + c.turn_rad);
          }
          if (!best || better(c, *best)) best = c;
        }
      }
    }
    // The nearest ring with a clear release wins.
    if (best && best->penetration_m <= 0.0) break;
  }
  return best;
}

// Scene clearance: a path found too low is raised by its deficit plus this, at most
// kMaxRaises times (each raise also changes the joint path, hence the loop).
constexpr double kRaiseStepM = 0.005;
constexpr int kMaxRaises = 6;
// A release that would meet the scene lets go this far above it.
constexpr double kReleaseDropMarginM = 0.003;

bool IsTopDown(const JointVector& q) {
  const Eigen::Isometry3d X_BF = robot::FingertipPose(q);
  const Eigen::AngleAxisd tilt(robot::TopDownRotation(JawYaw(q)).transpose() * X_BF.linear());
  return tilt.angle() < kTopDownTolRad;
}

// PRE_GRASP with a scene: a top-down start lower than the scene around it (where a guard stop
// left the arm among objects) first rises straight up out of it (unguarded: it leaves what
// the arm touches), then the joint move goes to a hover raised until its sweep, open pads
// around the fingertip, clears the whole scene (the target included) by the margin.
absl::Status AddClearApproach(PlanBuilder& b, const GraspPlaceCommand& cmd,
                              const PlannerConfig& config, const SceneContext& s,
                              const GripperCommand& open) {
  const SceneHeightMap& full = *cmd.scene;
  const Eigen::Vector3d p_BStart = robot::FingertipPose(b.q()).translation();
  const double rise_z =
      std::min(full.MaxZInDisc(p_BStart.head<2>(), s.open_radius_m) + s.margin_m, s.max_z_m);
  if (IsTopDown(b.q()) && p_BStart.z() < rise_z) {
    // Where no straight line is feasible the joint move goes directly (as AddSleepFromHere).
    (void)b.AddLine(PhaseKind::kPreGrasp, Eigen::Vector3d(p_BStart.x(), p_BStart.y(), rise_z),
                    JawYaw(b.q()), open, /*guarded=*/false);
  }
  Eigen::Vector3d p_hover = cmd.p_BG + config.pre_grasp_height_m * Eigen::Vector3d::UnitZ();
  std::optional<JointVector> q_hover;
  for (int i = 0; i < kMaxRaises; ++i) {
    absl::StatusOr<JointVector> q = robot::SolveTopDownIk(p_hover, cmd.yaw_rad, b.q());
    if (!q.ok() || !CheckFingertipPosition(config.envelope, p_hover, "pre-grasp hover").ok()) {
      if (q_hover) break;  // keep the highest feasible hover
      RETURN_IF_ERROR(q.status());
    }
    q_hover = *q;
    ASSIGN_OR_RETURN(const std::vector<JointVector> sweep, b.SweepOf(b.q(), *q_hover));
    const double deficit = full.PathDeficit(sweep, s.open_radius_m, 0.0, s.margin_m);
    const double z = std::min(p_hover.z() + deficit + kRaiseStepM, s.max_z_m);
    if (deficit <= 0.0 || z <= p_hover.z() + 1e-4) break;
    p_hover.z() = z;
  }
  return b.AddJointMove(PhaseKind::kPreGrasp, *q_hover, open);
}

// Where LIFT ends and TRANSPORT goes.
struct TransportPlan {
  Eigen::Vector3d p_lift = Eigen::Vector3d::Zero();  // straight above the grasp point
  JointVector q_place_hover = JointVector::Zero();   // straight above the release, same height
};

// LIFT and TRANSPORT with a scene: one height for the lift's end and the place hover, from
// the fixed ones (lift_height_m, min_hover_z_m) up until the transport's sweep clears the
// scene without the carried object, the carried object's reach around the fingertip and its
// hang below it, by the margin (at most max_clearance_height_m above the table).
absl::StatusOr<TransportPlan> ClearTransport(const PlanBuilder& b, const GraspPlaceCommand& cmd,
                                             const PlannerConfig& config, const SceneContext& s,
                                             const JointVector& q_grasp,
                                             const Eigen::Vector2d& p_BRelease_xy,
                                             double place_yaw_rad, double min_hover_z_m) {
  double z = std::max(cmd.p_BG.z() + config.lift_height_m, min_hover_z_m);
  std::optional<TransportPlan> best;
  for (int i = 0; i < kMaxRaises; ++i) {
    TransportPlan t;
    t.p_lift = Eigen::Vector3d(cmd.p_BG.x(), cmd.p_BG.y(), z);
    const Eigen::Vector3d p_hover(p_BRelease_xy.x(), p_BRelease_xy.y(), z);
    absl::StatusOr<JointVector> q_lift = robot::SolveTopDownIk(t.p_lift, cmd.yaw_rad, q_grasp);
    absl::StatusOr<JointVector> q_hover =
        q_lift.ok() ? SolveTopDownIkExactYaw(p_hover, place_yaw_rad, *q_lift) : q_lift.status();
    absl::Status feasible = q_hover.status();
    if (feasible.ok()) feasible = CheckFingertipPosition(config.envelope, t.p_lift, "lift point");
    if (feasible.ok()) feasible = CheckFingertipPosition(config.envelope, p_hover, "place hover");
    if (!feasible.ok()) {
      if (best) break;  // keep the highest feasible height
      return InPhase(PhaseKind::kTransport, feasible);
    }
    t.q_place_hover = *q_hover;
    best = t;
    ASSIGN_OR_RETURN(const std::vector<JointVector> sweep, b.SweepOf(*q_lift, *q_hover));
    const double deficit = s.others.PathDeficit(sweep, s.carried_radius_m, s.hang_m, s.margin_m);
    const double z_next = std::min(z + deficit + kRaiseStepM, s.max_z_m);
    if (deficit <= 0.0 || z_next <= z + 1e-4) break;
    z = z_next;
  }
  return *best;
}

// The height above p_from (B) from which the joint move to sleep, open pads around the
// fingertip, clears `map` by the margin: p_from's own height or higher, up to max_z_m (the
// highest feasible one tried when none clears). The jaw yaw is held at yaw_rad.
absl::StatusOr<double> SleepClearHeight(const PlanBuilder& b, const PlannerConfig& config,
                                        const SceneContext& s, const SceneHeightMap& map,
                                        const Eigen::Vector3d& p_from, double yaw_rad) {
  double z = p_from.z();
  double best = z;
  for (int i = 0; i < kMaxRaises; ++i) {
    const Eigen::Vector3d p(p_from.x(), p_from.y(), z);
    absl::StatusOr<JointVector> q = SolveTopDownIkExactYaw(p, yaw_rad, b.q());
    if (!q.ok() || !CheckFingertipPosition(config.envelope, p, "retreat point").ok()) break;
    best = z;
    ASSIGN_OR_RETURN(const std::vector<JointVector> sweep,
                     b.SweepOf(*q, robot::Wx250s().sleep_pose_rad));
    const double deficit = map.PathDeficit(sweep, s.open_radius_m, 0.0, s.margin_m);
    const double z_next = std::min(z + deficit + kRaiseStepM, s.max_z_m);
    if (deficit <= 0.0 || z_next <= z + 1e-4) break;
    z = z_next;
  }
  return best;
}

// RETREAT's height with a scene: from p_retreat up until the move to sleep clears the scene,
// the placed object now at its release (its top as high above the release as at the grasp).
absl::StatusOr<double> ClearRetreatHeight(const PlanBuilder& b, const GraspPlaceCommand& cmd,
                                          const PlannerConfig& config, const SceneContext& s,
                                          const Placement& placement,
                                          const Eigen::Vector3d& p_retreat, double place_yaw_rad) {
  SceneHeightMap after = s.others;
  const Eigen::Vector3d p_release = robot::FingertipPose(b.q()).translation();
  const double placed_top_z = s.carried_top_z_m + (p_release.z() - cmd.p_BG.z());
  if (placement.p_BObject_xy && cmd.object && cmd.object->length_m > 0.0) {
    after.RaiseRectangle(*placement.p_BObject_xy, cmd.object->axis_angle_rad + placement.turn_rad,
                         0.5 * cmd.object->length_m, 0.5 * cmd.object->width_m, placed_top_z);
  } else {
    after.RaiseRectangle(p_release.head<2>(), 0.0, 0.5 * cmd.width_m, 0.5 * cmd.width_m,
                         placed_top_z);
  }
  return SleepClearHeight(b, config, s, after, p_retreat, place_yaw_rad);
}

// The empty-grasp recovery with a scene: from the end of LIFT (the target still where it was)
// up until the move to sleep clears the whole scene, then to sleep.
absl::Status AddClearSleepFromLift(PlanBuilder& b, const GraspPlaceCommand& cmd,
                                   const PlannerConfig& config, const SceneContext& s,
                                   const GripperCommand& open) {
  const Eigen::Vector3d p_lift = robot::FingertipPose(b.q()).translation();
  ASSIGN_OR_RETURN(const double z,
                   SleepClearHeight(b, config, s, *cmd.scene, p_lift, JawYaw(b.q())));
  if (z > p_lift.z() + 1e-4) {
    RETURN_IF_ERROR(b.AddLine(PhaseKind::kSleep, Eigen::Vector3d(p_lift.x(), p_lift.y(), z),
                              JawYaw(b.q()), open));
  }
  return b.AddSleepFromHere(open);
}

// The release a grasp-and-place ends with (see PlanGraspAndPlace): the fingertip there, the
// place hover above it at place_hover_height_m, the jaw yaw held from the hover down, and what
// Placement reports of it (p_BRelease included; not the heights TRANSPORT and RETREAT choose).
struct ReleasePlan {
  Eigen::Vector3d p_BRelease = Eigen::Vector3d::Zero();
  JointVector q_place_hover = JointVector::Zero();
  double yaw_rad = 0.0;
  Placement placement;
};

// The object's centre on the place point if it can be, else the grasp point; with a scene,
// a release that still meets it lets go above it (a short drop, not a push).
absl::StatusOr<ReleasePlan> PlanRelease(const GraspPlaceCommand& cmd, const PlannerConfig& config,
                                        const Zone& zone, const JointVector& q_lift,
                                        const SceneContext* scene) {
  const Eigen::Vector2d target_xy = cmd.p_BPlace_xy.value_or(zone.center_B);
  const double release_z = cmd.p_BG.z() + config.place_clearance_m;
  ReleasePlan out;
  Placement& placement = out.placement;
  std::optional<CentredRelease> centred;
  if (cmd.object) {
    centred = ChooseCentredRelease(cmd, config, zone, target_xy, release_z, q_lift, scene);
  }
  Eigen::Vector3d p_release(target_xy.x(), target_xy.y(), release_z);
  absl::StatusOr<JointVector> q_place_hover;
  if (centred) {
    p_release.head<2>() = centred->p_BF_xy;
    q_place_hover = centred->q_hover;
    placement.object_centred = true;
    placement.release_offset_m = centred->offset_xy.norm();
  } else {
    q_place_hover =
        robot::SolveTopDownIk(p_release + config.place_hover_height_m * Eigen::Vector3d::UnitZ(),
                              cmd.place_yaw_rad.value_or(cmd.yaw_rad), q_lift);
  }
  RETURN_IF_ERROR(InPhase(PhaseKind::kTransport, q_place_hover.status()));
  out.q_place_hover = *q_place_hover;
  out.yaw_rad = JawYaw(*q_place_hover);
  placement.yaw_rad = out.yaw_rad;
  placement.turn_rad = WrapAngle(out.yaw_rad - JawYaw(q_lift));
  if (cmd.object) {
    const Eigen::Vector2d r = cmd.object->p_BCenter_xy - cmd.p_BG.head<2>();
    placement.p_BObject_xy = p_release.head<2>() + Rotate(placement.turn_rad, r);
    if (cmd.object->length_m > 0.0) {
      placement.overhang_m = std::max(0.0, Overhang(zone, *placement.p_BObject_xy,
                                                    cmd.object->axis_angle_rad + placement.turn_rad,
                                                    cmd.object->length_m, cmd.object->width_m));
    }
  }
  if (scene != nullptr) {
    const double penetration =
        ReleasePenetration(*scene, cmd, p_release, out.yaw_rad, placement.p_BObject_xy,
                           cmd.object ? cmd.object->axis_angle_rad + placement.turn_rad : 0.0);
    if (penetration > 0.0) {
      placement.release_blocked_m = penetration;
      p_release.z() = std::min(p_release.z() + penetration + kReleaseDropMarginM,
                               cmd.p_BG.z() + config.lift_height_m);
    }
  }
  out.p_BRelease = p_release;
  placement.p_BRelease = p_release;
  return out;
}

// PRE_GRASP without a scene: a joint move to the hover pre_grasp_height_m above the grasp.
absl::Status AddApproach(PlanBuilder& b, const GraspPlaceCommand& cmd, const PlannerConfig& config,
                         const GripperCommand& open) {
  ASSIGN_OR_RETURN(
      const JointVector q_hover,
      robot::SolveTopDownIk(cmd.p_BG + config.pre_grasp_height_m * Eigen::Vector3d::UnitZ(),
                            cmd.yaw_rad, b.q()));
  return b.AddJointMove(PhaseKind::kPreGrasp, q_hover, open);
}

}  // namespace

const char* PhaseName(PhaseKind kind) {
  switch (kind) {
    case PhaseKind::kOpen:
      return "OPEN";
    case PhaseKind::kPreGrasp:
      return "PRE_GRASP";
    case PhaseKind::kDescend:
      return "DESCEND";
    case PhaseKind::kClose:
      return "CLOSE";
    case PhaseKind::kLift:
      return "LIFT";
    case PhaseKind::kTransport:
      return "TRANSPORT";
    case PhaseKind::kPlaceDescend:
      return "PLACE_DESCEND";
    case PhaseKind::kRelease:
      return "RELEASE";
    case PhaseKind::kRetreat:
      return "RETREAT";
    case PhaseKind::kSleep:
      return "SLEEP";
    case PhaseKind::kMove:
      return "MOVE";
    case PhaseKind::kUnspecified:
      break;
  }
  return "UNSPECIFIED";
}

absl::Duration MotionPlan::nominal_duration() const {
  absl::Duration d = absl::ZeroDuration();
  for (const Phase& p : phases) d += p.nominal_duration;
  return d;
}

int MotionPlan::num_goals() const {
  int n = 0;
  for (const Phase& p : phases) n += static_cast<int>(p.goals.size());
  return n;
}

absl::Status ValidatePlannerConfig(const PlannerConfig& c) {
  RETURN_IF_ERROR(ValidateEnvelope(c.envelope));
  const double dt = absl::ToDoubleSeconds(c.control_period);
  if (!(dt >= 1e-4 && dt <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("control_period must be in [0.1 ms, 1 s], got ",
                                                   absl::FormatDuration(c.control_period)));
  }
  auto positive = [](double x, const char* name) -> absl::Status {
    if (!std::isfinite(x) || x <= 0.0) {
      return absl::InvalidArgumentError(absl::StrCat(name, " must be > 0, got ", x));
    }
    return absl::OkStatus();
  };
  auto non_negative = [](double x, const char* name) -> absl::Status {
    if (!std::isfinite(x) || x < 0.0) {
      return absl::InvalidArgumentError(absl::StrCat(name, " must be >= 0, got ", x));
    }
    return absl::OkStatus();
  };
  RETURN_IF_ERROR(positive(c.cartesian.max_speed_m_s, "cartesian.max_speed_m_s"));
  RETURN_IF_ERROR(positive(c.cartesian.max_acceleration_m_s2, "cartesian.max_acceleration_m_s2"));
  RETURN_IF_ERROR(positive(c.pre_grasp_height_m, "pre_grasp_height_m"));
  RETURN_IF_ERROR(positive(c.lift_height_m, "lift_height_m"));
  RETURN_IF_ERROR(positive(c.place_hover_height_m, "place_hover_height_m"));
  RETURN_IF_ERROR(non_negative(c.place_clearance_m, "place_clearance_m"));
  RETURN_IF_ERROR(positive(c.retreat_height_m, "retreat_height_m"));
  RETURN_IF_ERROR(positive(c.sleep_clearance_m, "sleep_clearance_m"));
  RETURN_IF_ERROR(non_negative(c.width_clearance_m, "width_clearance_m"));
  if (!std::isfinite(c.finger_pad_thickness_m) || c.finger_pad_thickness_m < 0.0 ||
      c.finger_pad_thickness_m >= robot::Wx250s().gripper.finger_min_m) {
    return absl::InvalidArgumentError(absl::StrCat(
        "finger_pad_thickness_m must be in [0, 0.015), got ", c.finger_pad_thickness_m));
  }
  RETURN_IF_ERROR(positive(c.scene_margin_m, "scene_margin_m"));
  RETURN_IF_ERROR(non_negative(c.scene_xy_margin_m, "scene_xy_margin_m"));
  RETURN_IF_ERROR(positive(c.max_clearance_height_m, "max_clearance_height_m"));
  if (!std::isfinite(c.carried_tilt_fraction) || c.carried_tilt_fraction < 0.0 ||
      c.carried_tilt_fraction > 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("carried_tilt_fraction must be in [0, 1], got ", c.carried_tilt_fraction));
  }
  if (!InUnitInterval(c.squeeze_effort_fraction)) {
    return absl::InvalidArgumentError(
        absl::StrCat("squeeze_effort_fraction must be in (0, 1], got ", c.squeeze_effort_fraction));
  }
  if (c.gripper_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("gripper_timeout must be positive");
  }
  return absl::OkStatus();
}

absl::StatusOr<Zone> FindZone(const std::vector<Zone>& zones, const std::string& name) {
  for (const Zone& z : zones) {
    if (z.name == name) return z;
  }
  std::string known;
  for (const Zone& z : zones) absl::StrAppend(&known, known.empty() ? "" : ", ", z.name);
  return absl::InvalidArgumentError(
      absl::StrCat("unknown zone \"", name, "\" (known: ", known.empty() ? "none" : known, ")"));
}

absl::Status ValidateGraspPlaceCommand(const GraspPlaceCommand& cmd, const PlannerConfig& config) {
  if (!cmd.p_BG.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat("p_BG must be finite, got (", cmd.p_BG.x(), ", ",
                                                   cmd.p_BG.y(), ", ", cmd.p_BG.z(), ")"));
  }
  if (!std::isfinite(cmd.yaw_rad)) {
    return absl::InvalidArgumentError(absl::StrCat("yaw_rad must be finite, got ", cmd.yaw_rad));
  }
  if (!std::isfinite(cmd.width_m) || cmd.width_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("width_m must be positive and finite, got ", cmd.width_m));
  }
  if (cmd.place_yaw_rad && !std::isfinite(*cmd.place_yaw_rad)) {
    return absl::InvalidArgumentError("place_yaw_rad must be finite");
  }
  if (cmd.p_BPlace_xy && !cmd.p_BPlace_xy->allFinite()) {
    return absl::InvalidArgumentError("p_BPlace_xy must be finite");
  }
  if (cmd.object) {
    if (!cmd.object->p_BCenter_xy.allFinite()) {
      return absl::InvalidArgumentError("object.p_BCenter_xy must be finite");
    }
    if (!std::isfinite(cmd.object->axis_angle_rad)) {
      return absl::InvalidArgumentError("object.axis_angle_rad must be finite");
    }
    if (!std::isfinite(cmd.object->length_m) || cmd.object->length_m < 0.0 ||
        !std::isfinite(cmd.object->width_m) || cmd.object->width_m < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("object.length_m and object.width_m must be finite and >= 0, got ",
                       cmd.object->length_m, " and ", cmd.object->width_m));
    }
  }
  RETURN_IF_ERROR(CheckVelocityScale(cmd.velocity_scale));
  // The jaws: each finger travels finger_min..finger_max from the centre and must clear the
  // object by width_clearance_m on the way down.
  const robot::GripperDescription& g = robot::Wx250s().gripper;
  const double pad = config.finger_pad_thickness_m;
  const double min_width = 2.0 * (g.finger_min_m - pad);
  const double max_width = 2.0 * (g.finger_max_m - pad - config.width_clearance_m);
  if (cmd.width_m < min_width - 1e-9 || cmd.width_m > max_width + 1e-9) {
    return absl::OutOfRangeError(
        absl::StrFormat("width_m %.4f m is outside the jaws' travel [%.4f, %.4f] m", cmd.width_m,
                        min_width, max_width));
  }
  ASSIGN_OR_RETURN(const Zone zone, FindZone(config.zones, cmd.zone));
  if (cmd.p_BPlace_xy) {
    // Zone frame: centre, rotated by yaw.
    const Eigen::Vector2d d = *cmd.p_BPlace_xy - zone.center_B;
    const double c = std::cos(zone.yaw_rad);
    const double s = std::sin(zone.yaw_rad);
    const Eigen::Vector2d local(c * d.x() + s * d.y(), -s * d.x() + c * d.y());
    if (std::abs(local.x()) > 0.5 * zone.size_m.x() + 1e-9 ||
        std::abs(local.y()) > 0.5 * zone.size_m.y() + 1e-9) {
      return absl::InvalidArgumentError(
          absl::StrFormat("p_BPlace_xy (%.4f, %.4f) is outside zone \"%s\"", cmd.p_BPlace_xy->x(),
                          cmd.p_BPlace_xy->y(), zone.name));
    }
  }
  // Targets inside the envelope.
  const SafetyEnvelope& e = config.envelope;
  RETURN_IF_ERROR(CheckFingertipPosition(e, cmd.p_BG, "grasp point p_BG"));
  RETURN_IF_ERROR(CheckFingertipPosition(
      e, cmd.p_BG + Eigen::Vector3d(0, 0, config.pre_grasp_height_m), "pre-grasp hover"));
  RETURN_IF_ERROR(CheckFingertipPosition(e, cmd.p_BG + Eigen::Vector3d(0, 0, config.lift_height_m),
                                         "lift point"));
  const Eigen::Vector2d place_xy = cmd.p_BPlace_xy.value_or(zone.center_B);
  const double release_z = cmd.p_BG.z() + config.place_clearance_m;
  RETURN_IF_ERROR(CheckFingertipPosition(e, Eigen::Vector3d(place_xy.x(), place_xy.y(), release_z),
                                         "place point"));
  RETURN_IF_ERROR(CheckFingertipPosition(
      e, Eigen::Vector3d(place_xy.x(), place_xy.y(), release_z + config.place_hover_height_m),
      "place hover"));
  return absl::OkStatus();
}

absl::StatusOr<MotionPlan> PlanGraspAndPlace(const GraspPlaceCommand& cmd,
                                             const JointVector& q_start,
                                             const PlannerConfig& config) {
  RETURN_IF_ERROR(ValidatePlannerConfig(config));
  RETURN_IF_ERROR(ValidateGraspPlaceCommand(cmd, config));
  RETURN_IF_ERROR(CheckStart(config, q_start));
  ASSIGN_OR_RETURN(const Zone zone, FindZone(config.zones, cmd.zone));
  std::optional<SceneContext> scene;
  if (cmd.scene != nullptr && config.use_scene_clearance) scene = MakeSceneContext(cmd, config);

  // Key fingertip positions.
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d p_lift = cmd.p_BG + config.lift_height_m * up;

  const double effort = config.squeeze_effort_fraction;
  const GripperCommand open = Gripper(GripperCommand::Mode::kOpen, effort);
  const GripperCommand squeeze = Gripper(GripperCommand::Mode::kClose, effort);

  PlanBuilder b(config, q_start, cmd.velocity_scale);
  b.AddGripper(PhaseKind::kOpen, open);
  RETURN_IF_ERROR(InPhase(PhaseKind::kPreGrasp, scene
                                                    ? AddClearApproach(b, cmd, config, *scene, open)
                                                    : AddApproach(b, cmd, config, open)));
  RETURN_IF_ERROR(
      InPhase(PhaseKind::kDescend, b.AddLine(PhaseKind::kDescend, cmd.p_BG, cmd.yaw_rad, open)));
  b.AddGripper(PhaseKind::kClose, squeeze);
  const JointVector q_grasp = b.q();

  // The release, chosen from the lift pose of the fixed lift height (the seed and the jaw's yaw).
  absl::StatusOr<JointVector> q_lift0 = robot::SolveTopDownIk(p_lift, cmd.yaw_rad, q_grasp);
  RETURN_IF_ERROR(InPhase(PhaseKind::kLift, q_lift0.status()));
  ASSIGN_OR_RETURN(ReleasePlan release,
                   PlanRelease(cmd, config, zone, *q_lift0, scene ? &*scene : nullptr));
  const Eigen::Vector3d& p_release = release.p_BRelease;
  const double place_yaw = release.yaw_rad;
  Placement& placement = release.placement;

  // LIFT, and TRANSPORT at the height that clears the scene under the swept path.
  TransportPlan transport;
  if (scene) {
    ASSIGN_OR_RETURN(transport,
                     ClearTransport(b, cmd, config, *scene, q_grasp, p_release.head<2>(), place_yaw,
                                    p_release.z() + config.place_hover_height_m));
  } else {
    transport.p_lift = p_lift;
    transport.q_place_hover = release.q_place_hover;
  }
  RETURN_IF_ERROR(InPhase(PhaseKind::kLift,
                          b.AddLine(PhaseKind::kLift, transport.p_lift, cmd.yaw_rad, squeeze)));
  if (cmd.end_at_sleep) {
    b.BeginRecovery();
    RETURN_IF_ERROR(
        InPhase(PhaseKind::kSleep, scene ? AddClearSleepFromLift(b, cmd, config, *scene, open)
                                         : b.AddSleepFromHere(open)));
    b.EndRecovery();
  }
  RETURN_IF_ERROR(InPhase(PhaseKind::kTransport,
                          b.AddJointMove(PhaseKind::kTransport, transport.q_place_hover, squeeze)));
  RETURN_IF_ERROR(InPhase(PhaseKind::kPlaceDescend,
                          b.AddLine(PhaseKind::kPlaceDescend, p_release, place_yaw, squeeze)));
  b.AddGripper(PhaseKind::kRelease, open);
  Eigen::Vector3d p_retreat = p_release + config.retreat_height_m * up;
  if (scene && cmd.end_at_sleep) {
    ASSIGN_OR_RETURN(p_retreat.z(),
                     ClearRetreatHeight(b, cmd, config, *scene, placement, p_retreat, place_yaw));
  }
  RETURN_IF_ERROR(
      InPhase(PhaseKind::kRetreat, b.AddLine(PhaseKind::kRetreat, p_retreat, place_yaw, open)));
  if (cmd.end_at_sleep) {
    RETURN_IF_ERROR(
        InPhase(PhaseKind::kSleep,
                b.AddJointMove(PhaseKind::kSleep, robot::Wx250s().sleep_pose_rad, open)));
  }
  ASSIGN_OR_RETURN(MotionPlan plan, b.Finish());
  if (scene) {
    placement.transport_z_m = transport.p_lift.z();
    placement.retreat_z_m = p_retreat.z();
  }
  plan.placement = placement;
  return plan;
}

absl::StatusOr<MotionPlan> PlanMoveToJoints(const JointVector& q_goal, const JointVector& q_start,
                                            const PlannerConfig& config, GripperCommand gripper,
                                            double velocity_scale) {
  RETURN_IF_ERROR(ValidatePlannerConfig(config));
  RETURN_IF_ERROR(CheckVelocityScale(velocity_scale));
  if (!q_goal.allFinite()) return absl::InvalidArgumentError("q_goal_rad: not finite");
  RETURN_IF_ERROR(CheckStart(config, q_start));
  if (absl::Status s = CheckConfiguration(config.envelope, q_goal); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("goal configuration: ", s.message()));
  }
  PlanBuilder b(config, q_start, velocity_scale);
  RETURN_IF_ERROR(InPhase(PhaseKind::kMove, b.AddJointMove(PhaseKind::kMove, q_goal, gripper)));
  return b.Finish();
}

absl::StatusOr<MotionPlan> PlanMoveToPose(const Eigen::Isometry3d& X_BF, const JointVector& q_start,
                                          const PlannerConfig& config, GripperCommand gripper,
                                          double velocity_scale) {
  if (!X_BF.matrix().allFinite()) return absl::InvalidArgumentError("X_BF: not finite");
  RETURN_IF_ERROR(ValidatePlannerConfig(config));
  RETURN_IF_ERROR(CheckFingertipPosition(config.envelope, X_BF.translation(), "target X_BF"));
  if (!q_start.allFinite()) return absl::InvalidArgumentError("q_start_rad: not finite");
  absl::StatusOr<JointVector> q_goal = robot::SolveIk(X_BF, q_start);
  RETURN_IF_ERROR(InPhase(PhaseKind::kMove, q_goal.status()));
  return PlanMoveToJoints(*q_goal, q_start, config, gripper, velocity_scale);
}

absl::StatusOr<MotionPlan> PlanSleep(const JointVector& q_start, const PlannerConfig& config,
                                     double velocity_scale) {
  RETURN_IF_ERROR(ValidatePlannerConfig(config));
  RETURN_IF_ERROR(CheckVelocityScale(velocity_scale));
  const PlannerConfig recovery = RecoveryFrom(config, q_start);
  RETURN_IF_ERROR(CheckStart(recovery, q_start));
  PlanBuilder b(recovery, q_start, velocity_scale);
  GripperCommand hold;
  RETURN_IF_ERROR(InPhase(PhaseKind::kSleep, b.AddSleepFromHere(hold)));
  return b.Finish();
}

absl::Status CheckPlan(const MotionPlan& plan, const SafetyEnvelope& envelope) {
  if (!plan.q_start_rad.allFinite()) return absl::InvalidArgumentError("plan start: not finite");
  if (absl::Status s = CheckConfiguration(envelope, plan.q_start_rad); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("plan start: ", s.message()));
  }
  JointVector q = plan.q_start_rad;
  for (size_t i = 0; i < plan.phases.size(); ++i) {
    const Phase& phase = plan.phases[i];
    const std::string what = absl::StrCat("phase ", i, " (", PhaseName(phase.kind), ")");
    if ((phase.q_start_rad - q).cwiseAbs().maxCoeff() > kContinuityTolRad) {
      return absl::FailedPreconditionError(
          absl::StrCat(what, " does not start where the previous phase ended"));
    }
    std::vector<JointVector> goals;
    goals.reserve(phase.goals.size());
    for (const ArmGoal& g : phase.goals) goals.push_back(g.position_rad);
    RETURN_IF_ERROR(CheckGoalSequence(envelope, q, goals, plan.control_period, what));
    if (!goals.empty() &&
        (goals.back() - phase.q_end_rad).cwiseAbs().maxCoeff() > kContinuityTolRad) {
      return absl::FailedPreconditionError(absl::StrCat(what, " does not end at q_end_rad"));
    }
    if (goals.empty() && (phase.q_end_rad - q).cwiseAbs().maxCoeff() > kContinuityTolRad) {
      return absl::FailedPreconditionError(absl::StrCat(what, " (gripper) moves the arm"));
    }
    q = phase.q_end_rad;
  }
  // Recovery phases start at the end of the phase after the first CLOSE.
  if (!plan.on_empty_grasp.empty()) {
    size_t close = 0;
    while (close < plan.phases.size() && plan.phases[close].kind != PhaseKind::kClose) ++close;
    if (close + 1 >= plan.phases.size()) {
      return absl::FailedPreconditionError("on_empty_grasp phases without CLOSE and a phase after");
    }
    MotionPlan recovery;
    recovery.control_period = plan.control_period;
    recovery.q_start_rad = plan.phases[close + 1].q_end_rad;
    recovery.phases = plan.on_empty_grasp;
    if (absl::Status s = CheckPlan(recovery, envelope); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("empty-grasp recovery: ", s.message()));
    }
  }
  return absl::OkStatus();
}

}  // namespace clasp::controller
