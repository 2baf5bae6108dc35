#include "services/controller/trajectory.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/robot/kinematics.h"
#include "services/common/status_macros.h"

namespace clasp::controller {
namespace {

using robot::JointVector;
using robot::kNumArmJoints;

// Joint bounds derived from finite differences get this margin.
constexpr double kJointLimitMargin = 0.95;
// Largest joint change allowed between neighbouring dense IK samples of a line.
constexpr double kMaxIkJumpRad = 0.2;

absl::Status CheckLimits(const JointLimits& limits) {
  for (int i = 0; i < kNumArmJoints; ++i) {
    if (!std::isfinite(limits.max_velocity_rad_s[i]) || limits.max_velocity_rad_s[i] <= 0.0) {
      return absl::InvalidArgumentError(absl::StrCat("joint limits: max_velocity_rad_s[", i,
                                                     "] must be positive, got ",
                                                     limits.max_velocity_rad_s[i]));
    }
    if (!std::isfinite(limits.max_acceleration_rad_s2[i]) ||
        limits.max_acceleration_rad_s2[i] <= 0.0) {
      return absl::InvalidArgumentError(absl::StrCat("joint limits: max_acceleration_rad_s2[", i,
                                                     "] must be positive, got ",
                                                     limits.max_acceleration_rad_s2[i]));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<double> PeriodSeconds(absl::Duration period) {
  const double dt = absl::ToDoubleSeconds(period);
  if (!(dt > 0.0) || !std::isfinite(dt)) {
    return absl::InvalidArgumentError(
        absl::StrCat("control period must be positive, got ", absl::FormatDuration(period)));
  }
  return dt;
}

// Sample times T, 2T, ... up to and including the first one at or past `duration`.
int NumSamples(double duration_s, double dt) {
  return std::max(1, static_cast<int>(std::ceil(duration_s / dt - 1e-9)));
}

}  // namespace

UnitTrapezoid::UnitTrapezoid(double v_max, double a_max) : a_(a_max) {
  if (v_max * v_max / a_max >= 1.0) {
    // Triangle: accelerate to the midpoint, then decelerate.
    t_ramp_ = std::sqrt(1.0 / a_max);
    v_peak_ = a_max * t_ramp_;
    duration_s_ = 2.0 * t_ramp_;
  } else {
    t_ramp_ = v_max / a_max;
    v_peak_ = v_max;
    duration_s_ = 1.0 / v_max + t_ramp_;
  }
}

double UnitTrapezoid::Position(double t) const {
  t = std::clamp(t, 0.0, duration_s_);
  if (t < t_ramp_) return 0.5 * a_ * t * t;
  if (t <= duration_s_ - t_ramp_) return 0.5 * a_ * t_ramp_ * t_ramp_ + v_peak_ * (t - t_ramp_);
  const double r = duration_s_ - t;
  return 1.0 - 0.5 * a_ * r * r;
}

double UnitTrapezoid::Velocity(double t) const {
  t = std::clamp(t, 0.0, duration_s_);
  if (t < t_ramp_) return a_ * t;
  if (t <= duration_s_ - t_ramp_) return v_peak_;
  return a_ * (duration_s_ - t);
}

double UnitTrapezoid::Acceleration(double t) const {
  if (t < 0.0 || t > duration_s_) return 0.0;
  if (t < t_ramp_) return a_;
  if (t <= duration_s_ - t_ramp_) return 0.0;
  return -a_;
}

JointLimits ArmJointLimits(double velocity_scale, double acceleration_scale) {
  velocity_scale = std::isfinite(velocity_scale) ? std::clamp(velocity_scale, 1e-3, 1.0) : 1.0;
  acceleration_scale =
      std::isfinite(acceleration_scale) ? std::clamp(acceleration_scale, 1e-3, 1.0) : 1.0;
  const robot::ArmDescription& arm = robot::Wx250s();
  JointLimits limits;
  for (int i = 0; i < kNumArmJoints; ++i) {
    limits.max_velocity_rad_s[i] = arm.joints[i].max_velocity_rad_s * velocity_scale;
    limits.max_acceleration_rad_s2[i] = arm.joints[i].max_acceleration_rad_s2 * acceleration_scale;
  }
  return limits;
}

absl::StatusOr<JointMove> JointMove::Create(const JointVector& q_start_rad,
                                            const JointVector& q_goal_rad,
                                            const JointLimits& limits) {
  if (!q_start_rad.allFinite()) return absl::InvalidArgumentError("q_start_rad: not finite");
  if (!q_goal_rad.allFinite()) return absl::InvalidArgumentError("q_goal_rad: not finite");
  RETURN_IF_ERROR(CheckLimits(limits));
  // The unit profile's limits: the tightest joint decides.
  double v = 1e9;
  double a = 1e9;
  const JointVector d = (q_goal_rad - q_start_rad).cwiseAbs();
  for (int i = 0; i < kNumArmJoints; ++i) {
    if (d[i] < 1e-12) continue;
    v = std::min(v, limits.max_velocity_rad_s[i] / d[i]);
    a = std::min(a, limits.max_acceleration_rad_s2[i] / d[i]);
  }
  return JointMove(q_start_rad, q_goal_rad, UnitTrapezoid(v, a));
}

JointVector JointMove::Position(double t) const {
  return q_start_ + profile_.Position(t) * (q_goal_ - q_start_);
}

JointVector JointMove::Velocity(double t) const {
  return profile_.Velocity(t) * (q_goal_ - q_start_);
}

absl::StatusOr<CartesianLine> CartesianLine::Create(const Eigen::Vector3d& p_BStart,
                                                    const Eigen::Vector3d& p_BGoal, double yaw_rad,
                                                    const JointVector& q_seed_rad,
                                                    const JointLimits& joint_limits,
                                                    const CartesianLimits& cartesian_limits) {
  if (!p_BStart.allFinite()) return absl::InvalidArgumentError("p_BStart: not finite");
  if (!p_BGoal.allFinite()) return absl::InvalidArgumentError("p_BGoal: not finite");
  if (!std::isfinite(yaw_rad)) return absl::InvalidArgumentError("yaw_rad: not finite");
  if (!q_seed_rad.allFinite()) return absl::InvalidArgumentError("q_seed_rad: not finite");
  RETURN_IF_ERROR(CheckLimits(joint_limits));
  if (!(cartesian_limits.max_speed_m_s > 0.0) || !std::isfinite(cartesian_limits.max_speed_m_s)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cartesian limits: max_speed_m_s must be positive, got ", cartesian_limits.max_speed_m_s));
  }
  if (!(cartesian_limits.max_acceleration_m_s2 > 0.0) ||
      !std::isfinite(cartesian_limits.max_acceleration_m_s2)) {
    return absl::InvalidArgumentError(
        absl::StrCat("cartesian limits: max_acceleration_m_s2 must be positive, got ",
                     cartesian_limits.max_acceleration_m_s2));
  }

  CartesianLine line;
  line.p_start_ = p_BStart;
  line.p_goal_ = p_BGoal;
  line.yaw_rad_ = yaw_rad;
  const double length = (p_BGoal - p_BStart).norm();

  // Dense IK along the line (about every millimetre) for the path derivatives.
  const int n = std::max(8, static_cast<int>(std::ceil(length / 1e-3)));
  std::vector<JointVector> q(n + 1);
  JointVector seed = q_seed_rad;
  for (int k = 0; k <= n; ++k) {
    const Eigen::Vector3d p = p_BStart + (static_cast<double>(k) / n) * (p_BGoal - p_BStart);
    ASSIGN_OR_RETURN(q[k], robot::SolveTopDownIk(p, yaw_rad, seed));
    if (k > 0 && (q[k] - q[k - 1]).cwiseAbs().maxCoeff() > kMaxIkJumpRad) {
      return absl::FailedPreconditionError(
          absl::StrFormat("the IK solution jumps by %.3f rad along the line at (%.4f, %.4f, %.4f)",
                          (q[k] - q[k - 1]).cwiseAbs().maxCoeff(), p.x(), p.y(), p.z()));
    }
    seed = q[k];
  }
  line.q_start_ = q.front();
  line.q_goal_ = q.back();
  if (length < 1e-9) {
    line.profile_ = UnitTrapezoid(1e9, 1e9);
    return line;
  }

  // Path derivatives with respect to s in [0, 1].
  const double ds = 1.0 / n;
  JointVector dq_max = JointVector::Zero();
  JointVector ddq_max = JointVector::Zero();
  for (int k = 0; k < n; ++k) {
    dq_max = dq_max.cwiseMax(((q[k + 1] - q[k]) / ds).cwiseAbs());
  }
  for (int k = 1; k < n; ++k) {
    ddq_max = ddq_max.cwiseMax(((q[k + 1] - 2.0 * q[k] + q[k - 1]) / (ds * ds)).cwiseAbs());
  }
  // Speed: the Cartesian limit and every joint's velocity limit.
  double v = cartesian_limits.max_speed_m_s / length;
  for (int i = 0; i < kNumArmJoints; ++i) {
    if (dq_max[i] > 1e-12) {
      v = std::min(v, kJointLimitMargin * joint_limits.max_velocity_rad_s[i] / dq_max[i]);
    }
  }
  // Acceleration: |q'| a + |q''| v^2 <= a_max per joint; slow the cruise down if needed.
  double a = 0.0;
  for (int attempt = 0; attempt < 60; ++attempt) {
    a = cartesian_limits.max_acceleration_m_s2 / length;
    bool feasible = true;
    for (int i = 0; i < kNumArmJoints; ++i) {
      const double budget =
          kJointLimitMargin * joint_limits.max_acceleration_rad_s2[i] - ddq_max[i] * v * v;
      if (budget <= 0.1 * kJointLimitMargin * joint_limits.max_acceleration_rad_s2[i]) {
        feasible = false;
        break;
      }
      if (dq_max[i] > 1e-12) a = std::min(a, budget / dq_max[i]);
    }
    if (feasible) break;
    v *= 0.8;
  }
  line.profile_ = UnitTrapezoid(v, a);
  return line;
}

Eigen::Vector3d CartesianLine::FingertipPosition(double t) const {
  return p_start_ + profile_.Position(t) * (p_goal_ - p_start_);
}

absl::StatusOr<std::vector<JointVector>> SampleJointMove(const JointMove& move,
                                                         absl::Duration period) {
  ASSIGN_OR_RETURN(const double dt, PeriodSeconds(period));
  const int n = NumSamples(move.duration_s(), dt);
  std::vector<JointVector> goals;
  goals.reserve(n);
  for (int k = 1; k < n; ++k) goals.push_back(move.Position(k * dt));
  goals.push_back(move.q_goal());
  return goals;
}

absl::StatusOr<std::vector<JointVector>> SampleCartesianLine(const CartesianLine& line,
                                                             absl::Duration period) {
  ASSIGN_OR_RETURN(const double dt, PeriodSeconds(period));
  const int n = NumSamples(line.duration_s(), dt);
  std::vector<JointVector> goals;
  goals.reserve(n);
  JointVector seed = line.q_start();
  for (int k = 1; k < n; ++k) {
    ASSIGN_OR_RETURN(JointVector q,
                     robot::SolveTopDownIk(line.FingertipPosition(k * dt), line.yaw_rad(), seed));
    goals.push_back(q);
    seed = q;
  }
  goals.push_back(line.q_goal());
  return goals;
}

}  // namespace clasp::controller
