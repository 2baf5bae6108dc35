// clasp-calibrate's library on rendered boards with a known answer: the intrinsics from
// tilted views, then the camera in the base frame from the board at a known table pose
// (issue 15's bar: within 2 mm and 0.2 degrees).

#include <cmath>
#include <filesystem>
#include <vector>

#include <unistd.h>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/core.hpp"
#include "services/camera/calibration_file.h"
#include "tests/camera/board_render.h"
#include "tests/camera/calibration_scenario.h"
#include "tests/status_matchers.h"
#include "tools/calibrate/board_calibration.h"

namespace clasp::calibrate {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

using testing::AngleDeg;
using testing::Board;
using testing::HeldPoses;
using testing::kPi;
using testing::TrueCameraInBase;
using testing::TrueIntrinsics;

class CalibrationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    cv::theRNG().state = 15;
    std::vector<BoardView> views;
    for (const Eigen::Isometry3d& X_CT : HeldPoses()) {
      absl::StatusOr<BoardView> view =
          DetectBoard(testing::RenderBoard(Board(), TrueIntrinsics(), X_CT), Board());
      ASSERT_TRUE(view.ok()) << view.status();
      views.push_back(*view);
    }
    absl::StatusOr<IntrinsicsFit> fit = FitIntrinsics(views, Board());
    ASSERT_TRUE(fit.ok()) << fit.status();
    fit_ = new IntrinsicsFit(*fit);
  }
  static void TearDownTestSuite() { delete fit_; }

  // Renders the board lying at (p_BT0, yaw) under the true camera and recovers X_BC.
  static absl::StatusOr<ExtrinsicsFit> RecoverCamera(const Eigen::Vector3d& p_BT0, double yaw) {
    const Eigen::Isometry3d X_BT = BoardOnTable(p_BT0, yaw);
    const Eigen::Isometry3d X_CT = TrueCameraInBase().inverse() * X_BT;
    absl::StatusOr<BoardView> view =
        DetectBoard(testing::RenderBoard(Board(), TrueIntrinsics(), X_CT), Board());
    if (!view.ok()) return view.status();
    return FitCameraInBase(*view, Board(), fit_->intrinsics, fit_->distortion, X_BT);
  }

  static IntrinsicsFit* fit_;
};
IntrinsicsFit* CalibrationTest::fit_ = nullptr;

TEST_F(CalibrationTest, RecoversTheIntrinsicsOfRenderedViews) {
  ASSERT_NE(fit_, nullptr);
  const PinholeIntrinsics truth = TrueIntrinsics();
  EXPECT_EQ(fit_->views, 12);
  // Measured: RMS 0.041 px; fx, fy within 0.02 px, cx 0.03 px, cy 0.17 px (the half-pixel
  // convention would show as 0.5).
  EXPECT_LT(fit_->rms_px, 0.08);
  EXPECT_NEAR(fit_->intrinsics.fx_px, truth.fx_px, 0.3);
  EXPECT_NEAR(fit_->intrinsics.fy_px, truth.fy_px, 0.3);
  EXPECT_NEAR(fit_->intrinsics.cx_px, truth.cx_px, 0.3);
  EXPECT_NEAR(fit_->intrinsics.cy_px, truth.cy_px, 0.3);
  ASSERT_EQ(fit_->distortion.size(), 5u);
  std::printf("intrinsics: RMS %.3f px, fx %+.3f fy %+.3f cx %+.3f cy %+.3f px off, k1 %.4f\n",
              fit_->rms_px, fit_->intrinsics.fx_px - truth.fx_px,
              fit_->intrinsics.fy_px - truth.fy_px, fit_->intrinsics.cx_px - truth.cx_px,
              fit_->intrinsics.cy_px - truth.cy_px, fit_->distortion[0]);
  EXPECT_LT(std::abs(fit_->distortion[0]), 0.02);
}

