#include "tools/calibrate/board_calibration.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "opencv2/calib3d.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::calibrate {
namespace {

// The project puts a pixel's centre at +0.5, OpenCV at 0.
constexpr double kOpenCvOffsetPx = 0.5;

cv::Matx33d OpenCvK(const PinholeIntrinsics& k) {
  return cv::Matx33d(k.fx_px, 0, k.cx_px - kOpenCvOffsetPx, 0, k.fy_px, k.cy_px - kOpenCvOffsetPx,
                     0, 0, 1);
}

std::vector<cv::Point2f> OpenCvPoints(const BoardView& view) {
  std::vector<cv::Point2f> out;
  out.reserve(view.corners_px.size());
  for (const Eigen::Vector2d& p : view.corners_px) {
    out.emplace_back(static_cast<float>(p.x() - kOpenCvOffsetPx),
                     static_cast<float>(p.y() - kOpenCvOffsetPx));
  }
  return out;
}

// Mean grey level of a 3x3 patch around p (OpenCV pixel coordinates).
double GreyAt(const cv::Mat& grey, const cv::Point2f& p) {
  cv::Mat patch;
  cv::getRectSubPix(grey, cv::Size(3, 3), p, patch, CV_32F);
  return cv::mean(patch)[0];
}

// The detected corners relabelled so that corner 0 has the black corner square behind it and
// x_T × y_T points away from the camera (the printed face seen from the front). OpenCV's
// detector may start at either end of the board and run along a row either way.
absl::StatusOr<std::vector<cv::Point2f>> Orient(const std::vector<cv::Point2f>& found,
                                                const cv::Mat& grey, const ChessboardSpec& b) {
  const int cols = b.inner_cols;
  const int rows = b.inner_rows;
  const std::array<std::array<bool, 2>, 4> flips = {
      {{false, false}, {true, true}, {true, false}, {false, true}}};  // {reverse x, reverse y}
  for (const auto& [rev_x, rev_y] : flips) {
    std::vector<cv::Point2f> c(found.size());
    for (int j = 0; j < rows; ++j) {
      for (int i = 0; i < cols; ++i) {
        const int si = rev_x ? cols - 1 - i : i;
        const int sj = rev_y ? rows - 1 - j : j;
        c[j * cols + i] = found[sj * cols + si];
      }
    }
    const cv::Point2f dx = c[1] - c[0];
    const cv::Point2f dy = c[cols] - c[0];
    // Image u right, v down: a front view keeps x_T → y_T clockwise on screen.
    if (dx.x * dy.y - dx.y * dy.x <= 0) continue;
    const double behind = GreyAt(grey, c[0] - 0.5f * (dx + dy));  // square (0, 0): black
    const double beside = GreyAt(grey, c[0] + 0.5f * (dx - dy));  // square (1, 0): white
    if (behind < beside) return c;
  }
  return absl::FailedPreconditionError(
      "board: its orientation cannot be read (no black corner square behind corner 0)");
}

Eigen::Isometry3d FromRvecTvec(const cv::Vec3d& rvec, const cv::Vec3d& tvec) {
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int col = 0; col < 3; ++col) X.linear()(r, col) = R(r, col);
    X.translation()(r) = tvec[r];
  }
  return X;
}

}  // namespace

absl::Status ChessboardSpec::Validate() const {
  if (inner_cols < 3 || inner_cols > 40) {
    return absl::InvalidArgumentError(
        absl::StrCat("board: inner_cols ", inner_cols, " not in [3, 40]"));
  }
  if (inner_rows < 3 || inner_rows > 40) {
    return absl::InvalidArgumentError(
        absl::StrCat("board: inner_rows ", inner_rows, " not in [3, 40]"));
  }
  if ((inner_cols + inner_rows) % 2 == 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "board: ", inner_cols, "x", inner_rows,
        " inner corners have equal parity, so the board looks the same turned by 180 degrees; "
        "use counts of different parity (e.g. 9x6)"));
  }
  if (!(square_m > 0.0 && square_m <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("board: square_m ", square_m, " not in (0, 1]"));
  }
  return absl::OkStatus();
}

