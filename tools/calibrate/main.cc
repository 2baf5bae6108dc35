// clasp-calibrate: a real camera's calibration file for a robot file (docs/REAL_ROBOT.md).
// Intrinsics and distortion from views of a printed chessboard, then the camera in the arm's
// base frame from one view of the board lying at a known pose on the table; prints the
// reprojection errors and writes the file.

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/camera/calibration_file.h"
#include "services/camera/camera_source.h"
#include "tools/calibrate/board_calibration.h"

ABSL_FLAG(std::string, board, "9x6",
          "Inner corners of the chessboard, COLSxROWS (parities differ)");
ABSL_FLAG(double, square_m, 0.030, "Side of one printed square, metres (measure the print)");
ABSL_FLAG(std::string, intrinsics, "",
          "Board views for the intrinsics: a camera source (images:DIR, video:FILE, "
          "v4l2:/dev/video0) or a folder of images");
ABSL_FLAG(int, views, 20, "Board views to collect from --intrinsics (a folder: all of them)");
ABSL_FLAG(int, max_frames, 2000, "Frames to read from a camera or video before giving up");
ABSL_FLAG(std::string, intrinsics_from, "",
          "Take the intrinsics from this calibration file instead (after moving the camera)");
ABSL_FLAG(bool, fix_distortion, false, "Fit a pure pinhole (rectified or synthetic images)");
ABSL_FLAG(std::string, table, "",
          "The board lying on the table: an image file or a camera source (its first frame "
          "that shows the board)");
ABSL_FLAG(std::string, board_origin_m, "",
          "x,y,z of the board's inner corner 0 in the arm's base frame, metres");
ABSL_FLAG(double, board_yaw_rad, 0.0,
          "Angle of the board's x axis (along a row of corners) about base z from base x");
ABSL_FLAG(std::string, out, "", "Calibration file to write");
ABSL_FLAG(std::string, print_board, "", "Write a printable board PNG here and exit");
ABSL_FLAG(int, print_px_per_square, 120, "Pixels per square of --print_board");

namespace {

using clasp::calibrate::BoardView;
using clasp::calibrate::ChessboardSpec;

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
  return 1;
}

absl::StatusOr<ChessboardSpec> BoardFromFlags() {
  ChessboardSpec board;
  const std::vector<std::string> parts = absl::StrSplit(absl::GetFlag(FLAGS_board), 'x');
  if (parts.size() != 2 || !absl::SimpleAtoi(parts[0], &board.inner_cols) ||
      !absl::SimpleAtoi(parts[1], &board.inner_rows)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--board: '", absl::GetFlag(FLAGS_board), "' is not COLSxROWS"));
  }
  board.square_m = absl::GetFlag(FLAGS_square_m);
  if (absl::Status s = board.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--board/--square_m: ", s.message()));
  }
  return board;
}

// A camera source from a flag: a scheme, or a bare folder (images:) / file (one image).
absl::StatusOr<std::unique_ptr<clasp::camera::CameraSource>> SourceFromFlag(
    const std::string& value, const std::string& flag, bool loop) {
  clasp::camera::CameraSourceSpec spec;
  if (absl::StrContains(value, ':')) {
    absl::StatusOr<clasp::camera::CameraSourceSpec> parsed =
        clasp::camera::ParseCameraSource(value, flag);
    if (!parsed.ok()) return parsed.status();
    spec = *parsed;
  } else {
    spec.kind = clasp::camera::CameraSourceSpec::Kind::kImageFolder;
    spec.location = value;
  }
  spec.loop = loop;
  absl::StatusOr<std::unique_ptr<clasp::camera::CameraSource>> source =
      clasp::camera::OpenCameraSource(spec);
  if (!source.ok()) {
    return absl::Status(source.status().code(),
                        absl::StrCat(flag, ": ", source.status().message()));
  }
  return source;
}

// Board views from --intrinsics: every image of a folder, or up to --views frames of a
// camera or video in which the board is seen.
absl::StatusOr<std::vector<BoardView>> CollectViews(const ChessboardSpec& board) {
  const std::string value = absl::GetFlag(FLAGS_intrinsics);
  absl::StatusOr<std::unique_ptr<clasp::camera::CameraSource>> source =
      SourceFromFlag(value, "--intrinsics", /*loop=*/false);
  if (!source.ok()) return source.status();
  std::vector<BoardView> views;
  const int want = absl::GetFlag(FLAGS_views);
  for (int frame = 0;
       frame < absl::GetFlag(FLAGS_max_frames) && static_cast<int>(views.size()) < want; ++frame) {
    absl::StatusOr<cv::Mat> rgb = (*source)->Grab();
    if (absl::IsOutOfRange(rgb.status())) break;  // the end of a folder or file
    if (!rgb.ok()) return rgb.status();
    absl::StatusOr<BoardView> view = clasp::calibrate::DetectBoard(*rgb, board);
    if (view.ok()) {
      views.push_back(*std::move(view));
    } else {
      std::fprintf(stderr, "frame %d: %s\n", frame, std::string(view.status().message()).c_str());
    }
  }
  return views;
}

absl::StatusOr<cv::Mat> TableImage() {
  const std::string value = absl::GetFlag(FLAGS_table);
  if (!absl::StrContains(value, ':')) {
    cv::Mat bgr = cv::imread(value, cv::IMREAD_COLOR);
    if (bgr.empty()) return absl::NotFoundError(absl::StrCat("--table: cannot read ", value));
    cv::Mat rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    return rgb;
  }
  absl::StatusOr<std::unique_ptr<clasp::camera::CameraSource>> source =
      SourceFromFlag(value, "--table", /*loop=*/false);
  if (!source.ok()) return source.status();
  return (*source)->Grab();
}