// Issue 15's bar: the camera pose within 2 mm and 0.2 degrees, with the board either way
// round on the table (the colour check tells its corner 0 from the last one). Measured
// (seeded noise): 1.36 mm / 0.11 deg, 0.22 mm / 0.03 deg, 0.20 mm / 0.01 deg.
TEST_F(CalibrationTest, RecoversTheCameraInTheBaseFrameWithin2mmAnd0p2Degrees) {
  ASSERT_NE(fit_, nullptr);
  const Eigen::Isometry3d truth = TrueCameraInBase();
  for (const double yaw : {-kPi / 2 + 0.2, kPi / 2 + 0.2, 0.35}) {
    absl::StatusOr<ExtrinsicsFit> fit = RecoverCamera(Eigen::Vector3d(0.20, 0.10, 0.0), yaw);
    ASSERT_TRUE(fit.ok()) << fit.status();
    const double position_error_mm = (fit->X_BC.translation() - truth.translation()).norm() * 1e3;
    const double angle_error_deg = AngleDeg(fit->X_BC.linear(), truth.linear());
    std::printf("yaw %.2f rad: camera position error %.3f mm, angle error %.4f deg, RMS %.3f px\n",
                yaw, position_error_mm, angle_error_deg, fit->rms_px);
    EXPECT_LT(position_error_mm, 2.0) << "yaw " << yaw;
    EXPECT_LT(angle_error_deg, 0.2) << "yaw " << yaw;
    EXPECT_LT(fit->rms_px, 0.08);
  }
}

TEST_F(CalibrationTest, CalibrationFileRoundTrips) {
  ASSERT_NE(fit_, nullptr);
  absl::StatusOr<ExtrinsicsFit> extrinsics = RecoverCamera(Eigen::Vector3d(0.2, 0.1, 0.0), 0.35);
  ASSERT_TRUE(extrinsics.ok()) << extrinsics.status();
  camera::CameraCalibration c;
  c.intrinsics = fit_->intrinsics;
  c.distortion = fit_->distortion;
  c.X_BC = extrinsics->X_BC;
  c.intrinsics_rms_px = fit_->rms_px;
  c.extrinsics_rms_px = extrinsics->rms_px;
  c.views = fit_->views;
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("clasp_calibration_" + std::to_string(getpid()) + ".json"))
                               .string();
  ASSERT_TRUE(camera::WriteCalibrationFile(path, c).ok());
  absl::StatusOr<camera::CameraCalibration> back = camera::ReadCalibrationFile(path);
  std::filesystem::remove(path);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_DOUBLE_EQ(back->intrinsics.fx_px, c.intrinsics.fx_px);
  EXPECT_DOUBLE_EQ(back->intrinsics.cy_px, c.intrinsics.cy_px);
  EXPECT_EQ(back->distortion, c.distortion);
  ASSERT_TRUE(back->X_BC.has_value());
  EXPECT_LT((back->X_BC->translation() - c.X_BC->translation()).norm(), 1e-12);
  EXPECT_LT(AngleDeg(back->X_BC->linear(), c.X_BC->linear()), 1e-6);
  EXPECT_EQ(back->views, 12);
  absl::StatusOr<CameraModel> model = back->Model();
  ASSERT_TRUE(model.ok());
  EXPECT_EQ(model->intrinsics.width_px, 640);
}

