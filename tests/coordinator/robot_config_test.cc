// Real robots from a robots file: parsing and the errors that name the field, the camera
// stage over a folder of images, and the RGB-only frame it gives going through perception's
// RGB-only pathway.

#include "services/coordinator/robot_config.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <string>

#include "absl/strings/str_replace.h"
#include "gmock/gmock.h"
#include "grpcpp/create_channel.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/perception/perceiver.h"
#include "services/perception/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::coordinator {
namespace {

namespace fs = std::filesystem;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::StartsWith;

constexpr int kSizePx = 320;

// A robot table recorded as a folder of images: a synthetic scene (4 objects, no zones drawn)
// seen by a calibrated top-down camera, and its calibration file.
class RobotFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("clasp_robot_file_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_ / "frames");
    camera_ = perception::synthetic::TopDownCamera(kSizePx);
    absl::StatusOr<perception::synthetic::SyntheticScene> scene =
        perception::synthetic::RandomScene(4, /*seed=*/15, camera_, /*with_zones=*/false);
    ASSERT_TRUE(scene.ok()) << scene.status();
    scene_ = *scene;
    const perception::synthetic::SyntheticFrame frame = perception::synthetic::Render(scene_);
    cv::Mat bgr;
    cv::cvtColor(frame.rgb, bgr, cv::COLOR_RGB2BGR);
    ASSERT_TRUE(cv::imwrite((dir_ / "frames" / "0001.png").string(), bgr));
    camera::CameraCalibration calibration;
    calibration.intrinsics = camera_.intrinsics;
    calibration.X_BC = camera_.X_BC;
    ASSERT_TRUE(camera::WriteCalibrationFile((dir_ / "calib.json").string(), calibration).ok());
    camera::CameraCalibration intrinsics_only = calibration;
    intrinsics_only.X_BC.reset();
    ASSERT_TRUE(
        camera::WriteCalibrationFile((dir_ / "intrinsics.json").string(), intrinsics_only).ok());
  }
  void TearDown() override { fs::remove_all(dir_); }

  // A valid one-robot file; `replace` swaps a substring of the robot object for a mistake.
  absl::StatusOr<std::vector<RobotConfig>> Parse(const std::string& from = "",
                                                 const std::string& to = "") {
    std::string robot = R"({"name": "desk-arm", "controller": "127.0.0.1:1",
        "camera": {"source": "images:frames", "width_px": 320, "height_px": 320},
        "calibration_file": "calib.json",
        "zones": [{"name": "toys", "category": "CATEGORY_TOYS", "center_m": {"x": 0.3, "y": 0.35},
                   "size_m": {"x": 0.16, "y": 0.12}},
                  {"name": "tools", "center_m": {"x": 0.45, "y": 0.35},
                   "size_m": {"x": 0.16, "y": 0.12}, "yaw_rad": 0.1}]})";
    if (!from.empty()) robot = absl::StrReplaceAll(robot, {{from, to}});
    const std::string path = (dir_ / "robots.json").string();
    std::ofstream(path) << R"({"robots": [)" << robot << "]}";
    return LoadRobotsFile(path);
  }

  fs::path dir_;
  CameraModel camera_;
  perception::synthetic::SyntheticScene scene_;
};

TEST_F(RobotFileTest, ParsesARobotWithPathsFromTheFilesFolder) {
  absl::StatusOr<std::vector<RobotConfig>> robots = Parse();
  ASSERT_TRUE(robots.ok()) << robots.status();
  ASSERT_EQ(robots->size(), 1u);
  const RobotConfig& r = robots->front();
  EXPECT_EQ(r.name, "desk-arm");
  EXPECT_EQ(r.controller_address, "127.0.0.1:1");
  EXPECT_EQ(r.camera.kind, camera::CameraSourceSpec::Kind::kImageFolder);
  EXPECT_EQ(r.camera.location, (dir_ / "frames").string());
  EXPECT_EQ(r.calibration_file, (dir_ / "calib.json").string());
  ASSERT_TRUE(r.calibration.X_BC.has_value());
  EXPECT_LT((r.calibration.X_BC->translation() - camera_.X_BC.translation()).norm(), 1e-12);
  ASSERT_EQ(r.zones.size(), 2u);
  EXPECT_EQ(r.zones[0].category, Category::kToys);
  EXPECT_EQ(r.zones[1].category, Category::kTools);  // from its name
  EXPECT_DOUBLE_EQ(r.zones[1].yaw_rad, 0.1);
  // The cell: DefaultCell() with these zones.
  ASSERT_EQ(r.cell.zones.size(), 2u);
  EXPECT_DOUBLE_EQ(r.cell.gripper.pad.thickness_m, cell::DefaultCell().gripper.pad.thickness_m);
}