absl::StatusOr<Eigen::Vector3d> BoardOriginFromFlag() {
  const std::vector<std::string> parts = absl::StrSplit(absl::GetFlag(FLAGS_board_origin_m), ',');
  Eigen::Vector3d p;
  if (parts.size() != 3) {
    return absl::InvalidArgumentError("--board_origin_m: needs x,y,z in metres");
  }
  for (int i = 0; i < 3; ++i) {
    if (!absl::SimpleAtod(parts[i], &p[i]) || !std::isfinite(p[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("--board_origin_m: '", parts[i], "' is not a number"));
    }
  }
  return p;
}

// Step 1: the intrinsics, fitted to the board views or taken from an earlier calibration.
absl::Status Intrinsics(const ChessboardSpec& board, clasp::camera::CameraCalibration* out) {
  if (const std::string from = absl::GetFlag(FLAGS_intrinsics_from); !from.empty()) {
    absl::StatusOr<clasp::camera::CameraCalibration> earlier =
        clasp::camera::ReadCalibrationFile(from);
    if (!earlier.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--intrinsics_from: ", earlier.status().message()));
    }
    *out = *earlier;
    out->X_BC.reset();
    out->extrinsics_rms_px = -1.0;
    return absl::OkStatus();
  }
  if (absl::GetFlag(FLAGS_intrinsics).empty()) {
    return absl::InvalidArgumentError("--intrinsics or --intrinsics_from: required");
  }
  absl::StatusOr<std::vector<BoardView>> views = CollectViews(board);
  if (!views.ok()) return views.status();
  absl::StatusOr<clasp::calibrate::IntrinsicsFit> fit =
      clasp::calibrate::FitIntrinsics(*views, board, absl::GetFlag(FLAGS_fix_distortion));
  if (!fit.ok()) return fit.status();
  out->intrinsics = fit->intrinsics;
  out->distortion = fit->distortion;
  out->intrinsics_rms_px = fit->rms_px;
  out->views = fit->views;
  std::printf(
      "intrinsics: %d views, reprojection RMS %.3f px; fx %.2f fy %.2f cx %.2f cy %.2f px\n",
      fit->views, fit->rms_px, fit->intrinsics.fx_px, fit->intrinsics.fy_px, fit->intrinsics.cx_px,
      fit->intrinsics.cy_px);
  return absl::OkStatus();
}

// Step 2: the camera in the base frame, from the board at its known pose on the table.
absl::Status CameraInBase(const ChessboardSpec& board, clasp::camera::CameraCalibration* out) {
  absl::StatusOr<Eigen::Vector3d> origin = BoardOriginFromFlag();
  if (!origin.ok()) return origin.status();
  absl::StatusOr<cv::Mat> table = TableImage();
  if (!table.ok()) return table.status();
  absl::StatusOr<BoardView> view = clasp::calibrate::DetectBoard(*table, board);
  if (!view.ok()) {
    return absl::Status(view.status().code(), absl::StrCat("--table: ", view.status().message()));
  }
  const Eigen::Isometry3d X_BT =
      clasp::calibrate::BoardOnTable(*origin, absl::GetFlag(FLAGS_board_yaw_rad));
  absl::StatusOr<clasp::calibrate::ExtrinsicsFit> fit =
      clasp::calibrate::FitCameraInBase(*view, board, out->intrinsics, out->distortion, X_BT);
  if (!fit.ok()) return fit.status();
  out->X_BC = fit->X_BC;
  out->extrinsics_rms_px = fit->rms_px;
  const Eigen::Vector3d p = fit->X_BC.translation();
  std::printf("camera in base: p_BC = (%.4f, %.4f, %.4f) m; table view reprojection RMS %.3f px\n",
              p.x(), p.y(), p.z(), fit->rms_px);
  return absl::OkStatus();
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "clasp-calibrate --intrinsics=SOURCE|DIR --table=IMAGE|SOURCE --board_origin_m=X,Y,Z "
      "[--board_yaw_rad=A] [--board=9x6 --square_m=0.03] --out=FILE\n"
      "  or: clasp-calibrate --print_board=board.png");
  absl::ParseCommandLine(argc, argv);
  absl::StatusOr<ChessboardSpec> board = BoardFromFlags();
  if (!board.ok()) return Fail(board.status());

  if (const std::string path = absl::GetFlag(FLAGS_print_board); !path.empty()) {
    cv::Mat bgr;
    cv::cvtColor(clasp::calibrate::DrawChessboard(*board, absl::GetFlag(FLAGS_print_px_per_square)),
                 bgr, cv::COLOR_RGB2BGR);
    if (!cv::imwrite(path, bgr)) return Fail(absl::InternalError("--print_board: cannot write"));
    std::printf("wrote %s: print it so that one square measures --square_m\n", path.c_str());
    return 0;
  }
  if (absl::GetFlag(FLAGS_out).empty()) return Fail(absl::InvalidArgumentError("--out: required"));

  clasp::camera::CameraCalibration calibration;
  if (absl::Status s = Intrinsics(*board, &calibration); !s.ok()) return Fail(s);
  if (!absl::GetFlag(FLAGS_table).empty()) {
    if (absl::Status s = CameraInBase(*board, &calibration); !s.ok()) return Fail(s);
  } else {
    std::printf("no --table view: the file has no X_BC (a robot file needs it)\n");
  }
  if (absl::Status s = clasp::camera::WriteCalibrationFile(absl::GetFlag(FLAGS_out), calibration);
      !s.ok()) {
    return Fail(s);
  }
  std::printf("wrote %s\n", absl::GetFlag(FLAGS_out).c_str());
  return 0;
}
