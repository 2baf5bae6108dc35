#include "services/controller/safety_envelope.h"

#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/robot/kinematics.h"

namespace clasp::controller {
namespace {

using robot::JointVector;
using robot::kNumArmJoints;

// Interpolation points per control cycle when checking the path between goals.
constexpr int kPathChecksPerCycle = 4;
// Relative slack on the velocity check (sampled profiles touch the limit exactly).
constexpr double kVelocitySlack = 1e-6;

bool InUnitInterval(double x) { return std::isfinite(x) && x > 0.0 && x <= 1.0; }

}  // namespace

absl::Status ValidateEnvelope(const SafetyEnvelope& e) {
  if (!e.workspace_B.min().allFinite() || !e.workspace_B.max().allFinite() ||
      (e.workspace_B.max() - e.workspace_B.min()).minCoeff() <= 0.0) {
    return absl::InvalidArgumentError("envelope.workspace_B must be a finite, non-empty box");
  }
  if (!std::isfinite(e.table_z_m)) {
    return absl::InvalidArgumentError("envelope.table_z_m must be finite");
  }
  if (!std::isfinite(e.min_fingertip_height_m) || e.min_fingertip_height_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "envelope.min_fingertip_height_m must be > 0, got ", e.min_fingertip_height_m));
  }
  if (!std::isfinite(e.min_link_height_m) || e.min_link_height_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("envelope.min_link_height_m must be >= 0, got ", e.min_link_height_m));
  }
  if (!std::isfinite(e.joint_limit_margin_rad) || e.joint_limit_margin_rad < 0.0 ||
      e.joint_limit_margin_rad > 0.5) {
    return absl::InvalidArgumentError(absl::StrCat(
        "envelope.joint_limit_margin_rad must be in [0, 0.5], got ", e.joint_limit_margin_rad));
  }
  if (!InUnitInterval(e.velocity_scale)) {
    return absl::InvalidArgumentError(
        absl::StrCat("envelope.velocity_scale must be in (0, 1], got ", e.velocity_scale));
  }
  if (!InUnitInterval(e.acceleration_scale)) {
    return absl::InvalidArgumentError(
        absl::StrCat("envelope.acceleration_scale must be in (0, 1], got ", e.acceleration_scale));
  }
  return absl::OkStatus();
}

JointLimits EnvelopeJointLimits(const SafetyEnvelope& e) {
  return ArmJointLimits(e.velocity_scale, e.acceleration_scale);
}

absl::Status CheckFingertipPosition(const SafetyEnvelope& e, const Eigen::Vector3d& p_BF,
                                    absl::string_view field) {
  if (!p_BF.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be finite, got (", p_BF.x(), ", ",
                                                   p_BF.y(), ", ", p_BF.z(), ")"));
  }
  const double height = p_BF.z() - e.table_z_m;
  if (height < e.min_fingertip_height_m - 1e-9) {
    return absl::FailedPreconditionError(
        absl::StrFormat("%s: fingertip %.4f m above the table is below the minimum %.4f m", field,
                        height, e.min_fingertip_height_m));
  }
  const Eigen::Vector3d lo = e.workspace_B.min();
  const Eigen::Vector3d hi = e.workspace_B.max();
  for (int i = 0; i < 3; ++i) {
    if (p_BF[i] < lo[i] - 1e-9 || p_BF[i] > hi[i] + 1e-9) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "%s: fingertip (%.4f, %.4f, %.4f) is outside the workspace box [%.3f, %.3f] x "
          "[%.3f, %.3f] x [%.3f, %.3f]",
          field, p_BF.x(), p_BF.y(), p_BF.z(), lo.x(), hi.x(), lo.y(), hi.y(), lo.z(), hi.z()));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckConfiguration(const SafetyEnvelope& e, const JointVector& q) {
  if (!q.allFinite()) return absl::InvalidArgumentError("joint configuration: not finite");
  const robot::ArmDescription& arm = robot::Wx250s();
  for (int i = 0; i < kNumArmJoints; ++i) {
    const robot::JointDescription& j = arm.joints[i];
    const double lo = j.lower_rad + e.joint_limit_margin_rad;
    const double hi = j.upper_rad - e.joint_limit_margin_rad;
    if (q[i] < lo - 1e-9 || q[i] > hi + 1e-9) {
      return absl::FailedPreconditionError(
          absl::StrFormat("joint %s at %.4f rad is outside its envelope [%.4f, %.4f] rad",
                          std::string(j.name), q[i], lo, hi));
    }
  }
  const robot::LinkPoses poses = robot::ForwardKinematics(q);
  if (absl::Status s = CheckFingertipPosition(e, poses.X_BF.translation(), "fingertip"); !s.ok()) {
    return s;
  }
  for (int i : {robot::kForearmRoll, robot::kWristAngle, robot::kWristRotate}) {
    const double height = poses.X_BL[i].translation().z() - e.table_z_m;
    if (height < e.min_link_height_m) {
      return absl::FailedPreconditionError(
          absl::StrFormat("link %s is %.4f m above the table, below the minimum %.4f m",
                          std::string(arm.joints[i].name), height, e.min_link_height_m));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckGoalSequence(const SafetyEnvelope& e, const JointVector& q_from,
                               const std::vector<JointVector>& goals, absl::Duration period,
                               absl::string_view what) {
  const double dt = absl::ToDoubleSeconds(period);
  if (!(dt > 0.0) || !std::isfinite(dt)) {
    return absl::InvalidArgumentError(
        absl::StrCat("control period must be positive, got ", absl::FormatDuration(period)));
  }
  const JointLimits limits = EnvelopeJointLimits(e);
  JointVector prev = q_from;
  for (size_t k = 0; k < goals.size(); ++k) {
    const JointVector& q = goals[k];
    if (!q.allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(what, " goal ", k, ": not finite"));
    }
    for (int i = 0; i < kNumArmJoints; ++i) {
      const double speed = std::abs(q[i] - prev[i]) / dt;
      if (speed > limits.max_velocity_rad_s[i] * (1.0 + kVelocitySlack)) {
        return absl::FailedPreconditionError(absl::StrFormat(
            "%s goal %d: joint %s would move at %.3f rad/s, above the limit %.3f rad/s", what, k,
            std::string(robot::Wx250s().joints[i].name), speed, limits.max_velocity_rad_s[i]));
      }
    }
    for (int j = 1; j <= kPathChecksPerCycle; ++j) {
      const JointVector qi = prev + (static_cast<double>(j) / kPathChecksPerCycle) * (q - prev);
      if (absl::Status s = CheckConfiguration(e, qi); !s.ok()) {
        return absl::FailedPreconditionError(
            absl::StrCat(what, " goal ", k, " leaves the safety envelope: ", s.message()));
      }
    }
    prev = q;
  }
  return absl::OkStatus();
}

}  // namespace clasp::controller