TEST_F(RobotFileTest, TheCellPartOverridesTheDefaultCellAndMayCarryTheZones) {
  absl::StatusOr<std::vector<RobotConfig>> robots =
      Parse(R"("calibration_file": "calib.json",)",
            R"("calibration_file": "calib.json", "cell": {"table": {"thickness_m": 0.03},
                     "floors": {"min_link_height_m": 0.05}},)");
  ASSERT_TRUE(robots.ok()) << robots.status();
  EXPECT_DOUBLE_EQ(robots->front().cell.table.thickness_m, 0.03);
  EXPECT_DOUBLE_EQ(robots->front().cell.floors.min_link_height_m, 0.05);
  EXPECT_EQ(robots->front().cell.table.table_max, cell::DefaultCell().table.table_max);
  // The zones in cell.zones instead of beside it.
  robots = ParseRobotsJson(
      R"({"robots": [{"name": "a", "controller": "h:1", "camera": {"source": "images:frames"},
          "calibration_file": "calib.json", "cell": {"zones": [{"name": "blocks",
          "center_m": {"x": 0.3, "y": -0.35}, "size_m": {"x": 0.1, "y": 0.1}}]}}]})",
      dir_.string());
  ASSERT_TRUE(robots.ok()) << robots.status();
  ASSERT_EQ(robots->front().zones.size(), 1u);
  EXPECT_EQ(robots->front().zones[0].category, Category::kBlocks);
  EXPECT_EQ(robots->front().cell.zones.size(), 1u);
}

TEST_F(RobotFileTest, BadFilesNameTheField) {
  struct Case {
    std::string from, to, message;
  };
  const std::vector<Case> cases = {
      {R"("name": "desk-arm")", R"("name": "sim-3")", "robots[0].name: 'sim-3'"},
      {R"("name": "desk-arm")", R"("name": "desk arm")", "robots[0].name: 'desk arm'"},
      {R"("controller": "127.0.0.1:1")", R"("controler": "127.0.0.1:1")",
       "robots[0].controler: unknown field"},
      {R"("controller": "127.0.0.1:1",)", "", "robots[0].controller: missing"},
      {"images:frames", "rtsp:cam", "robots[0].camera.source: 'rtsp:cam' is not"},
      {R"("width_px": 320)", R"("width_px": 640)", "robots[0].camera: asks for 640x320 px"},
      {R"("width_px": 320)", R"("width_px": -1)", "robots[0].camera.width_px: must be"},
      {"calib.json", "missing.json", "robots[0].calibration_file: "},
      {"calib.json", "intrinsics.json", "robots[0].calibration_file: "},
      {R"("x": 0.16, "y": 0.12}},)", R"("x": 0.16, "y": -0.12}},)", "robots[0].zones[0].size_m"},
      {R"("category": "CATEGORY_TOYS")", R"("category": "CATEGORY_TOY")", "robots[0].zones[0]: "},
      {R"("name": "toys", "category": "CATEGORY_TOYS")", R"("name": "bins")",
       "robots[0].zones[0].category: unknown"},
      {R"("center_m": {"x": 0.3, "y": 0.35})", R"("center_m": {"x": 3.0, "y": 0.35})",
       "robots[0].zones[0].center_m: (3, 0.35) m is not on the table [-0.3, 0.9]"},
      {R"("calibration_file": "calib.json",)",
       R"("calibration_file": "calib.json", "cell": {"zones": [{"name": "toys", "center_m": {"x": 0.3, "y": 0.35}, "size_m": {"x": 0.1, "y": 0.1}}]},)",
       "robots[0].zones: given twice"},
      {R"("calibration_file": "calib.json",)",
       R"("calibration_file": "calib.json", "cell": {"table": {"thickness_m": -0.03}},)",
       "robots[0].cell.table.thickness_m must be finite and > 0"},
  };
  for (const Case& c : cases) {
    EXPECT_THAT(Parse(c.from, c.to).status(),
                StatusIs(absl::StatusCode::kInvalidArgument, StartsWith(c.message)))
        << c.from << " -> " << c.to;
  }
  // Zones missing altogether.
  absl::StatusOr<std::vector<RobotConfig>> no_zones = ParseRobotsJson(
      R"({"robots": [{"name": "a", "controller": "h:1", "camera": {"source": "images:frames"},
                      "calibration_file": "calib.json"}]})",
      dir_.string());
  EXPECT_THAT(no_zones.status(),
              StatusIs(absl::StatusCode::kInvalidArgument, StartsWith("robots[0].zones: missing")));
  // The same robot twice; not JSON; no robots.
  std::string one = R"({"name": "a", "controller": "h:1", "camera": {"source": "images:frames"},
      "calibration_file": "calib.json", "zones": [{"name": "toys", "center_m": {"x": 0.3, "y": 0.3},
      "size_m": {"x": 0.1, "y": 0.1}}]})";
  EXPECT_THAT(ParseRobotsJson(R"({"robots": [)" + one + "," + one + "]}", dir_.string()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       StartsWith("robots[1].name: 'a' is configured twice")));
  EXPECT_THAT(ParseRobotsJson("{", "").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not JSON")));
  EXPECT_THAT(ParseRobotsJson(R"({"robots": []})", "").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, StartsWith("robots: missing")));
  EXPECT_THAT(LoadRobotsFile((dir_ / "none.json").string()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("cannot read")));
}

