#pragma once
// A Dynamixel in position mode, as the simulator models it: the joint tracks its goal
// within a velocity limit and an acceleration limit (time-optimal bang-bang profile,
// decelerating so as to stop on the goal).

namespace clasp::sim {

struct ServoState {
  double position_rad = 0.0;
  double velocity_rad_s = 0.0;
};

// Advances one servo by dt_s toward goal_rad. Limits must be positive. Deterministic.
ServoState StepServo(const ServoState& state, double goal_rad, double max_velocity_rad_s,
                     double max_acceleration_rad_s2, double dt_s);

}  // namespace clasp::sim