std::vector<cv::Point3f> ChessboardSpec::CornersInBoard() const {
  std::vector<cv::Point3f> out;
  for (int j = 0; j < inner_rows; ++j) {
    for (int i = 0; i < inner_cols; ++i) {
      out.emplace_back(static_cast<float>(i * square_m), static_cast<float>(j * square_m), 0.0f);
    }
  }
  return out;
}

cv::Mat DrawChessboard(const ChessboardSpec& board, int px_per_square) {
  const int squares_x = board.inner_cols + 1;
  const int squares_y = board.inner_rows + 1;
  cv::Mat rgb((squares_y + 2) * px_per_square, (squares_x + 2) * px_per_square, CV_8UC3,
              cv::Scalar(255, 255, 255));
  for (int j = 0; j < squares_y; ++j) {
    for (int i = 0; i < squares_x; ++i) {
      if ((i + j) % 2 != 0) continue;
      rgb(cv::Rect((i + 1) * px_per_square, (j + 1) * px_per_square, px_per_square, px_per_square))
          .setTo(cv::Scalar(0, 0, 0));
    }
  }
  return rgb;
}

double DrawnCornerZeroPx(int px_per_square) { return 2.0 * px_per_square - kOpenCvOffsetPx; }

absl::StatusOr<BoardView> DetectBoard(const cv::Mat& image, const ChessboardSpec& board) {
  if (absl::Status s = board.Validate(); !s.ok()) return s;
  if (image.empty() || (image.type() != CV_8UC3 && image.type() != CV_8UC1)) {
    return absl::InvalidArgumentError("image: empty or not 8-bit RGB / grey");
  }
  cv::Mat grey;
  if (image.channels() == 3) {
    cv::cvtColor(image, grey, cv::COLOR_RGB2GRAY);
  } else {
    grey = image;
  }
  const cv::Size pattern(board.inner_cols, board.inner_rows);
  std::vector<cv::Point2f> found;
  try {
    const bool seen = cv::findChessboardCorners(
        grey, pattern, found, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
    if (!seen || static_cast<int>(found.size()) != board.inner_cols * board.inner_rows) {
      return absl::NotFoundError(absl::StrCat("no ", board.inner_cols, "x", board.inner_rows,
                                              " chessboard seen whole in the image"));
    }
    // Refine within a window smaller than half a square, so that it holds one corner only.
    double spacing_px = 1e9;
    for (size_t k = 1; k < found.size(); ++k) {
      if (static_cast<int>(k) % board.inner_cols == 0) continue;
      spacing_px = std::min(spacing_px, static_cast<double>(cv::norm(found[k] - found[k - 1])));
    }
    const int half = std::clamp(static_cast<int>(spacing_px / 4.0), 2, 11);
    cv::cornerSubPix(grey, found, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 60, 1e-3));
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("chessboard detection: ", e.what()));
  }
  absl::StatusOr<std::vector<cv::Point2f>> oriented = Orient(found, grey, board);
  if (!oriented.ok()) return oriented.status();
  BoardView view;
  view.width_px = image.cols;
  view.height_px = image.rows;
  for (const cv::Point2f& p : *oriented) {
    view.corners_px.emplace_back(p.x + kOpenCvOffsetPx, p.y + kOpenCvOffsetPx);
  }
  return view;
}

