#pragma once
// Synthetic RGB-D tabletop scenes drawn with OpenCV, for tests, benchmarks and the built-in
// training source of clasp-perception-train until simulator renders are available.
//
// Objects are stacks of flat-topped prisms ("parts") standing on the table (plane z = 0 of
// B): a part is a polygon footprint in the object frame O extruded up to top_m. Curved
// objects (ball, lying cylinder, semi-cylinder) are terraces of several parts. Only top faces
// are drawn (no side walls): exact for a camera straight above the part, a small silhouette
// error off-axis. Parts may be holes (scissor handles). Depth is exact (plus optional noise).
// Instance ids follow the simulator's convention: object k → k + 1 (1..99), table 100,
// zones 101.., arm 200.

#include <cstdint>
#include <random>
#include <vector>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/scene.h"

namespace clasp::perception::synthetic {

inline constexpr int kTableId = 100;
inline constexpr int kFirstZoneId = 101;
inline constexpr int kArmId = 200;

struct Part {
  std::vector<Eigen::Vector2d> footprint_O;  // polygon in the object frame, metres
  double top_m = 0.0;                        // height of the flat top above the table
  cv::Vec3b rgb{128, 128, 128};
  bool hole = false;  // cuts earlier parts of the same object back to the table
};

struct SyntheticObject {
  ObjectClass object_class = ObjectClass::kUnknown;
  Eigen::Vector2d p_BO = Eigen::Vector2d::Zero();  // object frame origin on the table
  double yaw_rad = 0.0;
  std::vector<Part> parts;
};

struct SyntheticZone {
  Category category = Category::kUnknown;
  Eigen::Vector2d center_B = Eigen::Vector2d::Zero();
  Eigen::Vector2d size_m = Eigen::Vector2d(0.16, 0.12);
  double yaw_rad = 0.0;
  double thickness_m = 0.002;
  cv::Vec3b rgb{200, 60, 60};
};

struct SyntheticScene {
  CameraModel camera;
  cv::Vec3b table_rgb{186, 176, 160};
  std::vector<SyntheticObject> objects;
  std::vector<SyntheticZone> zones;
  // Optional arm stand-in: a tall box (footprint in B) rising from the table to arm_top_m.
  std::vector<Eigen::Vector2d> arm_footprint_B;
  double arm_top_m = 0.4;
};

struct SyntheticFrame {
  cv::Mat rgb;           // CV_8UC3, RGB order
  cv::Mat depth;         // CV_32FC1, metres along the optical axis
  cv::Mat instance_ids;  // CV_32SC1, see the id convention above
};

// A square-pixel camera `height_m` above the table point (target_x_m, 0, 0), looking down,
// tilted by `tilt_rad` about the image x axis; image right = -y_B, image up = +x_B (the
// robot base at the bottom of the image, its left = image left).
CameraModel TopDownCamera(int size_px, double height_m = 0.9, double fov_rad = 0.62,
                          double tilt_rad = 0.0, double target_x_m = 0.35);

// A class stand-in with typical sizes and colours, jittered by `rng` (size ±10%, colour).
SyntheticObject MakeObject(ObjectClass object_class, const Eigen::Vector2d& p_BO, double yaw_rad,
                           std::mt19937_64& rng);

// The three zones (toys, blocks, tools) along the far edge of the workspace.
std::vector<SyntheticZone> DefaultZones();

// The zones as clasp::Zone (the metric description a caller would pass to perception).
std::vector<Zone> ToZones(const std::vector<SyntheticZone>& zones);

// `num_objects` (<= 10) random objects of random classes at random non-overlapping poses in
// the workspace x in [0.12, 0.46], y in [-0.24, 0.24]; zones as DefaultZones when asked.
// Errors: INVALID_ARGUMENT for num_objects outside [0, 10].
absl::StatusOr<SyntheticScene> RandomScene(int num_objects, std::uint64_t seed,
                                           const CameraModel& camera, bool with_zones = true);

// Draws the scene. depth_noise_m adds Gaussian noise to depth (seeded).
SyntheticFrame Render(const SyntheticScene& scene, double depth_noise_m = 0.0,
                      std::uint64_t seed = 0);

// Polygon helpers (object frame, metres).
std::vector<Eigen::Vector2d> RectPolygon(double length_m, double width_m, double cx_m = 0,
                                         double cy_m = 0, double yaw_rad = 0);
std::vector<Eigen::Vector2d> EllipsePolygon(double a_m, double b_m, double cx_m = 0,
                                            double cy_m = 0, int segments = 40);

}  // namespace clasp::perception::synthetic
