#pragma once
// The perceived scene: what perception hands to the reasoner and the judger. Pure domain
// types (Eigen + OpenCV), independent of gRPC; the adapters translate them to proto.

#include <array>
#include <string>
#include <vector>

#include "Eigen/Geometry"
#include "opencv2/core.hpp"
#include "services/common/camera.h"

namespace clasp {

// The three category zones of the paper.
enum class Category { kUnknown = 0, kToys = 1, kBlocks = 2, kTools = 3 };

// The 15 object classes of the paper (Table I), in a fixed order used everywhere
// (class scores are indexed by this enum minus one).
enum class ObjectClass {
  kUnknown = 0,
  kBanana, kDuck, kLego, kPear, kTeddy,                     // toys
  kCuboid, kCylinder, kSemiCylinder, kBall, kTriangular,    // blocks
  kHammer, kScissors, kScrewdriver, kSpatula, kPliers,      // tools
};
inline constexpr int kNumObjectClasses = 15;

// Lower-case canonical names: "banana", ..., "semi_cylinder", ..., "pliers"; "unknown".
const char* ObjectClassName(ObjectClass c);
// Inverse of ObjectClassName; kUnknown for anything else.
ObjectClass ObjectClassFromName(const std::string& name);
Category CategoryOf(ObjectClass c);
// "toys", "blocks", "tools"; "unknown".
const char* CategoryName(Category c);
Category CategoryFromName(const std::string& name);

// Axis-aligned box in pixels, COCO style: top-left corner and size.
struct PixelBox {
  int x_px = 0;
  int y_px = 0;
  int width_px = 0;
  int height_px = 0;
};

// One object instance as seen by perception. Image quantities are in pixels of the frame
// the scene was perceived from; metric quantities in metres in the base frame B.
struct ObjectInstance {
  int id = 0;                 // unique within one scene, > 0
  cv::Mat mask;               // CV_8UC1, 255 inside, same size as the image
  PixelBox box;
  double area_px = 0.0;
  Eigen::Vector2d centroid_px = Eigen::Vector2d::Zero();
  Eigen::Vector3d p_BCentroid = Eigen::Vector3d::Zero();  // 3D centroid of the visible top
  // Principal (long) axis in the image: angle from +u toward +v, in (-pi/2, pi/2].
  double principal_angle_rad = 0.0;
  double length_m = 0.0;      // extent along the principal axis
  double width_m = 0.0;       // extent across it
  double height_m = 0.0;      // top above the table
  // Minimum-area rectangle (OpenCV convention) and convex hull, in pixels.
  cv::RotatedRect min_area_rect;
  std::vector<cv::Point> convex_hull_px;
  // Width across the principal axis (metres), sampled at evenly spaced stations from one
  // end of the object to the other along the principal axis.
  std::vector<double> width_profile_m;
  std::vector<cv::Vec3b> dominant_colours_rgb;
  // Class scores indexed by ObjectClass - 1 (sum to <= 1; the remainder is "unknown").
  std::array<double, kNumObjectClasses> class_scores{};
  ObjectClass best_class = ObjectClass::kUnknown;
  double best_score = 0.0;
};

// A rectangular category zone on the table, in the base frame.
struct Zone {
  Category category = Category::kUnknown;
  std::string name;  // "toys", "blocks", "tools"
  Eigen::Vector2d center_B = Eigen::Vector2d::Zero();
  Eigen::Vector2d size_m = Eigen::Vector2d::Zero();  // full extents along base x and y
  double yaw_rad = 0.0;
};

struct Scene {
  CameraModel camera;
  cv::Mat rgb;    // CV_8UC3, RGB order
  cv::Mat depth;  // CV_32FC1 metres along the optical axis, NaN invalid; empty if none
  std::vector<ObjectInstance> objects;
  std::vector<Zone> zones;
  // Semantic pathway: a global descriptor of the image and a textual summary for a VLM.
  std::vector<float> global_descriptor;
  std::string summary;
};

}  // namespace clasp
