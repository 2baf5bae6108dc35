#include "services/common/robot/kinematics.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <random>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace clasp::robot {
namespace {

constexpr double kPi = std::numbers::pi;
// Position / orientation tolerances of the general IK (header contract).
constexpr double kIkPositionTol = 1e-4;
constexpr double kIkOrientationTol = 1e-3;

bool AllFinite(const JointVector& q) { return q.allFinite(); }

double WrapToPi(double a) {
  a = std::remainder(a, 2.0 * kPi);
  return a;
}

// Closest representative of `a` (mod 2 pi) to `reference`.
double WrapNear(double a, double reference) { return reference + WrapToPi(a - reference); }

bool WithinLimits(const JointVector& q) {
  const ArmDescription& arm = Wx250s();
  for (int i = 0; i < kNumArmJoints; ++i) {
    if (q[i] < arm.joints[i].lower_rad || q[i] > arm.joints[i].upper_rad) return false;
  }
  return true;
}

JointVector ClampToLimits(const JointVector& q) {
  const ArmDescription& arm = Wx250s();
  JointVector out;
  for (int i = 0; i < kNumArmJoints; ++i) {
    out[i] = std::clamp(q[i], arm.joints[i].lower_rad, arm.joints[i].upper_rad);
  }
  return out;
}

// Brings the revolute joints with a full +-pi range to the representative nearest the seed
// that stays inside the limits.
JointVector WrapContinuousJoints(const JointVector& q, const JointVector& seed) {
  JointVector out = q;
  for (int i : {kWaist, kForearmRoll, kWristRotate}) {
    double a = WrapNear(q[i], seed[i]);
    if (a > kPi) a -= 2 * kPi;
    if (a < -kPi) a += 2 * kPi;
    out[i] = a;
  }
  return out;
}

// 6-vector pose error (position; rotation vector) from the current to the desired pose.
Eigen::Matrix<double, 6, 1> PoseError(const Eigen::Isometry3d& X_current,
                                      const Eigen::Isometry3d& X_desired) {
  Eigen::Matrix<double, 6, 1> e;
  e.head<3>() = X_desired.translation() - X_current.translation();
  const Eigen::AngleAxisd aa(X_desired.linear() * X_current.linear().transpose());
  e.tail<3>() = aa.angle() * aa.axis();
  return e;
}

absl::Status CheckPoseFinite(const Eigen::Isometry3d& X) {
  if (!X.matrix().allFinite()) {
    return absl::InvalidArgumentError("X_BF: pose has non-finite entries");
  }
  return absl::OkStatus();
}

// Damped least squares from q0. Returns a solution within limits and tolerances, or nullopt.
std::optional<JointVector> DampedLeastSquares(const Eigen::Isometry3d& X_BF, JointVector q) {
  constexpr int kMaxIterations = 200;
  constexpr double kLambda = 0.02;
  constexpr double kMaxStepRad = 0.3;
  for (int it = 0; it < kMaxIterations; ++it) {
    const Eigen::Matrix<double, 6, 1> e = PoseError(FingertipPose(q), X_BF);
    if (e.head<3>().norm() < kIkPositionTol * 0.1 && e.tail<3>().norm() < kIkOrientationTol * 0.1) {
      return q;
    }
    const Eigen::Matrix<double, 6, kNumArmJoints> J = FingertipJacobian(q);
    const Eigen::Matrix<double, 6, 6> JJt =
        J * J.transpose() + kLambda * kLambda * Eigen::Matrix<double, 6, 6>::Identity();
    JointVector dq = J.transpose() * JJt.ldlt().solve(e);
    const double step = dq.cwiseAbs().maxCoeff();
    if (step > kMaxStepRad) dq *= kMaxStepRad / step;
    q = ClampToLimits(q + dq);
  }
  const Eigen::Matrix<double, 6, 1> e = PoseError(FingertipPose(q), X_BF);
  if (e.head<3>().norm() < kIkPositionTol && e.tail<3>().norm() < kIkOrientationTol) return q;
  return std::nullopt;
}

}  // namespace

LinkPoses ForwardKinematics(const JointVector& q_rad) {
  const ArmDescription& arm = Wx250s();
  LinkPoses poses;
  Eigen::Isometry3d X_BP = Eigen::Isometry3d::Identity();
  for (int i = 0; i < kNumArmJoints; ++i) {
    const JointDescription& joint = arm.joints[i];
    Eigen::Isometry3d X_PL = Eigen::Isometry3d::Identity();
    X_PL.translation() = joint.origin_m;
    X_PL.linear() = Eigen::AngleAxisd(q_rad[i], joint.axis).toRotationMatrix();
    X_BP = X_BP * X_PL;
    poses.X_BL[i] = X_BP;
  }
  Eigen::Isometry3d X_LF = Eigen::Isometry3d::Identity();
  X_LF.translation() = Eigen::Vector3d(arm.wrist_to_fingertip_m, 0, 0);
  poses.X_BF = X_BP * X_LF;
  return poses;
}

