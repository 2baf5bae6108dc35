#include "services/controller/pix2base.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/status_macros.h"

namespace clasp::controller {
namespace {

constexpr double kPi = std::numbers::pi;

double FoldHalfTurn(double a) {
  a = std::remainder(a, kPi);  // (-pi/2, pi/2]
  if (a <= -kPi / 2) a += kPi;
  return a;
}

absl::Status CheckPixel(const PinholeIntrinsics& k, const Eigen::Vector2d& uv,
                        const std::string& field) {
  if (!uv.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be finite, got (", uv.x(), ", ", uv.y(), ")"));
  }
  // Pixel (0, 0) covers [0, 1) x [0, 1); the image covers [0, width) x [0, height).
  if (uv.x() < 0.0 || uv.y() < 0.0 || uv.x() >= k.width_px || uv.y() >= k.height_px) {
    return absl::InvalidArgumentError(absl::StrFormat("%s (%.2f, %.2f) is outside the %dx%d image",
                                                      field, uv.x(), uv.y(), k.width_px,
                                                      k.height_px));
  }
  return absl::OkStatus();
}

absl::Status CheckCamera(const CameraModel& camera) {
  RETURN_IF_ERROR(ValidateIntrinsics(camera.intrinsics));
  if (!camera.X_BC.matrix().allFinite()) {
    return absl::InvalidArgumentError("camera.X_BC must be finite");
  }
  return absl::OkStatus();
}

absl::Status CheckOptions(const Pix2BaseOptions& o) {
  if (!std::isfinite(o.table_z_m))
    return absl::InvalidArgumentError("options.table_z_m: not finite");
  if (!std::isfinite(o.finger_insertion_m) || o.finger_insertion_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.finger_insertion_m must be >= 0, got ", o.finger_insertion_m));
  }
  if (!std::isfinite(o.min_fingertip_height_m) || o.min_fingertip_height_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.min_fingertip_height_m must be > 0, got ", o.min_fingertip_height_m));
  }
  const TopSurfaceSampling& t = o.top_surface;
  if (t.window_radius_px < 0 || t.window_radius_px > 64) {
    return absl::InvalidArgumentError(absl::StrCat(
        "options.top_surface.window_radius_px must be in [0, 64], got ", t.window_radius_px));
  }
  if (!(t.jaw_line_fraction >= 0.0 && t.jaw_line_fraction <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "options.top_surface.jaw_line_fraction must be in [0, 1], got ", t.jaw_line_fraction));
  }
  if (!(t.height_percentile >= 0.0 && t.height_percentile <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "options.top_surface.height_percentile must be in [0, 1], got ", t.height_percentile));
  }
  if (!std::isfinite(o.fallback_object_height_m) || o.fallback_object_height_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "options.fallback_object_height_m must be >= 0, got ", o.fallback_object_height_m));
  }
  return absl::OkStatus();
}

absl::StatusOr<Eigen::Vector3d> RayToPlane(const CameraModel& camera, const Eigen::Vector2d& uv,
                                           double plane_z_m, const std::string& field) {
  std::optional<Eigen::Vector3d> p = PixelRayToBasePlane(camera, uv, plane_z_m);
  if (!p) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: the viewing ray through (%.2f, %.2f) never meets the plane z = %.4f m (camera.X_BC "
        "must look down at the table)",
        field, uv.x(), uv.y(), plane_z_m));
  }
  return *p;
}

// The depth image as CV_32FC1 metres with NaN for invalid pixels (empty stays empty).
absl::StatusOr<cv::Mat> DepthInMetres(const CameraModel& camera, const cv::Mat& depth) {
  cv::Mat depth_m = depth;
  if (depth.empty()) return depth_m;
  if (depth.type() == CV_16UC1) {
    // 16-bit millimetres, 0 = invalid (the sensor_msgs convention).
    depth.convertTo(depth_m, CV_32FC1, 1e-3);
    depth_m.setTo(std::numeric_limits<float>::quiet_NaN(), depth == 0);
  } else if (depth.type() != CV_32FC1) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth must be CV_32FC1 (metres) or CV_16UC1 (millimetres), got OpenCV type ",
                     depth.type()));
  }
  if (depth.cols != camera.intrinsics.width_px || depth.rows != camera.intrinsics.height_px) {
    return absl::InvalidArgumentError(
        absl::StrFormat("depth is %dx%d but the intrinsics are %dx%d", depth.cols, depth.rows,
                        camera.intrinsics.width_px, camera.intrinsics.height_px));
  }
  return depth_m;
}

}  // namespace

