#include "services/common/camera.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace clasp {

absl::Status ValidateIntrinsics(const PinholeIntrinsics& k) {
  constexpr int kMaxSidePx = 4096;
  if (k.width_px <= 0 || k.width_px > kMaxSidePx) {
    return absl::InvalidArgumentError(
        absl::StrCat("intrinsics.width_px must be in [1, 4096], got ", k.width_px));
  }
  if (k.height_px <= 0 || k.height_px > kMaxSidePx) {
    return absl::InvalidArgumentError(
        absl::StrCat("intrinsics.height_px must be in [1, 4096], got ", k.height_px));
  }
  if (!std::isfinite(k.fx_px) || k.fx_px <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("intrinsics.fx_px must be positive and finite, got ", k.fx_px));
  }
  if (!std::isfinite(k.fy_px) || k.fy_px <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("intrinsics.fy_px must be positive and finite, got ", k.fy_px));
  }
  if (!std::isfinite(k.cx_px) || !std::isfinite(k.cy_px)) {
    return absl::InvalidArgumentError("intrinsics.cx_px and cy_px must be finite");
  }
  return absl::OkStatus();
}

std::optional<Eigen::Vector2d> ProjectToPixel(const PinholeIntrinsics& k,
                                              const Eigen::Vector3d& p_CP) {
  if (p_CP.z() <= 1e-9) return std::nullopt;
  return Eigen::Vector2d(k.fx_px * p_CP.x() / p_CP.z() + k.cx_px,
                         k.fy_px * p_CP.y() / p_CP.z() + k.cy_px);
}

Eigen::Vector3d PixelToCamera(const PinholeIntrinsics& k, const Eigen::Vector2d& uv,
                              double z_m) {
  return Eigen::Vector3d((uv.x() - k.cx_px) / k.fx_px * z_m, (uv.y() - k.cy_px) / k.fy_px * z_m,
                         z_m);
}

std::optional<Eigen::Vector3d> PixelRayToBasePlane(const CameraModel& camera,
                                                   const Eigen::Vector2d& uv, double plane_z_m) {
  const Eigen::Vector3d ray_C = PixelToCamera(camera.intrinsics, uv, 1.0);
  const Eigen::Vector3d ray_B = camera.X_BC.linear() * ray_C;
  const Eigen::Vector3d p_BO = camera.X_BC.translation();
  if (std::abs(ray_B.z()) < 1e-12) return std::nullopt;
  const double t = (plane_z_m - p_BO.z()) / ray_B.z();
  if (t <= 0.0) return std::nullopt;
  return p_BO + t * ray_B;
}

Eigen::Isometry3d LookAt(const Eigen::Vector3d& p_BEye, const Eigen::Vector3d& p_BTarget,
                         const Eigen::Vector3d& image_right_B) {
  // Optical frame: z toward the target, x as close to image_right_B as z allows, y = z × x.
  const Eigen::Vector3d z = (p_BTarget - p_BEye).normalized();
  Eigen::Vector3d x = image_right_B - image_right_B.dot(z) * z;
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d X_BC = Eigen::Isometry3d::Identity();
  X_BC.linear().col(0) = x;
  X_BC.linear().col(1) = y;
  X_BC.linear().col(2) = z;
  X_BC.translation() = p_BEye;
  return X_BC;
}

PinholeIntrinsics IntrinsicsFromFov(int width_px, int height_px, double horizontal_fov_rad) {
  PinholeIntrinsics k;
  k.width_px = width_px;
  k.height_px = height_px;
  k.fx_px = 0.5 * width_px / std::tan(0.5 * horizontal_fov_rad);
  k.fy_px = k.fx_px;
  k.cx_px = 0.5 * width_px;
  k.cy_px = 0.5 * height_px;
  return k;
}

}  // namespace clasp
