// The digital twin's entry in a robots file (camera source "sim:SESSION"): what it needs,
// what it refuses (naming the field), and the stages it builds (docs/REAL_ROBOT.md).

#include <memory>
#include <string>

#include "gmock/gmock.h"
#include "grpcpp/create_channel.h"
#include "gtest/gtest.h"
#include "services/coordinator/robot_config.h"
#include "tests/status_matchers.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::StartsWith;

constexpr char kZones[] =
    R"([{"name": "blocks", "category": "CATEGORY_BLOCKS", "center_m": {"x": 0.1, "y": 0.3},
        "size_m": {"x": 0.14, "y": 0.14}}])";

std::string Twin(const std::string& camera, const std::string& extra = "") {
  return std::string(R"({"robots": [{"name": "twin", "controller": "127.0.0.1:1", "camera": )") +
         camera + R"(, "zones": )" + kZones + extra + "}]}";
}

TEST(TwinRobotConfig, ASimSourceNamesTheSessionAndNeedsNoCalibrationFile) {
  absl::StatusOr<std::vector<RobotConfig>> robots = ParseRobotsJson(
      Twin(R"({"source": "sim:session-7", "width_px": 512, "height_px": 384})"), "/nowhere");
  ASSERT_TRUE(robots.ok()) << robots.status();
  ASSERT_EQ(robots->size(), 1u);
  EXPECT_EQ((*robots)[0].sim_session, "session-7");
  EXPECT_EQ((*robots)[0].camera.width_px, 512);
  EXPECT_EQ((*robots)[0].camera.height_px, 384);
  EXPECT_TRUE((*robots)[0].calibration_file.empty());
  ASSERT_EQ((*robots)[0].zones.size(), 1u);
}

TEST(TwinRobotConfig, BadTwinEntriesNameTheField) {
  EXPECT_THAT(ParseRobotsJson(Twin(R"({"source": "sim:", "width_px": 64, "height_px": 64})"), ""),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       StartsWith("robots[0].camera.source: sim: needs a simulator session")));
  EXPECT_THAT(ParseRobotsJson(Twin(R"({"source": "sim:s", "width_px": 64})"), ""),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       StartsWith("robots[0].camera: a sim: camera needs width_px and height_px")));
  EXPECT_THAT(ParseRobotsJson(Twin(R"({"source": "sim:s", "width_px": 64, "height_px": 64})",
                                   R"(, "calibration_file": "c.json")"),
                              ""),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       StartsWith("robots[0].calibration_file: not for a sim:")));
  // The zones stay required: they are the robot's configuration, as for a real table.
  const std::string no_zones =
      R"({"robots": [{"name": "twin", "controller": "127.0.0.1:1", "camera": {"source": "sim:s", "width_px": 64, "height_px": 64}}]})";
  EXPECT_THAT(ParseRobotsJson(no_zones, ""),
              StatusIs(absl::StatusCode::kInvalidArgument, StartsWith("robots[0].zones: missing")));
}

TEST(TwinRobotConfig, TheStagesRenderOnTheCoordinatorsSimulator) {
  absl::StatusOr<std::vector<RobotConfig>> robots =
      ParseRobotsJson(Twin(R"({"source": "sim:s", "width_px": 64, "height_px": 64})"), "");
  ASSERT_TRUE(robots.ok()) << robots.status();
  auto channel = grpc::CreateChannel("127.0.0.1:1", grpc::InsecureChannelCredentials());
  ServiceChannels channels{nullptr, channel, channel, channel, channel};
  // No simulator channel: refused, naming the robot and its camera.
  EXPECT_THAT(RealRobotStages((*robots)[0], channels, channel),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("robot twin: camera: sim:s needs the coordinator's --simulator")));
  channels.simulator = channel;
  absl::StatusOr<RobotStages> stages = RealRobotStages((*robots)[0], channels, channel);
  ASSERT_TRUE(stages.ok()) << stages.status();
  EXPECT_TRUE(stages->Validate().ok());
  EXPECT_NE(dynamic_cast<SimCamera*>(stages->camera.get()), nullptr);
  ASSERT_EQ(dynamic_cast<SimCamera*>(stages->camera.get())->zones().size(), 1u);
  EXPECT_EQ(stages->view_clear_after, MotionPhase::kSleep);
  EXPECT_FALSE(stages->prepare);
}

}  // namespace
}  // namespace clasp::coordinator