TEST_F(RobotFileTest, RealRobotStagesCaptureCalibratedRgbOnlyFramesWithTheZones) {
  absl::StatusOr<std::vector<RobotConfig>> robots = Parse();
  ASSERT_TRUE(robots.ok()) << robots.status();
  ServiceChannels channels;
  const auto unused = grpc::CreateChannel("127.0.0.1:1", grpc::InsecureChannelCredentials());
  channels = {unused, unused, unused, unused, unused};
  absl::StatusOr<RobotStages> stages = RealRobotStages(robots->front(), channels, unused);
  ASSERT_TRUE(stages.ok()) << stages.status();
  EXPECT_TRUE(stages->Validate().ok());
  EXPECT_EQ(stages->robot_name, "desk-arm");
  EXPECT_FALSE(stages->prepare);  // no scene setup on a real table
  EXPECT_TRUE(stages->world_kept_across_restart);
  EXPECT_EQ(stages->view_clear_after, MotionPhase::kSleep);

  std::set<std::string> ids;
  for (int i = 0; i < 3; ++i) {
    absl::StatusOr<Frame> frame =
        stages->camera->Capture(absl::Now() + absl::Seconds(5), CancelToken());
    ASSERT_TRUE(frame.ok()) << frame.status();
    EXPECT_EQ(frame->rgb.type(), CV_8UC3);
    EXPECT_EQ(frame->rgb.cols, kSizePx);
    EXPECT_TRUE(frame->depth.empty());
    EXPECT_DOUBLE_EQ(frame->camera.intrinsics.fx_px, camera_.intrinsics.fx_px);
    EXPECT_TRUE(frame->camera.X_BC.isApprox(camera_.X_BC));
    EXPECT_EQ(frame->zones.size(), 2u);
    EXPECT_THAT(frame->image_id, StartsWith("desk-arm/frame-"));
    ids.insert(frame->image_id);
  }
  EXPECT_EQ(ids.size(), 3u);
  CancelToken cancelled;
  cancelled.Cancel();
  EXPECT_THAT(stages->camera->Capture(absl::Now() + absl::Seconds(5), cancelled).status(),
              StatusIs(absl::StatusCode::kCancelled, HasSubstr("capture")));

  // A camera source that does not open stops the robot, naming it.
  RobotConfig broken = robots->front();
  broken.camera.location = (dir_ / "nope").string();
  EXPECT_THAT(RealRobotStages(broken, channels, unused).status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("robot desk-arm: camera: images:")));
}

// A frame at another size than the calibration's (the driver chose another mode).
TEST_F(RobotFileTest, AFrameOfAnotherSizeIsRefused) {
  absl::StatusOr<std::vector<RobotConfig>> robots = Parse();
  ASSERT_TRUE(robots.ok());
  cv::Mat small(100, 100, CV_8UC3, cv::Scalar(10, 20, 30));
  fs::remove(dir_ / "frames" / "0001.png");
  ASSERT_TRUE(cv::imwrite((dir_ / "frames" / "0002.png").string(), small));
  const auto unused = grpc::CreateChannel("127.0.0.1:1", grpc::InsecureChannelCredentials());
  absl::StatusOr<RobotStages> stages =
      RealRobotStages(robots->front(), {unused, unused, unused, unused, unused}, unused);
  ASSERT_TRUE(stages.ok());
  EXPECT_THAT(stages->camera->Capture(absl::Now() + absl::Seconds(5), CancelToken()).status(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("calibration is 320x320")));
}

