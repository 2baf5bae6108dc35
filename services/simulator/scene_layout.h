#pragma once
// Footprint boxes of objects on the table: shared by the scene layout generator
// (scene_layout.cc, GenerateLayout in world.h) and Reset's check of a requested scene
// (world.cc). Internal to the simulator library.

#include <array>
#include <utility>
#include <vector>

#include "Eigen/Geometry"
#include "services/simulator/object_catalog.h"

namespace clasp::sim {

// Generated layouts: the first pass keeps this gap between footprints; denser passes
// (GenerateLayout) shrink it.
inline constexpr double kSpawnMargin_m = 0.006;

// An oriented footprint rectangle in B for overlap tests.
struct FootprintBox {
  Eigen::Vector2d centre;
  Eigen::Matrix2d R;  // columns: the box axes
  Eigen::Vector2d half;
  std::array<Eigen::Vector2d, 4> Corners() const {
    std::array<Eigen::Vector2d, 4> c;
    int k = 0;
    for (double sx : {-1.0, 1.0})
      for (double sy : {-1.0, 1.0})
        c[k++] = centre + R * Eigen::Vector2d(sx * half.x(), sy * half.y());
    return c;
  }
};

// The footprint box of model `m` at (x, y) m and yaw rad in B, grown by `margin` m a side.
FootprintBox FootprintOf(const ObjectModel& m, double x, double y, double yaw, double margin);

// Whether two boxes overlap (separating axis test).
bool Overlap(const FootprintBox& a, const FootprintBox& b);

// Whether every corner of `b` is inside the axis-aligned rectangle [lo, hi] (B, metres).
bool InsideRect(const FootprintBox& b, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi);

// Axis-aligned boxes (in B, min and max corners) around the robot's geoms at the sleep pose,
// from a probe world made once (defined in world.cc, which owns the physics world).
const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>& RobotBoundsAtSleep();

}  // namespace clasp::sim
