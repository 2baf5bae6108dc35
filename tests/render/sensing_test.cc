// The simulator's sensing conditions (services/simulator/sensing.h, docs/SENSING.md): the
// ideal profile changes nothing, the realistic one gives depth noise of the documented size
// growing with z^2, millimetre steps and holes, colour jitter and per-instance colours, a
// small calibration error and varied friction and mass; all seeded and reproducible.

#include <chrono>
#include <cmath>
#include <cstring>
#include <set>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/simulator/render/sensor_model.h"
#include "services/simulator/sensing.h"
#include "services/simulator/world.h"
#include "services/simulator/world_render.h"
#include "tests/status_matchers.h"

namespace clasp::sim {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

bool SameImage(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

ResetRequest Scene(std::uint64_t seed, SensingProfile profile, std::uint64_t sensing_seed = 0) {
  ResetRequest r;
  r.seed = seed;
  r.num_objects = 6;
  r.sensing = profile;
  r.sensing_seed = sensing_seed;
  return r;
}

TEST(SensingTest, IdealProfileIsTheRenderAsBefore) {
  World world;
  ASSERT_TRUE(world.Reset(Scene(3, SensingProfile::kIdeal)).ok());
  const CameraModel camera = DefaultCamera(256, 256).value();
  const render::RenderedFrame plain = RenderWorld(world, camera).value();
  const SensedFrame sensed = RenderSensed(world, camera).value();
  EXPECT_TRUE(SameImage(plain.rgb, sensed.frame.rgb));
  EXPECT_TRUE(SameImage(plain.depth, sensed.frame.depth));
  EXPECT_TRUE(SameImage(plain.instance, sensed.frame.instance));
  EXPECT_TRUE(sensed.reported_camera.X_BC.isApprox(camera.X_BC, 0.0));
  for (const ObjectVariation& v : world.sensing().objects) {
    EXPECT_EQ(v.friction, 0.5);
    EXPECT_EQ(v.mass_scale, 1.0);
    EXPECT_TRUE(v.part_rgb.empty());
  }
  // The same scene reset without naming a profile is the same world.
  World other;
  ResetRequest unnamed = Scene(3, SensingProfile::kIdeal);
  ASSERT_TRUE(other.Reset(unnamed).ok());
  EXPECT_TRUE(SameImage(plain.rgb, RenderWorld(other, camera).value().rgb));
}

TEST(SensingTest, RealisticDepthNoiseQuantisationAndHoles) {
  World world;
  ASSERT_TRUE(world.Reset(Scene(5, SensingProfile::kRealistic)).ok());
  const CameraModel camera = DefaultCamera(512, 512).value();
  const render::RenderedFrame ideal = RenderWorld(world, camera).value();
  const SensedFrame sensed = RenderSensed(world, camera).value();
  EXPECT_TRUE(SameImage(ideal.instance, sensed.frame.instance));  // ground truth stays exact
  // Noise on the table (instance 200) at about 0.9 m: sigma = 1.8 mm * z^2 ~ 1.46 mm, plus
  // the millimetre step's 0.29 mm.
  double sum = 0, sq = 0, z_sum = 0;
  int n = 0, holes = 0, valid = 0, off_grid = 0;
  for (int v = 0; v < 512; ++v) {
    for (int u = 0; u < 512; ++u) {
      const float z0 = ideal.depth.at<float>(v, u), z = sensed.frame.depth.at<float>(v, u);
      if (std::isnan(z0)) continue;
      ++valid;
      if (std::isnan(z)) {
        ++holes;
        continue;
      }
      const double mm = z * 1000.0;
      if (std::abs(mm - std::round(mm)) > 1e-3) ++off_grid;
      if (ideal.instance.at<int>(v, u) != kInstanceTable) continue;
      sum += z - z0;
      sq += (z - z0) * (z - z0);
      z_sum += z0;
      ++n;
    }
  }
  ASSERT_GT(n, 10000);
  const double sigma = std::sqrt(sq / n - (sum / n) * (sum / n));
  const double z_mean = z_sum / n;
  std::printf("table: mean z %.3f m, depth sigma %.2f mm; holes %.2f %% of %d pixels\n", z_mean,
              1e3 * sigma, 100.0 * holes / valid, valid);
  EXPECT_NEAR(z_mean, 0.9, 0.05);
  EXPECT_GT(sigma, 0.0010);
  EXPECT_LT(sigma, 0.0020);
  EXPECT_EQ(off_grid, 0);
  EXPECT_GT(holes, 0);
  EXPECT_LT(holes, valid / 10);
}

// What the camera conditions cost on a 512 x 512 frame (printed; the ideal profile costs
// nothing: ApplySensing returns at once).
TEST(SensingTest, FrameConditionsCost) {
  World world;
  ASSERT_TRUE(world.Reset(Scene(5, SensingProfile::kRealistic)).ok());
  const CameraModel camera = DefaultCamera(512, 512).value();
  render::RenderedFrame frame = RenderWorld(world, camera).value();
  const render::RenderedFrame clean{frame.rgb.clone(), frame.depth.clone(), frame.instance};
  constexpr int kFrames = 20;
  double seconds = 0;
  for (int i = 0; i < kFrames; ++i) {
    clean.rgb.copyTo(frame.rgb);
    clean.depth.copyTo(frame.depth);
    const auto t0 = std::chrono::steady_clock::now();
    ASSERT_TRUE(world.ApplySensing(camera, frame).ok());
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  std::printf("camera conditions: %.2f ms per 512x512 frame (wall)\n", 1e3 * seconds / kFrames);
}

TEST(SensingTest, DepthNoiseGrowsWithTheSquareOfDistance) {
  // A flat frame at 0.5 m and at 1.0 m: sigma ratio ~ 4.
  render::DepthSensorModel d;
  d.noise_at_1m_m = 0.0018;
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(200, 200, 1.0);
  std::vector<double> sigmas;
  for (const float z : {0.5f, 1.0f}) {
    render::RenderedFrame f;
    f.rgb = cv::Mat(200, 200, CV_8UC3, cv::Scalar(100, 100, 100));
    f.depth = cv::Mat(200, 200, CV_32FC1, cv::Scalar(z));
    ASSERT_TRUE(render::ApplySensorModel(d, {}, camera, 9, f).ok());
    cv::Scalar mean, stddev;
    cv::meanStdDev(f.depth, mean, stddev);
    sigmas.push_back(stddev[0]);
  }
  EXPECT_NEAR(sigmas[0], 0.0018 * 0.25, 0.0001);
  EXPECT_NEAR(sigmas[1], 0.0018, 0.0001);
}

TEST(SensingTest, RealisticColoursVaryPerInstanceAndFrame) {
  // Over seeds, cuboids come in several colours (colour alone no longer names the class).
  std::set<std::vector<int>> cuboid_colours;
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    const EpisodeSensing s = DrawEpisodeSensing(SensingProfile::kRealistic, seed,
                                                {ObjectClass::kCuboid, ObjectClass::kPear}, 0.5);
    ASSERT_EQ(s.objects.size(), 2u);
    const cv::Vec3b c = s.objects[0].part_rgb.at(0);
    // Quantised to 40 levels to count palette colours, not jitter.
    cuboid_colours.insert({c[0] / 40, c[1] / 40, c[2] / 40});
  }
  EXPECT_GE(cuboid_colours.size(), 4u);
  // Two frames of one episode differ (noise, exposure); the same seed reproduces them.
  World a, b;
  ASSERT_TRUE(a.Reset(Scene(8, SensingProfile::kRealistic)).ok());
  ASSERT_TRUE(b.Reset(Scene(8, SensingProfile::kRealistic)).ok());
  const CameraModel camera = DefaultCamera(128, 128).value();
  const SensedFrame a1 = RenderSensed(a, camera).value(), a2 = RenderSensed(a, camera).value();
  const SensedFrame b1 = RenderSensed(b, camera).value();
  EXPECT_FALSE(SameImage(a1.frame.rgb, a2.frame.rgb));
  EXPECT_TRUE(SameImage(a1.frame.rgb, b1.frame.rgb));
  EXPECT_TRUE(SameImage(a1.frame.depth, b1.frame.depth));
  // Another sensing seed, another draw.
  World c;
  ASSERT_TRUE(c.Reset(Scene(8, SensingProfile::kRealistic, 12345)).ok());
  EXPECT_FALSE(SameImage(a1.frame.rgb, RenderSensed(c, camera).value().frame.rgb));
}

TEST(SensingTest, RealisticCalibrationErrorFrictionAndMass) {
  double max_t = 0, max_r = 0;
  for (std::uint64_t seed = 1; seed <= 50; ++seed) {
    World world;
    ASSERT_TRUE(world.Reset(Scene(seed, SensingProfile::kRealistic)).ok()) << seed;
    const CameraModel camera = DefaultCamera(128, 128).value();
    const CameraModel reported = world.ReportedCamera(camera);
    const Eigen::Isometry3d E = camera.X_BC.inverse() * reported.X_BC;
    max_t = std::max(max_t, E.translation().norm());
    max_r = std::max(max_r, Eigen::AngleAxisd(E.linear()).angle());
    EXPECT_GT(E.translation().norm(), 0.0);
    for (const ObjectVariation& v : world.sensing().objects) {
      EXPECT_GE(v.friction, 0.4);
      EXPECT_LE(v.friction, 0.6);
      EXPECT_GE(v.mass_scale, 0.8);
      EXPECT_LE(v.mass_scale, 1.2);
    }
  }
  std::printf("calibration error over 50 episodes: up to %.1f mm, %.2f deg\n", 1e3 * max_t,
              max_r * 180 / M_PI);
  EXPECT_LT(max_t, 0.012);
  EXPECT_LT(max_r, 1.5 * M_PI / 180);
  EXPECT_GT(max_t, 0.002);
}

TEST(SensingTest, BadSensorSettingsAreRejectedByName) {
  render::RenderedFrame f;
  f.rgb = cv::Mat(10, 10, CV_8UC3, cv::Scalar(0));
  f.depth = cv::Mat(10, 10, CV_32FC1, cv::Scalar(1.0f));
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(10, 10, 1.0);
  render::DepthSensorModel d;
  d.edge_dropout = 1.5;
  EXPECT_THAT(render::ApplySensorModel(d, {}, camera, 1, f),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth.edge_dropout")));
  render::ColourSensorModel c;
  c.exposure_gain = -1;
  EXPECT_THAT(render::ApplySensorModel({}, c, camera, 1, f),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("colour.exposure_gain")));
  camera.intrinsics = IntrinsicsFromFov(20, 10, 1.0);
  EXPECT_THAT(render::ApplySensorModel({}, {}, camera, 1, f),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame")));
  EXPECT_FALSE(SensingProfileFromName("noisy").has_value());
  EXPECT_EQ(SensingProfileFromName("realistic"), SensingProfile::kRealistic);
}

}  // namespace
}  // namespace clasp::sim
