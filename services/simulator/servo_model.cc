#include "services/simulator/servo_model.h"

#include <algorithm>
#include <cmath>

namespace clasp::sim {

ServoState StepServo(const ServoState& state, double goal_rad, double max_velocity_rad_s,
                     double max_acceleration_rad_s2, double dt_s) {
  const double error = goal_rad - state.position_rad;
  const double dv = max_acceleration_rad_s2 * dt_s;
  // Close enough to stop on the goal within one step: snap.
  if (std::abs(error) <= std::abs(state.velocity_rad_s) * dt_s + 0.5 * dv * dt_s &&
      std::abs(state.velocity_rad_s) <= dv) {
    return {goal_rad, 0.0};
  }
  // Speed from which the servo can still stop on the goal (v^2 = 2 a d), capped.
  const double stop_speed =
      std::sqrt(std::max(0.0, 2.0 * max_acceleration_rad_s2 * (std::abs(error) - 0.5 * dv * dt_s)));
  const double desired = std::copysign(std::min(max_velocity_rad_s, stop_speed), error);
  const double v = std::clamp(desired, state.velocity_rad_s - dv, state.velocity_rad_s + dv);
  ServoState next{state.position_rad + 0.5 * (state.velocity_rad_s + v) * dt_s, v};
  return next;
}

}  // namespace clasp::sim