absl::StatusOr<Eigen::Vector3d> PixelDepthToBase(const CameraModel& camera,
                                                 const Eigen::Vector2d& uv, double z_m) {
  RETURN_IF_ERROR(CheckCamera(camera));
  if (!uv.allFinite()) return absl::InvalidArgumentError("uv must be finite");
  if (!std::isfinite(z_m) || z_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat("depth z_m must be positive, got ", z_m));
  }
  return camera.X_BC * PixelToCamera(camera.intrinsics, uv, z_m);
}

absl::StatusOr<double> ImageAngleToBaseYaw(const CameraModel& camera, const Eigen::Vector2d& uv,
                                           double theta_rad) {
  RETURN_IF_ERROR(CheckCamera(camera));
  if (!uv.allFinite()) return absl::InvalidArgumentError("uv must be finite");
  if (!std::isfinite(theta_rad)) return absl::InvalidArgumentError("theta_rad must be finite");
  // The image line through uv at theta back-projects to a plane through the optical centre;
  // its intersection with any horizontal plane has direction n x z_B.
  const Eigen::Vector2d step(std::cos(theta_rad), std::sin(theta_rad));
  const Eigen::Vector3d r1 = PixelToCamera(camera.intrinsics, uv, 1.0);
  const Eigen::Vector3d r2 = PixelToCamera(camera.intrinsics, uv + step, 1.0);
  const Eigen::Vector3d n_B = camera.X_BC.linear() * r1.cross(r2);
  Eigen::Vector3d d_B = n_B.cross(Eigen::Vector3d::UnitZ());
  if (d_B.norm() < 1e-9 * n_B.norm()) {
    return absl::InvalidArgumentError("theta_rad: the jaw line is seen edge-on by the camera");
  }
  // Orient d_B like the image direction (the ray of uv + step lies on its positive side).
  const Eigen::Vector3d r2_B = camera.X_BC.linear() * r2;
  const Eigen::Vector3d r1_B = camera.X_BC.linear() * r1;
  if (d_B.dot(r2_B / std::abs(r2_B.z()) - r1_B / std::abs(r1_B.z())) < 0.0) d_B = -d_B;
  const double jaw_angle = std::atan2(d_B.y(), d_B.x());
  // TopDownRotation: jaw axis (-sin yaw, cos yaw), i.e. yaw = jaw angle - pi/2.
  return FoldHalfTurn(jaw_angle - kPi / 2);
}

absl::StatusOr<BaseGrasp> Pix2Base(const CameraModel& camera, const cv::Mat& depth,
                                   const ImageGrasp& grasp, const Pix2BaseOptions& options,
                                   std::optional<double> object_height_m) {
  RETURN_IF_ERROR(CheckCamera(camera));
  RETURN_IF_ERROR(CheckOptions(options));
  RETURN_IF_ERROR(CheckPixel(camera.intrinsics, grasp.p1_px, "grasp.p1_px"));
  RETURN_IF_ERROR(CheckPixel(camera.intrinsics, grasp.p2_px, "grasp.p2_px"));
  if (object_height_m && (!std::isfinite(*object_height_m) || *object_height_m < 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("object_height_m must be finite and >= 0, got ", *object_height_m));
  }
  ASSIGN_OR_RETURN(const cv::Mat depth_m, DepthInMetres(camera, depth));

  BaseGrasp out;
  // Top surface: a high percentile of the sampled heights, or the assumed object height.
  const std::optional<TopSurfaceEstimate> top =
      EstimateTopSurface(camera, depth_m, grasp, options.top_surface, options.table_z_m);
  if (top.has_value()) {
    out.top_height_m = top->height_m;
    out.height_source = HeightSource::kDepth;
    out.depth_samples = top->samples;
  } else {
    out.top_height_m = object_height_m.value_or(options.fallback_object_height_m);
    out.height_source = HeightSource::kAssumedObjectHeight;
  }
  const double top_z = options.table_z_m + out.top_height_m;

  // Centre: where the centre pixel's ray meets the top surface plane.
  const Eigen::Vector2d c = grasp.center_px();
  ASSIGN_OR_RETURN(out.p_BTop, RayToPlane(camera, c, top_z, "grasp centre"));
  const double grasp_z = std::max(top_z - options.finger_insertion_m,
                                  options.table_z_m + options.min_fingertip_height_m);
  out.p_BG = Eigen::Vector3d(out.p_BTop.x(), out.p_BTop.y(), grasp_z);

  // Width: the contacts on the top surface plane.
  ASSIGN_OR_RETURN(const Eigen::Vector3d p_BP1,
                   RayToPlane(camera, grasp.p1_px, top_z, "grasp.p1_px"));
  ASSIGN_OR_RETURN(const Eigen::Vector3d p_BP2,
                   RayToPlane(camera, grasp.p2_px, top_z, "grasp.p2_px"));
  out.width_m = (p_BP2 - p_BP1).norm();

  // Yaw: the image jaw direction projected onto the table plane.
  if ((grasp.p2_px - grasp.p1_px).norm() < 1e-6) {
    return absl::InvalidArgumentError("grasp.p1_px and grasp.p2_px coincide: no jaw direction");
  }
  ASSIGN_OR_RETURN(out.yaw_rad, ImageAngleToBaseYaw(camera, c, grasp.angle_rad()));
  return out;
}

