#pragma once
// Renders a chessboard through a pinhole camera (services/common/camera.h) for tests with a
// known answer: the board image mapped by the plane's homography at twice the resolution,
// averaged down (anti-aliased edges), then blurred a little and given sensor noise
// (cv::theRNG: seed it for a reproducible image).

#include <vector>

#include "Eigen/Geometry"
#include "opencv2/calib3d.hpp"
#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/camera.h"
#include "tools/calibrate/board_calibration.h"

namespace clasp::calibrate::testing {

// RGB image of `board` at X_CT seen through `k`; the table around it is mid-grey.
inline cv::Mat RenderBoard(const ChessboardSpec& board, const PinholeIntrinsics& k,
                           const Eigen::Isometry3d& X_CT, double noise_grey = 2.0) {
  const int pps = 60;
  const cv::Mat board_rgb = DrawChessboard(board, pps);
  const double c0 = DrawnCornerZeroPx(pps);
  const double s = board.square_m / pps;
  // Board image pixel (OpenCV centres) -> board plane (x_T, y_T) in metres.
  Eigen::Matrix3d S;
  S << s, 0, -c0 * s, 0, s, -c0 * s, 0, 0, 1;
  Eigen::Matrix3d Rt;
  Rt.col(0) = X_CT.linear().col(0);
  Rt.col(1) = X_CT.linear().col(1);
  Rt.col(2) = X_CT.translation();
  Eigen::Matrix3d K;
  K << k.fx_px, 0, k.cx_px, 0, k.fy_px, k.cy_px, 0, 0, 1;
  // Project pixels (centre at +0.5) -> OpenCV pixels at twice the size (centre at 0).
  Eigen::Matrix3d A2;
  A2 << 2, 0, -0.5, 0, 2, -0.5, 0, 0, 1;
  const Eigen::Matrix3d H = A2 * K * Rt * S;
  cv::Mat Hcv(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) Hcv.at<double>(r, c) = H(r, c);
  }
  cv::Mat big;
  cv::warpPerspective(board_rgb, big, Hcv, cv::Size(2 * k.width_px, 2 * k.height_px),
                      cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(120, 120, 120));
  cv::Mat img;
  cv::resize(big, img, cv::Size(k.width_px, k.height_px), 0, 0, cv::INTER_AREA);
  cv::GaussianBlur(img, img, cv::Size(0, 0), 0.6);
  cv::Mat noise(img.size(), CV_16SC3);
  cv::randn(noise, 0, noise_grey);
  cv::Mat noisy;
  img.convertTo(noisy, CV_16SC3);
  noisy += noise;
  noisy.convertTo(img, CV_8UC3);
  return img;
}

// The pinhole image `rgb` (of intrinsics `k`) as a lens with OpenCV distortion `distortion`
// (k1 k2 p1 p2 k3) would form it: each output pixel samples the pinhole image where its
// undistorted position falls; what falls outside is mid-grey.
inline cv::Mat Distort(const cv::Mat& rgb, const PinholeIntrinsics& k,
                       const std::vector<double>& distortion) {
  const cv::Matx33d K(k.fx_px, 0, k.cx_px - 0.5, 0, k.fy_px, k.cy_px - 0.5, 0, 0, 1);
  std::vector<cv::Point2f> distorted;
  distorted.reserve(static_cast<size_t>(k.width_px) * k.height_px);
  for (int v = 0; v < k.height_px; ++v) {
    for (int u = 0; u < k.width_px; ++u) distorted.emplace_back(u, v);
  }
  std::vector<cv::Point2f> undistorted;
  cv::undistortPoints(distorted, undistorted, K, distortion, cv::noArray(), K);
  cv::Mat map_x(k.height_px, k.width_px, CV_32FC1), map_y(k.height_px, k.width_px, CV_32FC1);
  for (int v = 0; v < k.height_px; ++v) {
    for (int u = 0; u < k.width_px; ++u) {
      map_x.at<float>(v, u) = undistorted[v * k.width_px + u].x;
      map_y.at<float>(v, u) = undistorted[v * k.width_px + u].y;
    }
  }
  cv::Mat out;
  cv::remap(rgb, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT,
            cv::Scalar(120, 120, 120));
  return out;
}

}  // namespace clasp::calibrate::testing
