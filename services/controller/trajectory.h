#pragma once
// Time parameterisation of arm motions: synchronised trapezoidal joint-space moves and
// straight-line top-down fingertip moves (IK per waypoint), sampled at a control period into
// per-cycle joint goals. Joint positions in radians, times in seconds, positions in base B.

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/robot/wx250s.h"

namespace clasp::controller {

// A trapezoidal (or, for short moves, triangular) velocity profile of a scalar s from 0 to 1
// that starts and ends at rest, with |ds/dt| <= v_max and |d2s/dt2| <= a_max.
class UnitTrapezoid {
 public:
  // v_max in 1/s and a_max in 1/s^2, both positive and finite (not checked: callers do).
  UnitTrapezoid(double v_max, double a_max);
  double duration_s() const { return duration_s_; }
  // s, ds/dt, d2s/dt2 at time t (clamped to [0, duration]).
  double Position(double t) const;
  double Velocity(double t) const;
  double Acceleration(double t) const;

 private:
  double a_ = 0.0;       // acceleration used in the ramps
  double v_peak_ = 0.0;  // cruise (or triangle peak) speed
  double t_ramp_ = 0.0;  // duration of each ramp
  double duration_s_ = 0.0;
};

// Per-joint magnitude limits.
struct JointLimits {
  robot::JointVector max_velocity_rad_s;
  robot::JointVector max_acceleration_rad_s2;
};

// The wx250s limits (pi rad/s, 5 rad/s^2) with the velocity scaled by velocity_scale and the
// acceleration by acceleration_scale (both in (0, 1]; values outside are clamped into it).
JointLimits ArmJointLimits(double velocity_scale = 1.0, double acceleration_scale = 1.0);

// A synchronised joint-space move q_start -> q_goal: every joint follows the same unit
// trapezoid, so the motion is a straight line in joint space and all joints arrive together;
// the profile is the fastest such one within the limits.
class JointMove {
 public:
  // INVALID_ARGUMENT for non-finite positions or non-positive / non-finite limits.
  static absl::StatusOr<JointMove> Create(const robot::JointVector& q_start_rad,
                                          const robot::JointVector& q_goal_rad,
                                          const JointLimits& limits);
  double duration_s() const { return profile_.duration_s(); }
  const robot::JointVector& q_start() const { return q_start_; }
  const robot::JointVector& q_goal() const { return q_goal_; }
  robot::JointVector Position(double t) const;
  robot::JointVector Velocity(double t) const;

 private:
  JointMove(const robot::JointVector& q0, const robot::JointVector& q1, UnitTrapezoid profile)
      : q_start_(q0), q_goal_(q1), profile_(profile) {}
  robot::JointVector q_start_;
  robot::JointVector q_goal_;
  UnitTrapezoid profile_;
};

// Limits of the fingertip's linear motion along a Cartesian line.
struct CartesianLimits {
  double max_speed_m_s = 0.10;
  double max_acceleration_m_s2 = 0.50;
};

// A straight-line fingertip move p_start -> p_goal (base frame B) with the top-down
// orientation at a fixed yaw (robot::TopDownRotation), time-parameterised by a unit
// trapezoid slow enough that both the Cartesian limits and the joint limits hold along the
// whole line (joint rates bounded from the path derivatives dq/ds and d2q/ds2).
class CartesianLine {
 public:
  // IK (robot::SolveTopDownIk) is solved densely along the line starting from q_seed_rad.
  // INVALID_ARGUMENT for non-finite inputs or bad limits; OUT_OF_RANGE ("unreachable: ...")
  // when a point of the line has no solution within joint limits; FAILED_PRECONDITION when
  // the IK branch jumps along the line (the line crosses a singularity).
  static absl::StatusOr<CartesianLine> Create(const Eigen::Vector3d& p_BStart,
                                              const Eigen::Vector3d& p_BGoal, double yaw_rad,
                                              const robot::JointVector& q_seed_rad,
                                              const JointLimits& joint_limits,
                                              const CartesianLimits& cartesian_limits);
  double duration_s() const { return profile_.duration_s(); }
  const Eigen::Vector3d& p_BStart() const { return p_start_; }
  const Eigen::Vector3d& p_BGoal() const { return p_goal_; }
  double yaw_rad() const { return yaw_rad_; }
  const robot::JointVector& q_start() const { return q_start_; }
  const robot::JointVector& q_goal() const { return q_goal_; }
  // Fingertip position at time t.
  Eigen::Vector3d FingertipPosition(double t) const;

 private:
  CartesianLine() : profile_(1.0, 1.0) {}
  Eigen::Vector3d p_start_;
  Eigen::Vector3d p_goal_;
  double yaw_rad_ = 0.0;
  robot::JointVector q_start_;
  robot::JointVector q_goal_;
  UnitTrapezoid profile_;
};

// Joint goals of a joint move at t = T, 2T, ... for the control period T; the last goal is
// exactly q_goal (a zero-length move yields the single goal q_goal). INVALID_ARGUMENT for a
// non-positive period.
absl::StatusOr<std::vector<robot::JointVector>> SampleJointMove(const JointMove& move,
                                                                absl::Duration period);

// Joint goals of a Cartesian line at t = T, 2T, ..., IK per waypoint (seeded with the
// previous one); the last goal is the solution at p_goal. INVALID_ARGUMENT for a
// non-positive period; OUT_OF_RANGE if IK fails at a waypoint.
absl::StatusOr<std::vector<robot::JointVector>> SampleCartesianLine(const CartesianLine& line,
                                                                    absl::Duration period);

}  // namespace clasp::controller
