#pragma once
// The footprint of the object being grasped: what the planner needs to put the object's
// centre, not the grasp point, in the destination zone, and to turn a long object so that it
// fits the zone.

#include "Eigen/Core"

namespace clasp::controller {

// A footprint measured in the image the grasp decision was made on (perception's
// ObjectInstance: centroid_px, principal_angle_rad, length_m, width_m).
struct ImageFootprint {
  // Centroid of the object's mask, pixels (u, v).
  Eigen::Vector2d centroid_px = Eigen::Vector2d::Zero();
  // Long axis in the image, from +u toward +v, radians (mod pi).
  double principal_angle_rad = 0.0;
  // Extents along and across the long axis, metres; 0 = unknown.
  double length_m = 0.0;
  double width_m = 0.0;
};

// A footprint on the table, base frame B.
struct BaseFootprint {
  // Footprint centre (x, y) in B, metres.
  Eigen::Vector2d p_BCenter_xy = Eigen::Vector2d::Zero();
  // Direction of the long axis about +z of B from +x, radians, folded into (-pi/2, pi/2].
  double axis_angle_rad = 0.0;
  // Extents along and across the long axis, metres; 0 = unknown.
  double length_m = 0.0;
  double width_m = 0.0;
};

}  // namespace clasp::controller
