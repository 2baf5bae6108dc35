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

// A candidate release that puts the object's centre on the place point.
struct CentredRelease {
  double turn_rad = 0.0;                              // object turn, grasp -> release
  Eigen::Vector2d p_BF_xy = Eigen::Vector2d::Zero();  // fingertip at the release
  JointVector q_hover = JointVector::Zero();          // place hover, jaw held at the turn
  double overhang_m = 0.0;
  double wrist_travel_rad = 0.0;  // from the lift pose
};

// The best release that centres cmd.object on target_xy (see PlanGraspAndPlace), or nullopt.
std::optional<CentredRelease> ChooseCentredRelease(const GraspPlaceCommand& cmd,
                                                   const PlannerConfig& config, const Zone& zone,
                                                   const Eigen::Vector2d& target_xy,
                                                   double release_z, const JointVector& q_lift) {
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
  for (double turn0 : turns) {
    for (double twin : {0.0, kPi}) {
      CentredRelease c;
      c.turn_rad = WrapAngle(turn0 + twin);
      c.p_BF_xy = target_xy - Rotate(c.turn_rad, r);
      if (!InsideZone(zone, c.p_BF_xy)) continue;
      const Eigen::Vector3d p_release(c.p_BF_xy.x(), c.p_BF_xy.y(), release_z);
      const Eigen::Vector3d p_hover = p_release + config.place_hover_height_m * up;
      if (!CheckFingertipPosition(config.envelope, p_release, "place point").ok() ||
          !CheckFingertipPosition(config.envelope, p_hover, "place hover").ok()) {
        continue;
      }
      absl::StatusOr<JointVector> q =
          SolveTopDownIkExactYaw(p_hover, grasp_yaw + c.turn_rad, q_lift);
      if (!q.ok()) continue;
      c.q_hover = *q;
      c.wrist_travel_rad = std::abs(c.q_hover[robot::kWristRotate] - q_lift[robot::kWristRotate]);
      c.overhang_m =
          object.length_m > 0.0
              ? std::max(0.0, Overhang(zone, target_xy, object.axis_angle_rad + c.turn_rad,
                                       object.length_m, object.width_m))
              : 0.0;
      // Less overhang first (1 mm resolution), then less wrist travel.
      const bool better = !best || (std::abs(c.overhang_m - best->overhang_m) > 1e-3
                                        ? c.overhang_m < best->overhang_m
                                        : c.wrist_travel_rad < best->wrist_travel_rad);
      if (better) best = c;
    }
  }
  return best;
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

  // Key fingertip positions.
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d p_hover = cmd.p_BG + config.pre_grasp_height_m * up;
  const Eigen::Vector3d p_lift = cmd.p_BG + config.lift_height_m * up;
  const Eigen::Vector2d target_xy = cmd.p_BPlace_xy.value_or(zone.center_B);
  const double release_z = cmd.p_BG.z() + config.place_clearance_m;

  const double effort = config.squeeze_effort_fraction;
  const GripperCommand open = Gripper(GripperCommand::Mode::kOpen, effort);
  const GripperCommand squeeze = Gripper(GripperCommand::Mode::kClose, effort);

  PlanBuilder b(config, q_start, cmd.velocity_scale);
  b.AddGripper(PhaseKind::kOpen, open);

  absl::StatusOr<JointVector> q_hover = robot::SolveTopDownIk(p_hover, cmd.yaw_rad, b.q());
  RETURN_IF_ERROR(InPhase(PhaseKind::kPreGrasp, q_hover.status()));
  RETURN_IF_ERROR(
      InPhase(PhaseKind::kPreGrasp, b.AddJointMove(PhaseKind::kPreGrasp, *q_hover, open)));
  RETURN_IF_ERROR(
      InPhase(PhaseKind::kDescend, b.AddLine(PhaseKind::kDescend, cmd.p_BG, cmd.yaw_rad, open)));
  b.AddGripper(PhaseKind::kClose, squeeze);
  RETURN_IF_ERROR(
      InPhase(PhaseKind::kLift, b.AddLine(PhaseKind::kLift, p_lift, cmd.yaw_rad, squeeze)));
  if (cmd.end_at_sleep) {
    b.BeginRecovery();
    RETURN_IF_ERROR(InPhase(PhaseKind::kSleep, b.AddSleepFromHere(open)));
    b.EndRecovery();
  }

  // The release: the object's centre on the target if it can be, else the grasp point.
  const JointVector q_lift = b.q();
  Placement placement;
  std::optional<CentredRelease> centred;
  if (cmd.object) {
    centred = ChooseCentredRelease(cmd, config, zone, target_xy, release_z, q_lift);
  }
  Eigen::Vector3d p_release(target_xy.x(), target_xy.y(), release_z);
  absl::StatusOr<JointVector> q_place_hover;
  if (centred) {
    p_release.head<2>() = centred->p_BF_xy;
    q_place_hover = centred->q_hover;
    placement.object_centred = true;
  } else {
    q_place_hover = robot::SolveTopDownIk(p_release + config.place_hover_height_m * up,
                                          cmd.place_yaw_rad.value_or(cmd.yaw_rad), q_lift);
  }
  RETURN_IF_ERROR(InPhase(PhaseKind::kTransport, q_place_hover.status()));
  const double place_yaw = JawYaw(*q_place_hover);
  const Eigen::Vector3d p_retreat = p_release + config.retreat_height_m * up;
  placement.p_BRelease = p_release;
  placement.yaw_rad = place_yaw;
  placement.turn_rad = WrapAngle(place_yaw - JawYaw(q_lift));
  if (cmd.object) {
    const Eigen::Vector2d r = cmd.object->p_BCenter_xy - cmd.p_BG.head<2>();
    placement.p_BObject_xy = p_release.head<2>() + Rotate(placement.turn_rad, r);
    if (cmd.object->length_m > 0.0) {
      placement.overhang_m = std::max(0.0, Overhang(zone, *placement.p_BObject_xy,
                                                    cmd.object->axis_angle_rad + placement.turn_rad,
                                                    cmd.object->length_m, cmd.object->width_m));
    }
  }
  RETURN_IF_ERROR(InPhase(PhaseKind::kTransport,
                          b.AddJointMove(PhaseKind::kTransport, *q_place_hover, squeeze)));
  RETURN_IF_ERROR(InPhase(PhaseKind::kPlaceDescend,
                          b.AddLine(PhaseKind::kPlaceDescend, p_release, place_yaw, squeeze)));
  b.AddGripper(PhaseKind::kRelease, open);
  RETURN_IF_ERROR(
      InPhase(PhaseKind::kRetreat, b.AddLine(PhaseKind::kRetreat, p_retreat, place_yaw, open)));
  if (cmd.end_at_sleep) {
    RETURN_IF_ERROR(
        InPhase(PhaseKind::kSleep,
                b.AddJointMove(PhaseKind::kSleep, robot::Wx250s().sleep_pose_rad, open)));
  }
  ASSIGN_OR_RETURN(MotionPlan plan, b.Finish());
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
