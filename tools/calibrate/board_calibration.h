#pragma once
// Camera calibration from a printed chessboard (docs/REAL_ROBOT.md): the intrinsics and lens
// distortion from views of the board held at varied tilts (Zhang's method, OpenCV calib3d),
// then the camera in the arm's base frame from one view of the board lying at a known pose on
// the table (PnP). Pixels here are in the project's convention (services/common/camera.h:
// a pixel's centre at +0.5); OpenCV's (centre at 0) stays inside this file's .cc.
//
// Board frame T: origin at inner corner 0, x_T along a row of inner corners, y_T down the
// rows, as seen on the printed face with its black corner square at the top left; z_T = x_T
// × y_T points into the board (into the table when it lies face up). The corner
// counts must differ in parity (9 x 6: 10 x 7 squares) so that the board has no 180-degree
// symmetry: corner 0 is then told from the last one by colour, and T is the same frame
// whichever way the board is turned.

#include <vector>

#include "Eigen/Geometry"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/camera/calibration_file.h"
#include "services/common/camera.h"

namespace clasp::calibrate {

struct ChessboardSpec {
  int inner_cols = 9;  // inner corners along a row (x_T)
  int inner_rows = 6;  // inner corners down a column (y_T)
  double square_m = 0.030;

  // INVALID_ARGUMENT naming the field: fewer than 3 corners a side, counts of equal parity,
  // a square not in (0, 1] m.
  absl::Status Validate() const;
  // Corner (i, j) (row j, column i) in T: (i * square_m, j * square_m, 0).
  std::vector<cv::Point3f> CornersInBoard() const;
};

// The printable board (RGB, white background): `px_per_square` per square, a white margin of
// one square. Its top-left square is black.
cv::Mat DrawChessboard(const ChessboardSpec& board, int px_per_square);
// In that image (OpenCV pixel centres at integers), where inner corner 0 is: the point
// (px_per_square * 2 - 0.5, same).
double DrawnCornerZeroPx(int px_per_square);

// One view of the board: its inner corners in image pixels (project convention), in the
// order of ChessboardSpec::CornersInBoard.
struct BoardView {
  std::vector<Eigen::Vector2d> corners_px;
  int width_px = 0;
  int height_px = 0;
};

// Finds the board in an RGB (or grey) image and refines its corners to sub-pixel. NOT_FOUND
// when the whole board is not seen; INVALID_ARGUMENT for an empty image or a bad spec;
// FAILED_PRECONDITION when its orientation cannot be read (no black corner square found). A
// mirror image of the board is read as the board turned (a chessboard is symmetric about its
// row axis), so a mirrored camera image gives a wrong X_BC: calibrate raw frames.
absl::StatusOr<BoardView> DetectBoard(const cv::Mat& image, const ChessboardSpec& board);

struct IntrinsicsFit {
  PinholeIntrinsics intrinsics;
  std::vector<double> distortion;  // k1 k2 p1 p2 k3
  double rms_px = 0.0;             // reprojection error over every corner of every view
  int views = 0;
};

// Fits the intrinsics and distortion to `views` (all of one image size). INVALID_ARGUMENT for
// fewer than 3 views or views of different sizes; FAILED_PRECONDITION when the fit fails.
// `fix_distortion` fits a pure pinhole (for synthetic or pre-rectified images).
absl::StatusOr<IntrinsicsFit> FitIntrinsics(const std::vector<BoardView>& views,
                                            const ChessboardSpec& board,
                                            bool fix_distortion = false);

struct ExtrinsicsFit {
  Eigen::Isometry3d X_BC;  // the camera optical frame in the base frame
  Eigen::Isometry3d X_CT;  // the board in the camera frame
  double rms_px = 0.0;     // reprojection error of the view
};

// The camera in the base frame from one view of the board at X_BT. INVALID_ARGUMENT for a
// view of another size than the intrinsics; FAILED_PRECONDITION when PnP fails.
absl::StatusOr<ExtrinsicsFit> FitCameraInBase(const BoardView& view, const ChessboardSpec& board,
                                              const PinholeIntrinsics& intrinsics,
                                              const std::vector<double>& distortion,
                                              const Eigen::Isometry3d& X_BT);

// The board lying face up on the table: inner corner 0 at p_BT0, x_T at yaw_rad about z_B
// from x_B, z_T = -z_B.
Eigen::Isometry3d BoardOnTable(const Eigen::Vector3d& p_BT0, double yaw_rad);

}  // namespace clasp::calibrate