Eigen::Isometry3d FingertipPose(const JointVector& q_rad) { return ForwardKinematics(q_rad).X_BF; }

Eigen::Matrix<double, 6, kNumArmJoints> FingertipJacobian(const JointVector& q_rad) {
  const ArmDescription& arm = Wx250s();
  const LinkPoses poses = ForwardKinematics(q_rad);
  const Eigen::Vector3d p_BF = poses.X_BF.translation();
  Eigen::Matrix<double, 6, kNumArmJoints> J;
  for (int i = 0; i < kNumArmJoints; ++i) {
    const Eigen::Vector3d a_B = poses.X_BL[i].linear() * arm.joints[i].axis;
    const Eigen::Vector3d p_BO = poses.X_BL[i].translation();
    J.block<3, 1>(0, i) = a_B.cross(p_BF - p_BO);
    J.block<3, 1>(3, i) = a_B;
  }
  return J;
}

double ShoulderHeight() {
  const ArmDescription& arm = Wx250s();
  return arm.joints[kWaist].origin_m.z() + arm.joints[kShoulder].origin_m.z();
}

absl::Status CheckJointLimits(const JointVector& q_rad) {
  const ArmDescription& arm = Wx250s();
  for (int i = 0; i < kNumArmJoints; ++i) {
    if (!std::isfinite(q_rad[i])) {
      return absl::InvalidArgumentError(absl::StrCat("joint ", std::string(arm.joints[i].name),
                                                     ": value is not finite (", q_rad[i], ")"));
    }
  }
  for (int i = 0; i < kNumArmJoints; ++i) {
    const JointDescription& j = arm.joints[i];
    if (q_rad[i] < j.lower_rad || q_rad[i] > j.upper_rad) {
      return absl::OutOfRangeError(absl::StrFormat("joint %s: %.6f rad outside [%.6f, %.6f]",
                                                   std::string(j.name), q_rad[i], j.lower_rad,
                                                   j.upper_rad));
    }
  }
  return absl::OkStatus();
}

Eigen::Matrix3d TopDownRotation(double yaw_rad) {
  const double c = std::cos(yaw_rad);
  const double s = std::sin(yaw_rad);
  Eigen::Matrix3d R;
  // Columns: F.x straight down, F.y the jaw axis at yaw, F.z = F.x x F.y.
  R.col(0) = Eigen::Vector3d(0, 0, -1);
  R.col(1) = Eigen::Vector3d(-s, c, 0);
  R.col(2) = R.col(0).cross(R.col(1));
  return R;
}

absl::StatusOr<JointVector> SolveTopDownIk(const Eigen::Vector3d& p_BF, double yaw_rad,
                                           const JointVector& q_seed_rad) {
  if (!p_BF.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrCat("p_BF: not finite (", p_BF.x(), ", ", p_BF.y(), ", ", p_BF.z(), ")"));
  }
  if (!std::isfinite(yaw_rad)) return absl::InvalidArgumentError("yaw_rad: not finite");
  if (!AllFinite(q_seed_rad)) return absl::InvalidArgumentError("q_seed_rad: not finite");
  if (p_BF.z() < 0.0) {
    return absl::OutOfRangeError(
        absl::StrFormat("unreachable: p_BF.z = %.4f m is below the table surface", p_BF.z()));
  }
  const ArmDescription& arm = Wx250s();
  const double r = std::hypot(p_BF.x(), p_BF.y());
  if (r < 1e-6) {
    return absl::OutOfRangeError("unreachable: p_BF is on the waist axis");
  }
  JointVector q = JointVector::Zero();
  q[kWaist] = std::atan2(p_BF.y(), p_BF.x());

  // Wrist-angle joint centre: above the fingertip by the wrist-rotate link and the tool.
  const double wrist_drop = arm.joints[kWristRotate].origin_m.x() + arm.wrist_to_fingertip_m;
  const double rw = r;
  const double zw = p_BF.z() + wrist_drop - ShoulderHeight();
  // Planar two-link: shoulder -> elbow (offset link) and elbow -> wrist.
  const Eigen::Vector3d upper = arm.joints[kElbow].origin_m;
  const double l1 = std::hypot(upper.x(), upper.z());
  const double beta = std::atan2(upper.z(), upper.x());
  const double l2 = arm.joints[kForearmRoll].origin_m.x() + arm.joints[kWristAngle].origin_m.x();
  const double d2 = rw * rw + zw * zw;
  const double cos_gamma = (d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2);
  if (cos_gamma > 1.0 || cos_gamma < -1.0) {
    return absl::OutOfRangeError(absl::StrFormat(
        "unreachable: p_BF (%.4f, %.4f, %.4f) is %.4f m from the shoulder, beyond the arm's "
        "reach [%.4f, %.4f] m for a top-down grasp",
        p_BF.x(), p_BF.y(), p_BF.z(), std::sqrt(d2), std::abs(l1 - l2), l1 + l2));
  }
  // Elbow-up first (gamma < 0 puts the upper arm above the shoulder-wrist line).
  std::string last_violation;
  for (double sign : {-1.0, 1.0}) {
    const double gamma = sign * std::acos(cos_gamma);
    // Pitch of each link in the arm plane, from the horizontal, upward positive.
    const double phi_upper =
        std::atan2(zw, rw) - std::atan2(l2 * std::sin(gamma), l1 + l2 * std::cos(gamma));
    const double phi_fore = phi_upper + gamma;
    // A positive rotation about +y pitches +x down.
    q[kShoulder] = beta - phi_upper;
    q[kElbow] = -phi_fore - q[kShoulder];
    q[kForearmRoll] = 0.0;
    q[kWristAngle] = kPi / 2 - q[kShoulder] - q[kElbow];
    q[kWristRotate] = 0.0;
    // Wrist rotate: the remaining rotation about the (downward) approach axis.
    const Eigen::Matrix3d M = FingertipPose(q).linear().transpose() * TopDownRotation(yaw_rad);
    const double q5 = std::atan2(M(2, 1), M(1, 1));
    // yaw and yaw + pi are the same grasp: pick the one nearer the seed.
    const double a = WrapToPi(q5);
    const double b = WrapToPi(q5 + kPi);
    q[kWristRotate] = std::abs(WrapToPi(a - q_seed_rad[kWristRotate])) <=
                              std::abs(WrapToPi(b - q_seed_rad[kWristRotate]))
                          ? a
                          : b;
    const absl::Status limits = CheckJointLimits(q);
    if (limits.ok()) return q;
    last_violation = std::string(limits.message());
  }
  return absl::OutOfRangeError(absl::StrCat("unreachable: top-down pose at p_BF (", p_BF.x(), ", ",
                                            p_BF.y(), ", ", p_BF.z(), ") needs ", last_violation));
}