absl::StatusOr<IntrinsicsFit> FitIntrinsics(const std::vector<BoardView>& views,
                                            const ChessboardSpec& board, bool fix_distortion) {
  if (absl::Status s = board.Validate(); !s.ok()) return s;
  if (views.size() < 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("views: ", views.size(), " board views; the intrinsics need at least 3"));
  }
  const cv::Size size(views[0].width_px, views[0].height_px);
  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> image_points;
  for (size_t i = 0; i < views.size(); ++i) {
    if (views[i].width_px != size.width || views[i].height_px != size.height) {
      return absl::InvalidArgumentError(absl::StrCat("views[", i, "]: ", views[i].width_px, "x",
                                                     views[i].height_px, " px, not ", size.width,
                                                     "x", size.height));
    }
    object_points.push_back(board.CornersInBoard());
    image_points.push_back(OpenCvPoints(views[i]));
  }
  cv::Mat K, dist;
  std::vector<cv::Mat> rvecs, tvecs;
  // k3 stays 0: webcam lenses need k1, k2 (and tangential terms); a free k3 over-fits
  // boards that do not reach the image corners.
  int flags = cv::CALIB_FIX_K3;
  if (fix_distortion) flags |= cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_ZERO_TANGENT_DIST;
  IntrinsicsFit fit;
  try {
    fit.rms_px = cv::calibrateCamera(
        object_points, image_points, size, K, dist, rvecs, tvecs, flags,
        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12));
  } catch (const cv::Exception& e) {
    return absl::FailedPreconditionError(absl::StrCat("intrinsics fit: ", e.what()));
  }
  if (!std::isfinite(fit.rms_px)) return absl::FailedPreconditionError("intrinsics fit diverged");
  fit.intrinsics.width_px = size.width;
  fit.intrinsics.height_px = size.height;
  fit.intrinsics.fx_px = K.at<double>(0, 0);
  fit.intrinsics.fy_px = K.at<double>(1, 1);
  fit.intrinsics.cx_px = K.at<double>(0, 2) + kOpenCvOffsetPx;
  fit.intrinsics.cy_px = K.at<double>(1, 2) + kOpenCvOffsetPx;
  fit.distortion.assign(dist.begin<double>(), dist.end<double>());
  fit.views = static_cast<int>(views.size());
  if (absl::Status s = ValidateIntrinsics(fit.intrinsics); !s.ok()) {
    return absl::FailedPreconditionError(absl::StrCat("intrinsics fit: ", s.message()));
  }
  return fit;
}

absl::StatusOr<ExtrinsicsFit> FitCameraInBase(const BoardView& view, const ChessboardSpec& board,
                                              const PinholeIntrinsics& intrinsics,
                                              const std::vector<double>& distortion,
                                              const Eigen::Isometry3d& X_BT) {
  if (absl::Status s = board.Validate(); !s.ok()) return s;
  if (view.width_px != intrinsics.width_px || view.height_px != intrinsics.height_px) {
    return absl::InvalidArgumentError(absl::StrCat("table view: ", view.width_px, "x",
                                                   view.height_px, " px, intrinsics ",
                                                   intrinsics.width_px, "x", intrinsics.height_px));
  }
  const std::vector<cv::Point3f> object = board.CornersInBoard();
  const std::vector<cv::Point2f> image = OpenCvPoints(view);
  const cv::Matx33d K = OpenCvK(intrinsics);
  cv::Vec3d rvec, tvec;
  std::vector<cv::Point2f> projected;
  try {
    if (!cv::solvePnP(object, image, K, distortion, rvec, tvec, false, cv::SOLVEPNP_ITERATIVE)) {
      return absl::FailedPreconditionError("table view: PnP found no board pose");
    }
    cv::solvePnPRefineLM(object, image, K, distortion, rvec, tvec);
    cv::projectPoints(object, rvec, tvec, K, distortion, projected);
  } catch (const cv::Exception& e) {
    return absl::FailedPreconditionError(absl::StrCat("table view: ", e.what()));
  }
  double sq = 0.0;
  for (size_t k = 0; k < image.size(); ++k) {
    const cv::Point2f d = projected[k] - image[k];
    sq += d.dot(d);
  }
  ExtrinsicsFit fit;
  fit.rms_px = std::sqrt(sq / static_cast<double>(image.size()));
  fit.X_CT = FromRvecTvec(rvec, tvec);
  fit.X_BC = X_BT * fit.X_CT.inverse();
  return fit;
}

Eigen::Isometry3d BoardOnTable(const Eigen::Vector3d& p_BT0, double yaw_rad) {
  Eigen::Isometry3d X_BT = Eigen::Isometry3d::Identity();
  X_BT.linear() = (Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()) *
                   Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                      .toRotationMatrix();
  X_BT.translation() = p_BT0;
  return X_BT;
}

}  // namespace clasp::calibrate
