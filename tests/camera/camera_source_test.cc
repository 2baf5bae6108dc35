// Camera sources (folder of images, video file) and the calibration file's checks.

#include "services/camera/camera_source.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "services/camera/calibration_file.h"
#include "tests/status_matchers.h"
#ifdef CLASP_HAVE_OPENCV_VIDEOIO
#include "opencv2/videoio.hpp"
#endif

namespace clasp::camera {
namespace {

namespace fs = std::filesystem;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

class TempDir {
 public:
  TempDir()
      : path_(fs::temp_directory_path() /
              ("clasp_camera_" + std::to_string(getpid()) + "_" + std::to_string(counter_++))) {
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string Path(const std::string& name = "") const { return (path_ / name).string(); }

 private:
  static inline int counter_ = 0;
  fs::path path_;
};

// A 64x48 frame whose pixels are all RGB (r, g, b), written in OpenCV's BGR order.
void WriteFrame(const std::string& path, int r, int g, int b) {
  ASSERT_TRUE(cv::imwrite(path, cv::Mat(48, 64, CV_8UC3, cv::Scalar(b, g, r))));
}

TEST(CameraSourceTest, ParsesTheThreeSchemesAndNamesTheFieldOtherwise) {
  absl::StatusOr<CameraSourceSpec> v4l2 = ParseCameraSource("v4l2:/dev/video0", "camera.source");
  ASSERT_TRUE(v4l2.ok());
  EXPECT_EQ(v4l2->kind, CameraSourceSpec::Kind::kV4l2);
  EXPECT_EQ(v4l2->location, "/dev/video0");
  EXPECT_EQ(ParseCameraSource("video:a.mp4", "f")->kind, CameraSourceSpec::Kind::kVideoFile);
  EXPECT_EQ(ParseCameraSource("images:/tmp/x", "f")->location, "/tmp/x");
  EXPECT_THAT(ParseCameraSource("rtsp://cam", "robots[0].camera.source").status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("robots[0].camera.source: 'rtsp://cam' is not")));
  EXPECT_THAT(ParseCameraSource("images:", "camera.source").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("names no")));
}

TEST(CameraSourceTest, FolderServesImagesInNameOrderAsRgbAndLoops) {
  TempDir dir;
  WriteFrame(dir.Path("b.png"), 0, 200, 0);
  WriteFrame(dir.Path("a.png"), 200, 0, 0);
  WriteFrame(dir.Path("c.jpg"), 0, 0, 200);
  std::ofstream(dir.Path("notes.txt")) << "not an image";
  CameraSourceSpec spec{CameraSourceSpec::Kind::kImageFolder, dir.Path(), 0, 0, true};
  absl::StatusOr<std::unique_ptr<CameraSource>> source = OpenCameraSource(spec);
  ASSERT_TRUE(source.ok()) << source.status();
  EXPECT_THAT((*source)->Describe(), HasSubstr("(3 files)"));
  // a.png red, b.png green, c.jpg blue, then a.png again; channel order RGB.
  const int expected_channel[] = {0, 1, 2, 0};
  for (int want : expected_channel) {
    absl::StatusOr<cv::Mat> rgb = (*source)->Grab();
    ASSERT_TRUE(rgb.ok()) << rgb.status();
    ASSERT_EQ(rgb->type(), CV_8UC3);
    const cv::Vec3b px = rgb->at<cv::Vec3b>(10, 10);
    for (int c = 0; c < 3; ++c) {
      if (c == want) {
        EXPECT_GT(px[c], 180) << "channel " << c;
      } else {
        EXPECT_LT(px[c], 30) << "channel " << c;
      }
    }
  }
  spec.loop = false;
  source = OpenCameraSource(spec);
  ASSERT_TRUE(source.ok());
  for (int i = 0; i < 3; ++i) ASSERT_TRUE((*source)->Grab().ok());
  EXPECT_THAT((*source)->Grab().status(),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("no more")));
}

TEST(CameraSourceTest, OpenErrorsNameWhatIsMissing) {
  TempDir dir;
  EXPECT_THAT(OpenCameraSource({CameraSourceSpec::Kind::kImageFolder, dir.Path("nope")}).status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("no such folder")));
  EXPECT_THAT(OpenCameraSource({CameraSourceSpec::Kind::kImageFolder, dir.Path()}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("no .png")));
  // An image file that does not decode is DATA_LOSS at its turn, not a crash.
  std::ofstream(dir.Path("broken.png")) << "garbage";
  absl::StatusOr<std::unique_ptr<CameraSource>> source =
      OpenCameraSource({CameraSourceSpec::Kind::kImageFolder, dir.Path()});
  ASSERT_TRUE(source.ok());
  EXPECT_THAT((*source)->Grab().status(),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("broken.png")));
  if (VideoCaptureAvailable()) {
    EXPECT_THAT(OpenCameraSource({CameraSourceSpec::Kind::kVideoFile, dir.Path("x.avi")}).status(),
                StatusIs(absl::StatusCode::kNotFound, HasSubstr("no such file")));
    EXPECT_THAT(OpenCameraSource({CameraSourceSpec::Kind::kV4l2, "/dev/clasp-no-camera"}).status(),
                StatusIs(absl::StatusCode::kNotFound, HasSubstr("no such device")));
  } else {
    EXPECT_THAT(OpenCameraSource({CameraSourceSpec::Kind::kVideoFile, dir.Path("x.avi")}).status(),
                StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("videoio")));
  }
}

