#pragma once
// A real camera's calibration as clasp-calibrate writes it and a robot file names it: the
// intrinsics in the project's pixel convention (services/common/camera.h: origin at the
// top-left corner of the top-left pixel, so a pixel's centre is at +0.5; OpenCV puts it at
// 0, and clasp-calibrate converts), the lens distortion the frames are corrected for, and
// X_BC, the camera optical frame in the arm's base frame.
//
// JSON (one object):
//   {"image_width_px": 640, "image_height_px": 480,
//    "fx_px": 600.1, "fy_px": 600.3, "cx_px": 320.4, "cy_px": 240.2,
//    "distortion": [k1, k2, p1, p2, k3],        // OpenCV's order; [] or absent = none
//    "X_BC": {"translation_m": [x, y, z], "rotation_xyzw": [qx, qy, qz, qw]},  // optional
//    "intrinsics_rms_px": 0.12, "extrinsics_rms_px": 0.10, "views": 15}       // reported

#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"

namespace clasp::camera {

struct CameraCalibration {
  PinholeIntrinsics intrinsics;
  std::vector<double> distortion;  // k1 k2 p1 p2 [k3 [k4 k5 k6]]; empty = none
  // The camera in the base frame; nullopt until the board was seen at a known pose.
  std::optional<Eigen::Isometry3d> X_BC;
  // RMS reprojection error of the intrinsics fit over all views and of the table view; -1 =
  // not reported.
  double intrinsics_rms_px = -1.0;
  double extrinsics_rms_px = -1.0;
  int views = 0;  // board views the intrinsics were fitted on

  // The CameraModel of the undistorted frames; FAILED_PRECONDITION without X_BC.
  absl::StatusOr<CameraModel> Model() const;
};

// Reads and checks a calibration file. NOT_FOUND for a missing file; INVALID_ARGUMENT naming
// the field (e.g. "fx_px", "X_BC.rotation_xyzw") for malformed JSON, bad intrinsics
// (ValidateIntrinsics), a distortion list of another length than 0, 4, 5 or 8, a non-finite
// value or a rotation quaternion whose norm is not 1 (to 1e-3).
absl::StatusOr<CameraCalibration> ReadCalibrationFile(const std::string& path);
// The JSON text of `calibration`, as ReadCalibrationFile reads it.
std::string CalibrationJson(const CameraCalibration& calibration);
// Writes CalibrationJson to `path` (a temporary file renamed over it). INTERNAL on I/O errors.
absl::Status WriteCalibrationFile(const std::string& path, const CameraCalibration& calibration);

// Removes lens distortion from frames of the calibrated size: the output is the pinhole
// image CameraCalibration::Model() describes (same intrinsics, no distortion).
class Undistorter {
 public:
  // A no-op for zero distortion. FAILED_PRECONDITION for non-zero distortion in a build
  // without OpenCV calib3d.
  static absl::StatusOr<Undistorter> Create(const CameraCalibration& calibration);
  // INVALID_ARGUMENT for a frame of another size than the calibration's.
  absl::StatusOr<cv::Mat> Apply(const cv::Mat& rgb) const;

 private:
  int width_px_ = 0;
  int height_px_ = 0;
  cv::Mat map_x_, map_y_;  // empty = no distortion
};

}  // namespace clasp::camera
