#pragma once
// Pix2Base: an image grasp (pixels) + a depth image + the calibrated camera -> a top-down
// grasp in the robot base frame B (paper, Algorithm 1: x = Pix2Base(g.center)).
//
// Frames: B = base (table plane z = table_z_m, z up); C = camera optical frame (camera.h).
// Depth images are CV_32FC1, metres along the optical axis (camera z), NaN = invalid; CV_16UC1
// millimetres (0 = invalid) are accepted too.

#include <optional>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/cell/cell.h"
#include "services/common/grasp.h"
#include "services/controller/object_footprint.h"

namespace clasp::controller {

struct Pix2BaseOptions {
  // Height of the table plane in B (metres).
  double table_z_m = cell::DefaultCell().table.surface_z_m;
  // How far below the estimated top surface the fingertips go (metres, >= 0).
  double finger_insertion_m = cell::DefaultCell().gripper.finger_insertion_m;
  // The fingertip never goes below table_z_m + this (metres, > 0).
  double min_fingertip_height_m = cell::DefaultCell().floors.min_fingertip_height_m;
  // Where the top surface is read from depth (shared with the reasoner's pad height).
  TopSurfaceSampling top_surface;
  // Object height above the table assumed when there is no depth (or no valid depth near the
  // grasp), metres, >= 0.
  double fallback_object_height_m = 0.03;
};

// Where the grasp height came from.
enum class HeightSource { kDepth = 0, kAssumedObjectHeight = 1 };

// A top-down grasp in the base frame.
struct BaseGrasp {
  // Fingertip target (frame F origin, between the fingertips) in B, metres.
  Eigen::Vector3d p_BG = Eigen::Vector3d::Zero();
  // The point seen at the grasp centre pixel on the object's top surface, in B.
  Eigen::Vector3d p_BTop = Eigen::Vector3d::Zero();
  // Estimated top surface height above the table, metres.
  double top_height_m = 0.0;
  // Jaw-closing direction about +z of B (robot::TopDownRotation convention: 0 = jaws close
  // along base +y), folded into (-pi/2, pi/2].
  double yaw_rad = 0.0;
  // Opening needed at the contacts (distance between p1 and p2 on the top surface), metres.
  double width_m = 0.0;
  HeightSource height_source = HeightSource::kDepth;
  int depth_samples = 0;  // valid depth pixels used for the height
};

// The point in B seen at pixel uv with depth z_m along the optical axis. INVALID_ARGUMENT
// for a non-finite or non-positive depth or pixel.
absl::StatusOr<Eigen::Vector3d> PixelDepthToBase(const CameraModel& camera,
                                                 const Eigen::Vector2d& uv, double z_m);

// Jaw yaw in B for an image-plane jaw angle theta_rad (from +u toward +v) at pixel uv: the
// image line through uv at theta is projected through the camera onto a horizontal plane (the
// direction is the same for every horizontal plane, so tilted cameras are handled exactly).
// INVALID_ARGUMENT for non-finite input or when the line is seen edge-on (camera horizontal).
absl::StatusOr<double> ImageAngleToBaseYaw(const CameraModel& camera, const Eigen::Vector2d& uv,
                                           double theta_rad);

// Converts an image grasp to a base-frame top-down grasp.
//  - With depth (non-empty `depth`): heights of valid depth pixels within the window around
//    the centre and along the central jaw_line_fraction of p1 -> p2 are collected; the top
//    surface is their height_percentile; the fingertip goes to top - finger_insertion_m,
//    never below table_z_m + min_fingertip_height_m. The grasp x, y is where the centre
//    pixel's ray meets the top surface plane.
//  - Without depth, or with no valid depth near the grasp: the top surface is assumed at
//    table_z_m + object_height_m (fallback_object_height_m if nullopt).
//  - Width: distance between the rays of p1 and p2 on the top surface plane.
// Errors: INVALID_ARGUMENT naming the field for bad intrinsics, a non-finite X_BC, non-finite
// or off-image p1/p2, a depth image that is not CV_32FC1/CV_16UC1 of the
// intrinsics' size, bad options,
// or a ray that never meets the table (camera looking up/sideways).
absl::StatusOr<BaseGrasp> Pix2Base(const CameraModel& camera, const cv::Mat& depth,
                                   const ImageGrasp& grasp, const Pix2BaseOptions& options = {},
                                   std::optional<double> object_height_m = std::nullopt);

// Lifts an image footprint into B with the same camera and depth as the grasp. The
// centroid's height above the table is the median of the valid depth pixels within
// window_radius_px of the centroid pixel; when there is none, or the median is within 2 mm of
// the table (the centroid of a ring or a C-shape sees the table), `top_height_m` (the grasp's
// top surface, BaseGrasp::top_height_m) is used. The centroid's ray meets that height's plane
// there; the axis is projected like the jaw direction (ImageAngleToBaseYaw).
// Errors: INVALID_ARGUMENT naming the field ("target_footprint.centroid_px",
// ".principal_angle_rad", ".length_m", ".width_m") for a non-finite or off-image centroid, a
// non-finite angle, negative or non-finite extents; the camera, depth and option errors of
// Pix2Base.
absl::StatusOr<BaseFootprint> FootprintToBase(const CameraModel& camera, const cv::Mat& depth,
                                              const ImageFootprint& footprint, double top_height_m,
                                              const Pix2BaseOptions& options = {});

}  // namespace clasp::controller