absl::StatusOr<BaseFootprint> FootprintToBase(const CameraModel& camera, const cv::Mat& depth,
                                              const ImageFootprint& footprint, double top_height_m,
                                              const Pix2BaseOptions& options) {
  RETURN_IF_ERROR(CheckCamera(camera));
  RETURN_IF_ERROR(CheckOptions(options));
  RETURN_IF_ERROR(
      CheckPixel(camera.intrinsics, footprint.centroid_px, "target_footprint.centroid_px"));
  if (!std::isfinite(footprint.principal_angle_rad)) {
    return absl::InvalidArgumentError(
        absl::StrCat("target_footprint.principal_angle_rad must be finite, got ",
                     footprint.principal_angle_rad));
  }
  for (const auto& [value, name] :
       {std::pair{footprint.length_m, "length_m"}, std::pair{footprint.width_m, "width_m"}}) {
    if (!std::isfinite(value) || value < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("target_footprint.", name, " must be finite and >= 0, got ", value));
    }
  }
  if (!std::isfinite(top_height_m) || top_height_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("top_height_m must be finite and >= 0, got ", top_height_m));
  }
  ASSIGN_OR_RETURN(const cv::Mat depth_m, DepthInMetres(camera, depth));

  // Height of the surface seen at the centroid: the depth there unless it sees the table.
  double height_m = top_height_m;
  if (!depth_m.empty()) {
    // The median of the window around the centroid alone (no jaw line).
    TopSurfaceSampling centroid_window = options.top_surface;
    centroid_window.jaw_line_fraction = 0.0;
    centroid_window.height_percentile = 0.5;
    const ImageGrasp at_centroid{footprint.centroid_px, footprint.centroid_px};
    const std::optional<TopSurfaceEstimate> median =
        EstimateTopSurface(camera, depth_m, at_centroid, centroid_window, options.table_z_m);
    if (median.has_value() && median->height_m > 0.002) height_m = median->height_m;
  }
  BaseFootprint out;
  ASSIGN_OR_RETURN(const Eigen::Vector3d p_BCentroid,
                   RayToPlane(camera, footprint.centroid_px, options.table_z_m + height_m,
                              "target_footprint.centroid_px"));
  out.p_BCenter_xy = p_BCentroid.head<2>();
  // The axis projects like a jaw line; ImageAngleToBaseYaw returns its normal's angle.
  ASSIGN_OR_RETURN(const double normal_yaw, ImageAngleToBaseYaw(camera, footprint.centroid_px,
                                                                footprint.principal_angle_rad));
  out.axis_angle_rad = FoldHalfTurn(normal_yaw + kPi / 2);
  out.length_m = footprint.length_m;
  out.width_m = footprint.width_m;
  return out;
}

}  // namespace clasp::controller