#ifdef CLASP_HAVE_OPENCV_VIDEOIO
TEST(CameraSourceTest, VideoFileServesItsFramesAndLoops) {
  TempDir dir;
  const std::string path = dir.Path("table.avi");
  {
    cv::VideoWriter writer(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0,
                           cv::Size(64, 48));
    ASSERT_TRUE(writer.isOpened());
    for (int i = 0; i < 3; ++i)
      writer.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar(0, 0, 60 + 80 * i)));
  }
  absl::StatusOr<std::unique_ptr<CameraSource>> source =
      OpenCameraSource({CameraSourceSpec::Kind::kVideoFile, path, 0, 0, true});
  ASSERT_TRUE(source.ok()) << source.status();
  // Red rises 60, 140, 220 (JPEG-coded: within 12), then the first frame again.
  const int expected_red[] = {60, 140, 220, 60};
  for (int red : expected_red) {
    absl::StatusOr<cv::Mat> rgb = (*source)->Grab();
    ASSERT_TRUE(rgb.ok()) << rgb.status();
    ASSERT_EQ(rgb->size(), cv::Size(64, 48));
    EXPECT_NEAR(rgb->at<cv::Vec3b>(20, 30)[0], red, 12);
    EXPECT_LT(rgb->at<cv::Vec3b>(20, 30)[2], 20);
  }
}
#endif

TEST(CalibrationFileTest, NamesTheBadField) {
  TempDir dir;
  auto write = [&](const std::string& text) {
    std::ofstream(dir.Path("c.json")) << text;
    return ReadCalibrationFile(dir.Path("c.json"));
  };
  const std::string head =
      R"({"image_width_px": 640, "image_height_px": 480, "fy_px": 600, "cx_px": 320, "cy_px": 240)";
  EXPECT_THAT(write(head + "}").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fx_px")));
  EXPECT_THAT(write(head + R"(, "fx_px": -1})").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fx_px")));
  EXPECT_THAT(write(head + R"(, "fx_px": 600, "distortion": [0.1, 0.2, 0.3]})").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("distortion")));
  EXPECT_THAT(write(head + R"(, "fx_px": 600, "X_BC": {"translation_m": [0, 0, 1],
                                "rotation_xyzw": [0, 0, 0, 2]}})")
                  .status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("X_BC.rotation_xyzw")));
  EXPECT_THAT(write("{ not json").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not JSON")));
  EXPECT_THAT(ReadCalibrationFile(dir.Path("none.json")).status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("cannot open")));
  // Intrinsics only: readable, but no camera model for a robot.
  absl::StatusOr<CameraCalibration> intrinsics_only = write(head + R"(, "fx_px": 600})");
  ASSERT_TRUE(intrinsics_only.ok()) << intrinsics_only.status();
  EXPECT_THAT(intrinsics_only->Model().status(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("X_BC")));
}

TEST(UndistorterTest, PassesPinholeFramesAndChecksTheSize) {
  CameraCalibration c;
  c.intrinsics = {64, 48, 60.0, 60.0, 32.0, 24.0};
  absl::StatusOr<Undistorter> none = Undistorter::Create(c);
  ASSERT_TRUE(none.ok());
  const cv::Mat frame(48, 64, CV_8UC3, cv::Scalar(1, 2, 3));
  absl::StatusOr<cv::Mat> same = none->Apply(frame);
  ASSERT_TRUE(same.ok());
  EXPECT_EQ(same->data, frame.data);  // no copy for a pinhole camera
  EXPECT_THAT(none->Apply(cv::Mat(480, 640, CV_8UC3)).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("calibration is 64x48")));
#ifdef CLASP_HAVE_OPENCV_CALIB3D
  // k1 > 0: the undistorted frame's corners map to points outside the captured one (black).
  c.distortion = {0.3, 0.0, 0.0, 0.0, 0.0};
  absl::StatusOr<Undistorter> barrel = Undistorter::Create(c);
  ASSERT_TRUE(barrel.ok()) << barrel.status();
  const cv::Mat white(48, 64, CV_8UC3, cv::Scalar(255, 255, 255));
  absl::StatusOr<cv::Mat> out = barrel->Apply(white);
  ASSERT_TRUE(out.ok());
  EXPECT_EQ(out->at<cv::Vec3b>(24, 32)[0], 255);  // the centre stays
  EXPECT_LT(out->at<cv::Vec3b>(0, 0)[0], 255);    // a corner pulled in from outside
#endif
}

}  // namespace
}  // namespace clasp::camera
