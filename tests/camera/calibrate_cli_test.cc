// clasp-calibrate as a user runs it: rendered board views and a table view written as PNG
// files, the binary run on them, the calibration file it writes read back and checked
// against the known camera (issue 15's bar: 2 mm, 0.2 degrees); a bad flag exits 1 naming it.

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/camera/calibration_file.h"
#include "tests/camera/board_render.h"
#include "tests/camera/calibration_scenario.h"

namespace clasp::calibrate {
namespace {

namespace fs = std::filesystem;

struct CliRun {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

CliRun RunCalibrate(const std::string& args) {
  const char* bin_dir = std::getenv("CLASP_BIN_DIR");
  const std::string bin = std::string(bin_dir != nullptr ? bin_dir : "bin") + "/clasp-calibrate";
  CliRun run;
  FILE* pipe = popen((bin + " " + args + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return run;
  char buf[512];
  while (fgets(buf, sizeof buf, pipe) != nullptr) run.output += buf;
  const int status = pclose(pipe);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

void WriteRgb(const fs::path& path, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  ASSERT_TRUE(cv::imwrite(path.string(), bgr));
}

TEST(CalibrateCliTest, WritesACalibrationThatRecoversTheRenderedCamera) {
  const fs::path dir =
      fs::temp_directory_path() / ("clasp_calibrate_cli_" + std::to_string(getpid()));
  fs::create_directories(dir / "views");
  cv::theRNG().state = 21;
  int n = 0;
  for (const Eigen::Isometry3d& X_CT : testing::HeldPoses()) {
    char name[32];
    std::snprintf(name, sizeof name, "view%02d.png", n++);
    WriteRgb(dir / "views" / name,
             testing::RenderBoard(testing::Board(), testing::TrueIntrinsics(), X_CT));
  }
  const double yaw = 0.35;
  const Eigen::Isometry3d X_BT = BoardOnTable(Eigen::Vector3d(0.20, 0.10, 0.0), yaw);
  WriteRgb(dir / "table.png", testing::RenderBoard(testing::Board(), testing::TrueIntrinsics(),
                                                   testing::TrueCameraInBase().inverse() * X_BT));
  const std::string out = (dir / "calib.json").string();

  const CliRun run = RunCalibrate(
      "--intrinsics=" + (dir / "views").string() + " --table=" + (dir / "table.png").string() +
      " --board_origin_m=0.20,0.10,0 --board_yaw_rad=0.35 --out=" + out);
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("intrinsics: 12 views, reprojection RMS"), std::string::npos)
      << run.output;
  EXPECT_NE(run.output.find("table view reprojection RMS"), std::string::npos) << run.output;
  absl::StatusOr<camera::CameraCalibration> c = camera::ReadCalibrationFile(out);
  ASSERT_TRUE(c.ok()) << c.status();
  ASSERT_TRUE(c->X_BC.has_value());
  const Eigen::Isometry3d truth = testing::TrueCameraInBase();
  EXPECT_LT((c->X_BC->translation() - truth.translation()).norm(), 0.002);
  EXPECT_LT(testing::AngleDeg(c->X_BC->linear(), truth.linear()), 0.2);
  EXPECT_GT(c->intrinsics_rms_px, 0.0);
  EXPECT_LT(c->intrinsics_rms_px, 0.08);
  EXPECT_EQ(c->views, 12);

  // Bad input: one line naming the flag, exit 1.
  CliRun bad = RunCalibrate("--board=8x6 --intrinsics=x --out=" + out);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_EQ(bad.output.rfind("error: --board/--square_m: ", 0), 0u) << bad.output;
  bad = RunCalibrate("--intrinsics=" + (dir / "views").string() + " --table=" +
                     (dir / "table.png").string() + " --board_origin_m=0.2,x,0 --out=" + out);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("error: --board_origin_m: 'x' is not a number"), std::string::npos)
      << bad.output;
  bad = RunCalibrate("--intrinsics=" + (dir / "nope").string() + " --out=" + out);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("error: --intrinsics: images:"), std::string::npos) << bad.output;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace clasp::calibrate
