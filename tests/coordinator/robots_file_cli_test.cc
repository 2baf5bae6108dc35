// clasp-coordinator --robots_file with a bad file: exit code 1 and one line naming the field,
// before the server starts.

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace clasp::coordinator {
namespace {

namespace fs = std::filesystem;

struct CliRun {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

CliRun RunCoordinator(const std::string& robots_file, const fs::path& data_dir) {
  const char* bin_dir = std::getenv("CLASP_BIN_DIR");
  const std::string command =
      std::string(bin_dir != nullptr ? bin_dir : "bin") +
      "/clasp-coordinator --port=0 --sim_robots=0 --data_dir=" + data_dir.string() +
      " --robots_file=" + robots_file + " 2>&1";
  CliRun run;
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) return run;
  char buf[512];
  while (fgets(buf, sizeof buf, pipe) != nullptr) run.output += buf;
  const int status = pclose(pipe);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

TEST(RobotsFileCliTest, ABadRobotsFileExits1WithOneLineNamingTheField) {
  const fs::path dir =
      fs::temp_directory_path() / ("clasp_robots_file_cli_" + std::to_string(getpid()));
  fs::create_directories(dir / "frames");
  std::ofstream(dir / "frames" / "a.png") << "never read";
  std::ofstream(dir / "calib.json")
      << R"({"image_width_px": 64, "image_height_px": 48, "fx_px": 60, "fy_px": 60,
             "cx_px": 32, "cy_px": 24, "X_BC": {"translation_m": [0.3, 0, 0.9],
             "rotation_xyzw": [0.7071068, -0.7071068, 0, 0]}})";
  const std::string robot_head =
      R"({"robots": [{"name": "desk-arm", "controller": "127.0.0.1:1", "calibration_file": "calib.json",
          "zones": [{"name": "toys", "center_m": {"x": 0.3, "y": 0.3}, "size_m": {"x": 0.1, "y": 0.1}}],)";
  const struct {
    std::string camera, message;
  } cases[] = {
      {R"("camera": {"source": "rtsp:cam"}}]})",
       "error: --robots_file: robots[0].camera.source: 'rtsp:cam' is not"},
      {R"("camera": {"source": "images:nope"}}]})",
       "error: --robots_file: robot desk-arm: camera: images:"},
      {R"("camera": {"source": "images:frames"}, "colour": 1}]})",
       "error: --robots_file: robots[0].colour: unknown field"},
  };
  int n = 0;
  for (const auto& c : cases) {
    const fs::path file = dir / ("robots" + std::to_string(n++) + ".json");
    std::ofstream(file) << robot_head << c.camera;
    const CliRun run = RunCoordinator(file.string(), dir / "data");
    EXPECT_EQ(run.exit_code, 1) << run.output;
    EXPECT_THAT(run.output, ::testing::StartsWith(c.message));
    EXPECT_EQ(std::count(run.output.begin(), run.output.end(), '\n'), 1) << run.output;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace clasp::coordinator
