#pragma once
// The simulator's object catalogue: the 15 classes of the paper (Table I) as compounds of
// ODE primitives and convex hulls with realistic sizes, masses and colours.
//
// Object frame O: origin on the table plane (z = 0 at the object's lowest point when it
// rests in its canonical pose) at the centre of its footprint's bounding box; x along the
// object's long axis. Placing an object at (x, y, yaw) puts O at (x, y, 0) in the base frame
// rotated by yaw about +z.

#include <array>
#include <string>
#include <vector>

#include "Eigen/Geometry"
#include "opencv2/core.hpp"
#include "services/common/scene.h"

namespace clasp::sim {

enum class GeomKind { kBox, kSphere, kCylinder, kCapsule, kConvex };

// One rigid part of an object. Cylinders and capsules have their axis along the part's z
// (ODE convention; length_m is the cylindrical part).
struct PartSpec {
  std::string name;
  GeomKind kind = GeomKind::kBox;
  Eigen::Vector3d box_size_m = Eigen::Vector3d::Zero();  // kBox: full extents
  double radius_m = 0.0;                                 // kSphere, kCylinder, kCapsule
  double length_m = 0.0;                                 // kCylinder, kCapsule
  // kConvex: vertices in the part frame and planar faces (vertex indices counter-clockwise
  // seen from outside).
  std::vector<Eigen::Vector3d> vertices_m;
  std::vector<std::vector<int>> faces;
  Eigen::Isometry3d X_OP = Eigen::Isometry3d::Identity();  // part pose in the object frame
  double mass_kg = 0.0;
  cv::Vec3b rgb{200, 200, 200};
};

// A suggested top-down grasp in the object frame: fingertip (ee_gripper) position, the
// jaw-closing direction's angle about +z of O, and the width across the jaws there.
struct GraspHint {
  Eigen::Vector3d p_OF = Eigen::Vector3d::Zero();
  double jaw_yaw_O_rad = 0.0;
  double width_m = 0.0;
};

struct ObjectModel {
  ObjectClass object_class = ObjectClass::kUnknown;
  std::vector<PartSpec> parts;
  double mass_kg = 0.0;                             // sum of the parts
  Eigen::Vector3d p_OCm = Eigen::Vector3d::Zero();  // centre of mass in O
  // Footprint bounding box in O (axis-aligned in O, centred on O's origin): half extents.
  Eigen::Vector2d footprint_half_extents_m = Eigen::Vector2d::Zero();
  double height_m = 0.0;  // top above the table in the canonical pose
  GraspHint grasp;
};

// The catalogue model of a class. The ObjectClass must be one of the 15 classes (not
// kUnknown); the reference stays valid for the life of the process.
const ObjectModel& CatalogModel(ObjectClass object_class);

// The colours an instance of a class may plausibly have (the sensing profile `realistic`,
// services/simulator/sensing.h): the parts whose catalogue colour is `base` take one of
// `colours` (the first is the catalogue's own). Chosen so that colour alone no longer names
// the class: the five blocks share one palette, a lego brick comes in the usual brick
// colours, tool handles are red, blue, yellow or black, a pear ripens from green to yellow.
struct InstanceColourChoices {
  cv::Vec3b base;
  std::vector<cv::Vec3b> colours;
};
const InstanceColourChoices& InstanceColours(ObjectClass object_class);

// Points in O that outline a part's projection onto the table plane, given the part pose
// X_OP (the convex hull of these points is the part's footprint). Used for scoring and for
// the scene generator.
std::vector<Eigen::Vector3d> PartOutlinePoints(const PartSpec& part, const Eigen::Isometry3d& X_OP);

}  // namespace clasp::sim