absl::StatusOr<JointVector> SolveIk(const Eigen::Isometry3d& X_BF, const JointVector& q_seed_rad) {
  if (absl::Status s = CheckPoseFinite(X_BF); !s.ok()) return s;
  if (!AllFinite(q_seed_rad)) return absl::InvalidArgumentError("q_seed_rad: not finite");
  const Eigen::Vector3d p = X_BF.translation();
  if (p.z() < 0.0) {
    return absl::OutOfRangeError(
        absl::StrFormat("unreachable: X_BF z = %.4f m is below the table surface", p.z()));
  }
  // The wrist-angle centre must be within the two-link reach of the shoulder.
  const ArmDescription& arm = Wx250s();
  const Eigen::Vector3d p_wrist =
      p - X_BF.linear().col(0) * (arm.joints[kWristRotate].origin_m.x() + arm.wrist_to_fingertip_m);
  const Eigen::Vector3d upper = arm.joints[kElbow].origin_m;
  const double reach = std::hypot(upper.x(), upper.z()) + arm.joints[kForearmRoll].origin_m.x() +
                       arm.joints[kWristAngle].origin_m.x();
  const double wrist_distance = (p_wrist - Eigen::Vector3d(0, 0, ShoulderHeight())).norm();
  if (wrist_distance > reach + 1e-9) {
    return absl::OutOfRangeError(absl::StrFormat(
        "unreachable: wrist centre %.4f m from the shoulder exceeds the reach %.4f m",
        wrist_distance, reach));
  }
  // Damped least squares from the (clamped) seed, then from deterministic random restarts;
  // among the solutions found keep the one nearest the seed.
  const JointVector seed = ClampToLimits(q_seed_rad);
  std::optional<JointVector> best;
  double best_distance = std::numeric_limits<double>::infinity();
  auto consider = [&](const JointVector& q) {
    const JointVector w = WrapContinuousJoints(q, seed);
    if (!WithinLimits(w)) return;
    const double d = (w - seed).norm();
    if (d < best_distance) {
      best_distance = d;
      best = w;
    }
  };
  if (auto q = DampedLeastSquares(X_BF, seed)) {
    consider(*q);
    if (best) return *best;
  }
  std::mt19937_64 rng(0x5eed);
  constexpr int kRestarts = 200;
  for (int k = 0; k < kRestarts; ++k) {
    JointVector q0;
    for (int i = 0; i < kNumArmJoints; ++i) {
      std::uniform_real_distribution<double> u(arm.joints[i].lower_rad, arm.joints[i].upper_rad);
      q0[i] = u(rng);
    }
    if (auto q = DampedLeastSquares(X_BF, q0)) {
      consider(*q);
      if (best && k >= 4) break;
    }
  }
  if (best) return *best;
  return absl::OutOfRangeError(
      absl::StrFormat("unreachable: no joint solution within limits for X_BF at (%.4f, %.4f, %.4f)",
                      p.x(), p.y(), p.z()));
}

}  // namespace clasp::robot