// A webcam-like lens (barrel distortion): the fit recovers the distortion, the camera pose
// comes out within the bar from the raw table view, and the Undistorter turns the raw view
// into the pinhole image the coordinator's frames carry (the same pose from it, no distortion).
TEST(DistortedCalibrationTest, RecoversTheLensAndUndistortsToThePinholeModel) {
  const std::vector<double> lens = {-0.20, 0.06, 0.0005, -0.0003, 0.0};
  cv::theRNG().state = 17;
  std::vector<BoardView> views;
  for (const Eigen::Isometry3d& X_CT : HeldPoses()) {
    const cv::Mat raw = testing::Distort(testing::RenderBoard(Board(), TrueIntrinsics(), X_CT),
                                         TrueIntrinsics(), lens);
    absl::StatusOr<BoardView> view = DetectBoard(raw, Board());
    ASSERT_TRUE(view.ok()) << view.status();
    views.push_back(*view);
  }
  absl::StatusOr<IntrinsicsFit> fit = FitIntrinsics(views, Board());
  ASSERT_TRUE(fit.ok()) << fit.status();
  std::printf("distorted: RMS %.3f px, fx %+.3f px, k1 %.4f (true %.2f), k2 %.4f (true %.2f)\n",
              fit->rms_px, fit->intrinsics.fx_px - TrueIntrinsics().fx_px, fit->distortion[0],
              lens[0], fit->distortion[1], lens[1]);
  // Measured: RMS 0.046 px, fx 0.011 px off, k1 -0.2029, k2 0.071 (k2 trades with k1).
  EXPECT_LT(fit->rms_px, 0.07);
  EXPECT_NEAR(fit->distortion[0], lens[0], 0.01);
  EXPECT_NEAR(fit->intrinsics.fx_px, TrueIntrinsics().fx_px, 0.3);

  const Eigen::Isometry3d X_BT = BoardOnTable(Eigen::Vector3d(0.20, 0.10, 0.0), 0.35);
  const Eigen::Isometry3d truth = TrueCameraInBase();
  const cv::Mat raw_table =
      testing::Distort(testing::RenderBoard(Board(), TrueIntrinsics(), truth.inverse() * X_BT),
                       TrueIntrinsics(), lens);
  absl::StatusOr<BoardView> raw_view = DetectBoard(raw_table, Board());
  ASSERT_TRUE(raw_view.ok()) << raw_view.status();
  absl::StatusOr<ExtrinsicsFit> from_raw =
      FitCameraInBase(*raw_view, Board(), fit->intrinsics, fit->distortion, X_BT);
  ASSERT_TRUE(from_raw.ok()) << from_raw.status();

  camera::CameraCalibration calibration;
  calibration.intrinsics = fit->intrinsics;
  calibration.distortion = fit->distortion;
  absl::StatusOr<camera::Undistorter> undistorter = camera::Undistorter::Create(calibration);
  ASSERT_TRUE(undistorter.ok()) << undistorter.status();
  absl::StatusOr<cv::Mat> pinhole = undistorter->Apply(raw_table);
  ASSERT_TRUE(pinhole.ok());
  absl::StatusOr<BoardView> pinhole_view = DetectBoard(*pinhole, Board());
  ASSERT_TRUE(pinhole_view.ok()) << pinhole_view.status();
  absl::StatusOr<ExtrinsicsFit> from_pinhole =
      FitCameraInBase(*pinhole_view, Board(), fit->intrinsics, {}, X_BT);
  ASSERT_TRUE(from_pinhole.ok()) << from_pinhole.status();

  // Measured: 0.15 mm / 0.05 deg from the raw view, 0.46 mm / 0.05 deg from the undistorted.
  for (const ExtrinsicsFit* f : {&*from_raw, &*from_pinhole}) {
    const double mm = (f->X_BC.translation() - truth.translation()).norm() * 1e3;
    const double deg = AngleDeg(f->X_BC.linear(), truth.linear());
    std::printf("distorted, %s: camera position error %.3f mm, angle error %.4f deg, RMS %.3f px\n",
                f == &*from_raw ? "raw view" : "undistorted view", mm, deg, f->rms_px);
    EXPECT_LT(mm, 2.0);
    EXPECT_LT(deg, 0.2);
  }
}

TEST(BoardDetectionTest, RefusesAmbiguousBoardsEmptyImagesAndTooFewViews) {
  EXPECT_THAT(DetectBoard(cv::Mat(480, 640, CV_8UC3, cv::Scalar(120, 120, 120)), Board()).status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("9x6 chessboard")));
  EXPECT_THAT(DetectBoard(cv::Mat(), Board()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("image")));
  EXPECT_THAT(DetectBoard(cv::Mat(480, 640, CV_8UC3), ChessboardSpec{8, 6, 0.03}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("parity")));
  EXPECT_THAT(FitIntrinsics({}, Board()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("at least 3")));
}

}  // namespace
}  // namespace clasp::calibrate
