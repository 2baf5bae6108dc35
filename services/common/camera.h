#pragma once
// Pinhole camera model shared by the simulator (rendering), perception and the controller
// (Pix2Base). Mirrors ROS sensor_msgs/CameraInfo without distortion: pixel (u, v) with u
// right, v down, origin at the top-left corner of the top-left pixel; the camera frame C is
// the optical frame (z out of the lens, x right, y down).

#include <optional>

#include "Eigen/Geometry"
#include "absl/status/status.h"

namespace clasp {

struct PinholeIntrinsics {
  int width_px = 0;
  int height_px = 0;
  double fx_px = 0.0;
  double fy_px = 0.0;
  double cx_px = 0.0;
  double cy_px = 0.0;
};

struct CameraModel {
  PinholeIntrinsics intrinsics;
  // Pose of the camera optical frame C in the robot base frame B.
  Eigen::Isometry3d X_BC = Eigen::Isometry3d::Identity();
};

// OK iff the size is positive and at most 4096 px a side and the focal lengths are positive
// and finite; otherwise INVALID_ARGUMENT naming the field.
absl::Status ValidateIntrinsics(const PinholeIntrinsics& intrinsics);

// Projects a point given in the camera frame to pixel coordinates. Returns nullopt for
// points at or behind the optical centre (z <= 0).
std::optional<Eigen::Vector2d> ProjectToPixel(const PinholeIntrinsics& intrinsics,
                                              const Eigen::Vector3d& p_CP);

// The point in the camera frame seen at pixel (u, v) with depth z_m along the optical axis.
Eigen::Vector3d PixelToCamera(const PinholeIntrinsics& intrinsics, const Eigen::Vector2d& uv,
                              double z_m);

// Intersects the viewing ray through pixel (u, v) with the horizontal plane z = plane_z_m of
// the base frame. Returns nullopt when the ray is parallel to the plane or points away.
std::optional<Eigen::Vector3d> PixelRayToBasePlane(const CameraModel& camera,
                                                   const Eigen::Vector2d& uv, double plane_z_m);

// A camera looking down at `p_BTarget` from `p_BEye`, its image x axis as close as possible
// to `image_right_B`. Used to build the simulator's default overhead camera.
Eigen::Isometry3d LookAt(const Eigen::Vector3d& p_BEye, const Eigen::Vector3d& p_BTarget,
                         const Eigen::Vector3d& image_right_B);

// Intrinsics for a square-pixel camera of the given size and horizontal field of view.
PinholeIntrinsics IntrinsicsFromFov(int width_px, int height_px, double horizontal_fov_rad);

}  // namespace clasp
