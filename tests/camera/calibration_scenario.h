#pragma once
// The rendered calibration scenario shared by the library and CLI tests: a 640x480 camera,
// a 9x6 board of 30 mm squares held at twelve poses, and the overhead camera over the table.

#include <vector>

#include "Eigen/Geometry"
#include "services/common/camera.h"
#include "tools/calibrate/board_calibration.h"

namespace clasp::calibrate::testing {

inline constexpr double kPi = 3.14159265358979323846;

// A 640x480 webcam-like camera; cx, cy off the centre so that a half-pixel slip shows.
inline PinholeIntrinsics TrueIntrinsics() {
  PinholeIntrinsics k;
  k.width_px = 640;
  k.height_px = 480;
  k.fx_px = 612.0;
  k.fy_px = 609.5;
  k.cx_px = 323.3;
  k.cy_px = 236.8;
  return k;
}

inline ChessboardSpec Board() { return ChessboardSpec{9, 6, 0.030}; }

// The board held in front of the camera: its centre at (ox, oy, d) in C, tilted.
inline Eigen::Isometry3d HeldBoard(double ox, double oy, double d, double tilt_x, double tilt_y,
                                   double roll) {
  const ChessboardSpec b = Board();
  const Eigen::Vector3d centre_T(0.5 * (b.inner_cols - 1) * b.square_m,
                                 0.5 * (b.inner_rows - 1) * b.square_m, 0.0);
  Eigen::Isometry3d X_CT = Eigen::Isometry3d::Identity();
  X_CT.linear() = (Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()) *
                   Eigen::AngleAxisd(tilt_y, Eigen::Vector3d::UnitY()) *
                   Eigen::AngleAxisd(tilt_x, Eigen::Vector3d::UnitX()))
                      .toRotationMatrix();
  X_CT.translation() = Eigen::Vector3d(ox, oy, d) - X_CT.linear() * centre_T;
  return X_CT;
}

inline std::vector<Eigen::Isometry3d> HeldPoses() {
  const double deg = kPi / 180.0;
  return {HeldBoard(0.00, 0.00, 0.55, 0 * deg, 0 * deg, 0 * deg),
          HeldBoard(-0.08, -0.05, 0.50, 30 * deg, 0 * deg, 5 * deg),
          HeldBoard(0.08, 0.05, 0.52, -30 * deg, 0 * deg, -8 * deg),
          HeldBoard(0.07, -0.06, 0.60, 0 * deg, 32 * deg, 10 * deg),
          HeldBoard(-0.07, 0.06, 0.58, 0 * deg, -32 * deg, -5 * deg),
          HeldBoard(0.05, 0.04, 0.65, 22 * deg, 22 * deg, 30 * deg),
          HeldBoard(-0.05, -0.04, 0.62, -22 * deg, 22 * deg, -30 * deg),
          HeldBoard(0.04, -0.05, 0.60, 22 * deg, -22 * deg, 90 * deg),
          HeldBoard(-0.04, 0.05, 0.56, -22 * deg, -22 * deg, 180 * deg),
          HeldBoard(0.10, 0.00, 0.70, 15 * deg, -28 * deg, 0 * deg),
          HeldBoard(-0.10, 0.00, 0.70, -15 * deg, 28 * deg, 0 * deg),
          HeldBoard(0.00, 0.08, 0.66, 35 * deg, 10 * deg, -15 * deg)};
}

// The overhead camera over the table (about as DefaultCell's mount puts it): 0.78 m up,
// looking down and forward, image right along base -y.
inline Eigen::Isometry3d TrueCameraInBase() {
  return LookAt(Eigen::Vector3d(0.02, 0.01, 0.78), Eigen::Vector3d(0.30, 0.0, 0.0),
                Eigen::Vector3d(0.0, -1.0, 0.0));
}

inline double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle() * 180.0 / kPi;
}

}  // namespace clasp::calibrate::testing