// The real robot's frame has no depth: perception's RGB-only pathway (the table colour model,
// pixel rays cut with the table plane through X_BC) must find every object on it.
TEST_F(RobotFileTest, RgbOnlyFramesGoThroughPerceptionsRgbOnlyPathway) {
  absl::StatusOr<std::vector<RobotConfig>> robots = Parse();
  ASSERT_TRUE(robots.ok());
  const auto unused = grpc::CreateChannel("127.0.0.1:1", grpc::InsecureChannelCredentials());
  absl::StatusOr<RobotStages> stages =
      RealRobotStages(robots->front(), {unused, unused, unused, unused, unused}, unused);
  ASSERT_TRUE(stages.ok());
  absl::StatusOr<Frame> frame =
      stages->camera->Capture(absl::Now() + absl::Seconds(5), CancelToken());
  ASSERT_TRUE(frame.ok()) << frame.status();
  const perception::Perceiver perceiver;
  absl::StatusOr<perception::PerceptionResult> result =
      perceiver.Perceive(frame->rgb, frame->depth, frame->camera, "");
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->scene.objects.size(), scene_.objects.size());
  // Against the RGB-D pathway on the same frame with its depth: the RGB-only centroids (pixel
  // rays cut with the table plane) sit off by about the objects' heights times the view's
  // obliquity (perception's README: tall tops are projected onto the table).
  const perception::synthetic::SyntheticFrame rgbd = perception::synthetic::Render(scene_);
  absl::StatusOr<perception::PerceptionResult> with_depth =
      perceiver.Perceive(rgbd.rgb, rgbd.depth, camera_, "");
  ASSERT_TRUE(with_depth.ok()) << with_depth.status();
  ASSERT_EQ(with_depth->scene.objects.size(), scene_.objects.size());
  int close = 0;
  for (const ObjectInstance& o : result->scene.objects) {
    double nearest_m = 1e9;
    for (const ObjectInstance& d : with_depth->scene.objects) {
      nearest_m = std::min(nearest_m, (o.p_BCentroid.head<2>() - d.p_BCentroid.head<2>()).norm());
    }
    std::printf("RGB-only object %d: %d px, centroid %.1f mm from the RGB-D one\n", o.id,
                static_cast<int>(o.area_px), nearest_m * 1e3);
    if (nearest_m < 0.005) ++close;
  }
  // Measured (seed 15): 1.4, 1.4, 3.8 mm, and 60 mm for one object of which RGB-only keeps
  // 1427 of 2876 px (a part whose colour joins the table model: a perception limit,
  // docs/REAL_ROBOT.md).
  EXPECT_GE(close, 3);
}

// The example under deploy/robots/ parses (opening its camera is for the real desk).
TEST(ExampleRobotFileTest, DeskArmParses) {
  const char* source_dir = std::getenv("CLASP_SOURCE_DIR");
  ASSERT_NE(source_dir, nullptr) << "run through ctest (CLASP_SOURCE_DIR)";
  absl::StatusOr<std::vector<RobotConfig>> robots =
      LoadRobotsFile(std::string(source_dir) + "/deploy/robots/desk-arm.json");
  ASSERT_TRUE(robots.ok()) << robots.status();
  ASSERT_EQ(robots->size(), 1u);
  const RobotConfig& r = robots->front();
  EXPECT_EQ(r.name, "desk-arm");
  EXPECT_EQ(r.camera.kind, camera::CameraSourceSpec::Kind::kV4l2);
  EXPECT_EQ(r.camera.location, "/dev/video0");
  EXPECT_EQ(r.calibration.intrinsics.width_px, 640);
  ASSERT_EQ(r.zones.size(), 3u);
  EXPECT_EQ(r.cell.table.table_max, Eigen::Vector2d(0.60, 0.45));
  // The nominal camera looks straight down from 0.9 m.
  EXPECT_NEAR(r.calibration.X_BC->translation().z(), 0.9, 1e-9);
  EXPECT_NEAR((r.calibration.X_BC->linear() * Eigen::Vector3d::UnitZ()).z(), -1.0, 1e-6);
}

}  // namespace
}  // namespace clasp::coordinator
