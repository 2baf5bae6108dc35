// The foreground's depth-noise handling (SegmentationOptions denoise_height, foreground.cc
// PrepareHeight) on drawn scenes: exact depth is left alone bit for bit; depth with the
// `realistic` profile's faults (sigma 1.5 mm, 1 mm quantisation, holes, a camera pose off by a
// fraction of a degree, docs/SENSING.md) is segmented as with exact depth, where the raw
// thresholds give table fragments and lose objects.

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <tuple>
#include <utility>

#include "gtest/gtest.h"
#include "services/perception/geometric_pathway.h"
#include "services/perception/perceiver.h"
#include "services/perception/synthetic_scene.h"

namespace clasp::perception {
namespace {

struct Score {
  int found = 0;     // objects matched with IoU >= 0.5
  int spurious = 0;  // instances matching no object
  double iou_sum = 0.0;
};

Score ScoreScene(const Scene& scene, const cv::Mat& ids, int num_objects) {
  Score s;
  std::vector<bool> used(scene.objects.size(), false);
  for (int id = 1; id <= num_objects; ++id) {
    const cv::Mat gt = ids == id;
    const double area = cv::countNonZero(gt);
    if (area < 40) continue;
    double best = 0.0;
    int best_i = -1;
    for (size_t i = 0; i < scene.objects.size(); ++i) {
      const double inter = cv::countNonZero(gt & scene.objects[i].mask);
      const double iou = inter / (area + cv::countNonZero(scene.objects[i].mask) - inter);
      if (iou > best) std::tie(best, best_i) = std::tie(iou, i);
    }
    if (best < 0.5) continue;
    used[best_i] = true;
    ++s.found;
    s.iou_sum += best;
  }
  for (bool u : used) s.spurious += !u;
  return s;
}

// The sensor's faults applied to exact depth (metres along the optical axis): Gaussian noise,
// millimetre quantisation, and holes (NaN) on a share of the pixels along depth steps and
// scattered elsewhere (dark and steep surfaces).
cv::Mat RealisticDepth(const cv::Mat& depth, std::uint64_t seed) {
  cv::Mat out = depth.clone();
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> noise(0.0f, 0.0015f);
  std::uniform_real_distribution<float> u01(0.0f, 1.0f);
  for (int v = 0; v < out.rows; ++v) {
    for (int u = 0; u < out.cols; ++u) {
      const float z = depth.at<float>(v, u);
      const bool step = (u + 1 < out.cols && std::abs(depth.at<float>(v, u + 1) - z) > 0.01f) ||
                        (v + 1 < out.rows && std::abs(depth.at<float>(v + 1, u) - z) > 0.01f);
      const float p_hole = step ? 0.5f : 0.02f;
      out.at<float>(v, u) = u01(rng) < p_hole ? std::numeric_limits<float>::quiet_NaN()
                                              : std::round((z + noise(rng)) * 1000.0f) / 1000.0f;
    }
  }
  return out;
}

struct Fixture {
  synthetic::SyntheticScene scene;
  synthetic::SyntheticFrame frame;
};

Fixture MakeScene(std::uint64_t seed) {
  Fixture f;
  f.scene = synthetic::RandomScene(8, seed, synthetic::TopDownCamera(512), true).value();
  f.frame = synthetic::Render(f.scene);
  return f;
}

TEST(DepthNoiseTest, ExactDepthIsLeftAlone) {
  const Fixture f = MakeScene(42);
  PerceiveOptions on, off;
  off.segmentation.denoise_height = false;
  const Perceiver perceiver;
  const auto a = perceiver.Perceive(f.frame.rgb, f.frame.depth, f.scene.camera, "", on);
  const auto b = perceiver.Perceive(f.frame.rgb, f.frame.depth, f.scene.camera, "", off);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(a->scene.objects.size(), b->scene.objects.size());
  for (size_t i = 0; i < a->scene.objects.size(); ++i) {
    EXPECT_EQ(cv::countNonZero(a->scene.objects[i].mask != b->scene.objects[i].mask), 0);
  }
}

TEST(DepthNoiseTest, NoisyDepthWithHolesAndACalibrationErrorSegmentsLikeExactDepth) {
  int objects = 0;
  Score exact, raw, denoised;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const Fixture f = MakeScene(seed);
    const cv::Mat noisy = RealisticDepth(f.frame.depth, seed);
    // The camera as a calibration reports it: 0.2 degrees about x_C and 1.5 mm along z_C off.
    CameraModel reported = f.scene.camera;
    Eigen::Isometry3d error = Eigen::Isometry3d::Identity();
    error.linear() = Eigen::AngleAxisd(0.2 * M_PI / 180, Eigen::Vector3d::UnitX()).matrix();
    error.translation() = Eigen::Vector3d(0, 0, 0.0015);
    reported.X_BC = reported.X_BC * error;
    PerceiveOptions on, off;
    off.segmentation.denoise_height = false;
    const Perceiver perceiver;
    const auto e = perceiver.Perceive(f.frame.rgb, f.frame.depth, f.scene.camera, "", on);
    const auto r = perceiver.Perceive(f.frame.rgb, noisy, reported, "", off);
    const auto d = perceiver.Perceive(f.frame.rgb, noisy, reported, "", on);
    ASSERT_TRUE(e.ok() && r.ok() && d.ok());
    const int n = static_cast<int>(f.scene.objects.size());
    for (int id = 1; id <= n; ++id) objects += cv::countNonZero(f.frame.instance_ids == id) >= 40;
    for (auto [result, score] : {std::pair{&*e, &exact}, {&*r, &raw}, {&*d, &denoised}}) {
      const Score s = ScoreScene(result->scene, f.frame.instance_ids, n);
      score->found += s.found;
      score->spurious += s.spurious;
      score->iou_sum += s.iou_sum;
    }
  }
  auto iou = [](const Score& s) { return s.found ? s.iou_sum / s.found : 0.0; };
  std::printf(
      "%d objects: exact depth found %d, IoU %.3f, spurious %d; raw thresholds on noisy depth "
      "%d, %.3f, %d; denoised %d, %.3f, %d\n",
      objects, exact.found, iou(exact), exact.spurious, raw.found, iou(raw), raw.spurious,
      denoised.found, iou(denoised), denoised.spurious);
  // Measured 2026-12-24: 42 objects; exact depth 42 found, IoU 0.979, 4 spurious; the raw
  // thresholds on the noisy depth 41, 0.935, 5; denoised 42, 0.977, 3.
  EXPECT_EQ(denoised.found, exact.found);
  EXPECT_LE(denoised.spurious, 3);
  EXPECT_GE(iou(denoised), 0.97);
  EXPECT_GT(iou(denoised), iou(raw) + 0.03);
}

}  // namespace
}  // namespace clasp::perception
