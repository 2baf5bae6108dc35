// Held-out evaluation of the default geometric perception pathway on cluttered scenes that the
// simulator generates and renders (its own layout generator and renderer), under both sensing
// profiles (ideal and realistic, docs/SENSING.md). Perception sees RGB,
// depth and the calibration only; the simulator's instance-id image and object classes are
// used here for scoring and nothing else.
//
// Protocol: scenes with seeds 1..kScenes that the generator can lay out (a seed without a
// collision-free layout is skipped and the next one taken) with 6..10 objects each; the
// classifier's training scenes (tools/train_perception_sim.cc, the data engine's samples) have
// 64-bit hashed seeds and the trainer skips any below 1000. Each scene is
// rendered at 512x512 and 128x128 by the default camera. A ground-truth object counts if at least
// kMinVisiblePx512 of its pixels are visible at 512x512 (a sixteenth of that at 128x128). It is
// found when a perceived instance overlaps it with mask IoU >= 0.5 (at most one instance can); mean
// IoU is over found objects; class accuracy is the share of found objects whose best class is the
// true class.

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "gtest/gtest.h"
#include "opencv2/core.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/perception/perceiver.h"
#include "services/simulator/world.h"
#include "services/simulator/world_render.h"

#ifndef CLASP_PERCEPTION_MODEL
#error "CLASP_PERCEPTION_MODEL (path of the committed classifier model) must be defined"
#endif

namespace clasp::perception {
namespace {

constexpr int kScenes = 200;
constexpr std::uint64_t kFirstSeed = 1;
constexpr std::uint64_t kTrainingFirstSeed = 1000;  // the trainer skips scene seeds below this
constexpr int kMinVisiblePx512 = 40;
constexpr double kMinIouFound = 0.5;

struct ClassTally {
  int objects = 0;
  int found = 0;
  int correct = 0;
  double iou_sum = 0.0;
  double worst_iou = 1.0;
};

struct Tally {
  int objects = 0;
  int found = 0;
  int correct = 0;
  int tight = 0;  // IoU >= 0.85
  // Perceived instances matching no object, by what is mostly under them: a fragment of an
  // object, the arm, or the table / a zone marking.
  int spurious_fragment = 0, spurious_arm = 0, spurious_table = 0;
  int spurious() const { return spurious_fragment + spurious_arm + spurious_table; }
  double iou_sum = 0.0;
  // Over found objects: true pixels the matched mask misses, and mask pixels off the object
  // (a mask grown into the table or a neighbour), against the objects' true pixels.
  double gt_px = 0, missed_px = 0, extra_px = 0;
  double seconds = 0.0;
  int frames = 0;
  std::map<ObjectClass, ClassTally> by_class;
  std::map<std::string, int> confusions;  // "true->perceived"

  double recall() const { return objects ? 1.0 * found / objects : 0.0; }
  double mean_iou() const { return found ? iou_sum / found : 0.0; }
  double accuracy() const { return found ? 1.0 * correct / found : 0.0; }
};

// Scores one perceived frame against the instance-id image.
void Score(const cv::Mat& instance_ids, const std::vector<ObjectClass>& classes,
           const PerceptionResult& result, int min_visible_px, Tally* tally) {
  std::vector<bool> used(result.scene.objects.size(), false);
  for (size_t k = 0; k < classes.size(); ++k) {
    const cv::Mat gt = instance_ids == static_cast<int>(k) + 1;
    const double gt_area = cv::countNonZero(gt);
    if (gt_area < min_visible_px) continue;
    ++tally->objects;
    ClassTally& ct = tally->by_class[classes[k]];
    ++ct.objects;
    double best = 0.0;
    int best_index = -1;
    for (size_t i = 0; i < result.scene.objects.size(); ++i) {
      const ObjectInstance& o = result.scene.objects[i];
      const double inter = cv::countNonZero(gt & o.mask);
      if (inter == 0) continue;
      const double iou = inter / (gt_area + cv::countNonZero(o.mask) - inter);
      if (iou > best) {
        best = iou;
        best_index = static_cast<int>(i);
      }
    }
    ct.worst_iou = std::min(ct.worst_iou, best);
    if (best < kMinIouFound) continue;
    used[best_index] = true;
    const ObjectInstance& match = result.scene.objects[best_index];
    const double inter = cv::countNonZero(gt & match.mask);
    tally->gt_px += gt_area;
    tally->missed_px += gt_area - inter;
    tally->extra_px += cv::countNonZero(match.mask) - inter;
    ++tally->found;
    ++ct.found;
    tally->iou_sum += best;
    ct.iou_sum += best;
    tally->tight += best >= 0.85;
    if (match.best_class == classes[k]) {
      ++tally->correct;
      ++ct.correct;
    } else {
      ++tally->confusions[std::string(ObjectClassName(classes[k])) + "->" +
                          ObjectClassName(match.best_class)];
    }
  }
  for (size_t i = 0; i < used.size(); ++i) {
    if (used[i]) continue;
    std::map<int, int> under;
    const cv::Mat& mask = result.scene.objects[i].mask;
    for (int v = 0; v < mask.rows; ++v) {
      const std::uint8_t* m = mask.ptr<std::uint8_t>(v);
      const int* id = instance_ids.ptr<int>(v);
      for (int u = 0; u < mask.cols; ++u) {
        if (m[u]) ++under[id[u]];
      }
    }
    int top = 0, top_count = -1;
    for (const auto& [id, count] : under) {
      if (count > top_count) std::tie(top, top_count) = std::tie(id, count);
    }
    if (top >= 1 && top < sim::kInstanceArmBase) {
      ++tally->spurious_fragment;
    } else if (top >= sim::kInstanceArmBase && top < sim::kInstanceTable) {
      ++tally->spurious_arm;
    } else {
      ++tally->spurious_table;
    }
  }
}

void Print(const char* name, const Tally& t) {
  std::printf(
      "[%s] %d frames, %d objects: recall %.3f, mean mask IoU %.3f (IoU>=0.85: %.3f), class "
      "accuracy %.3f, spurious instances %d (object fragments %d, arm %d, table/zones %d), "
      "%.2f ms CPU/frame\n",
      name, t.frames, t.objects, t.recall(), t.mean_iou(),
      t.objects ? 1.0 * t.tight / t.objects : 0, t.accuracy(), t.spurious(), t.spurious_fragment,
      t.spurious_arm, t.spurious_table, t.frames ? 1e3 * t.seconds / t.frames : 0.0);
  std::printf("[%s] found objects' masks: %.3f of the true pixels missed, %.3f extra\n", name,
              t.gt_px ? t.missed_px / t.gt_px : 0.0, t.gt_px ? t.extra_px / t.gt_px : 0.0);
  std::printf("[%s] per class: recall / mean IoU / worst IoU / accuracy\n", name);
  for (const auto& [c, ct] : t.by_class) {
    std::printf("[%s]   %-14s n=%3d  %.3f / %.3f / %.3f / %.3f\n", name, ObjectClassName(c),
                ct.objects, ct.objects ? 1.0 * ct.found / ct.objects : 0.0,
                ct.found ? ct.iou_sum / ct.found : 0.0, ct.worst_iou,
                ct.found ? 1.0 * ct.correct / ct.found : 0.0);
  }
  std::printf("[%s] confusions:", name);
  for (const auto& [k, n] : t.confusions) std::printf(" %s %d", k.c_str(), n);
  std::printf("\n");
}

struct Evaluation {
  sim::SensingProfile profile = sim::SensingProfile::kIdeal;
  int scenes = 0;
  Tally rgbd_512, rgbd_128, rgb_512, rgb_128;
  double total_seconds = 0.0;
};

double Since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// CPU seconds of this thread (the machine is shared: wall time overstates the cost).
double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

// Runs the whole evaluation of one sensing profile (the tests below assert on its figures).
Evaluation* Evaluate(sim::SensingProfile profile) {
  {
    auto* e = new Evaluation;
    e->profile = profile;
    const std::string name(sim::SensingProfileName(profile));
    cv::setNumThreads(1);  // one core, as in bench/perception
    const auto start = std::chrono::steady_clock::now();
    absl::StatusOr<Perceiver> perceiver = Perceiver::FromModelFile(CLASP_PERCEPTION_MODEL);
    if (!perceiver.ok()) {
      ADD_FAILURE() << perceiver.status();
      return e;
    }
    absl::StatusOr<CameraModel> cam512 = sim::DefaultCamera(512, 512, 0.0);
    absl::StatusOr<CameraModel> cam128 = sim::DefaultCamera(128, 128, 0.0);
    if (!cam512.ok() || !cam128.ok()) {
      ADD_FAILURE() << "DefaultCamera failed";
      return e;
    }
    sim::World world;
    std::uint64_t seed = kFirstSeed;
    while (e->scenes < kScenes) {
      if (seed >= kTrainingFirstSeed) {
        ADD_FAILURE() << "ran into the training seeds";
        return e;
      }
      sim::ResetRequest reset;
      reset.seed = seed;
      reset.num_objects = 6 + static_cast<int>(seed % 5);  // cluttered: 6..10 objects
      reset.sensing = profile;  // sensing seed derived from the scene seed
      ++seed;
      absl::StatusOr<std::vector<sim::ObjectState>> objects = world.Reset(reset);
      if (absl::IsResourceExhausted(objects.status())) continue;
      if (!objects.ok()) {
        ADD_FAILURE() << objects.status();
        return e;
      }
      ++e->scenes;
      std::vector<ObjectClass> classes;
      for (const sim::ObjectState& o : *objects) classes.push_back(o.object_class);
      for (const CameraModel* camera : {&*cam512, &*cam128}) {
        // The frame as the sensor delivers it, and the camera as calibration reports it.
        absl::StatusOr<sim::SensedFrame> sensed = sim::RenderSensed(world, *camera);
        if (!sensed.ok()) {
          ADD_FAILURE() << sensed.status();
          return e;
        }
        const render::RenderedFrame* frame = &sensed->frame;
        const bool big = camera->intrinsics.width_px == 512;
        const int min_px = big ? kMinVisiblePx512 : kMinVisiblePx512 / 16;
        for (const bool with_depth : {true, false}) {
          Tally* tally = big ? (with_depth ? &e->rgbd_512 : &e->rgb_512)
                             : (with_depth ? &e->rgbd_128 : &e->rgb_128);
          const double t0 = ThreadCpuSeconds();
          absl::StatusOr<PerceptionResult> result = perceiver->Perceive(
              frame->rgb, with_depth ? frame->depth : cv::Mat(), sensed->reported_camera, "");
          tally->seconds += ThreadCpuSeconds() - t0;
          ++tally->frames;
          if (!result.ok()) {
            ADD_FAILURE() << "seed " << seed - 1 << ": " << result.status();
            return e;
          }
          Score(frame->instance, classes, *result, min_px, tally);
          // CLASP_SIM_EVAL_DUMP=DIR: the first scenes' images and perceived labels, for a look.
          if (const char* dir = std::getenv("CLASP_SIM_EVAL_DUMP"); dir && e->scenes <= 3) {
            const std::string stem =
                std::string(dir) + "/" + name + "_scene" + std::to_string(e->scenes) + "_" +
                std::to_string(camera->intrinsics.width_px) + (with_depth ? "_rgbd" : "_rgb");
            cv::Mat bgr, labels = cv::Mat::zeros(frame->rgb.size(), CV_8UC3);
            cv::cvtColor(frame->rgb, bgr, cv::COLOR_RGB2BGR);
            for (const ObjectInstance& o : result->scene.objects) {
              labels.setTo(
                  cv::Scalar(40 * (o.id % 6) + 50, 70 * (o.id % 3) + 60, 30 * (o.id % 7) + 40),
                  o.mask);
            }
            cv::imwrite(stem + ".png", bgr);
            cv::imwrite(stem + "_labels.png", labels);
          }
        }
      }
    }
    e->total_seconds = Since(start);
    std::printf("[%s] %d scenes (seeds %llu..%llu), %.1f s wall in all\n", name.c_str(), e->scenes,
                static_cast<unsigned long long>(kFirstSeed),
                static_cast<unsigned long long>(seed - 1), e->total_seconds);
    Print((name + " rgbd 512").c_str(), e->rgbd_512);
    Print((name + " rgbd 128").c_str(), e->rgbd_128);
    Print((name + " rgb-only 512").c_str(), e->rgb_512);
    Print((name + " rgb-only 128").c_str(), e->rgb_128);
    std::fflush(stdout);
    return e;
  }
}

const Evaluation& RunEvaluation() {
  static const Evaluation* evaluation = Evaluate(sim::SensingProfile::kIdeal);
  return *evaluation;
}

const Evaluation& RunRealisticEvaluation() {
  static const Evaluation* evaluation = Evaluate(sim::SensingProfile::kRealistic);
  return *evaluation;
}

TEST(SimEvalTest, RgbdAt512MeetsMaskRecallAndClassBars) {
  const Evaluation& e = RunEvaluation();
  ASSERT_EQ(e.scenes, kScenes);
  const Tally& t = e.rgbd_512;
  // Bars just below the figures measured on these seeded scenes (2026-12-18: 1600 objects,
  // mean IoU 0.991, recall 1.000, accuracy 1.000), so that a regression fails.
  EXPECT_GE(t.objects, 1590);
  EXPECT_GE(t.mean_iou(), 0.985);
  EXPECT_GE(t.recall(), 0.995);
  EXPECT_GE(t.accuracy(), 0.995);
}

TEST(SimEvalTest, RgbdAt128MeetsClassBar) {
  const Evaluation& e = RunEvaluation();
  ASSERT_EQ(e.scenes, kScenes);
  // Measured: accuracy 0.999, recall 0.999, mean IoU 0.955.
  EXPECT_GE(e.rgbd_128.accuracy(), 0.995);
  EXPECT_GE(e.rgbd_128.recall(), 0.995);
  EXPECT_GE(e.rgbd_128.mean_iou(), 0.95);
}

// RGB only (no depth: the table is removed by its appearance, tops are projected onto the
// table plane). The floors sit just below the figures measured on these seeded scenes
// (2026-12-18; 512: recall 0.999, mean IoU 0.957, accuracy 1.000; 128: 0.999, 0.914, 0.999).
TEST(SimEvalTest, RgbOnlyReachesItsStatedFloor) {
  const Evaluation& e = RunEvaluation();
  ASSERT_EQ(e.scenes, kScenes);
  EXPECT_GE(e.rgb_512.recall(), 0.995);
  EXPECT_GE(e.rgb_512.mean_iou(), 0.95);
  EXPECT_GE(e.rgb_512.accuracy(), 0.995);
  EXPECT_GE(e.rgb_128.recall(), 0.995);
  EXPECT_GE(e.rgb_128.mean_iou(), 0.905);
  EXPECT_GE(e.rgb_128.accuracy(), 0.995);
}

// No perceived instance may be the arm or the table / a zone marking (object fragments are
// counted and printed; at 512x512 with depth there should be almost none).
TEST(SimEvalTest, ArmAndZoneMarkingsAreIgnored) {
  const Evaluation& e = RunEvaluation();
  ASSERT_EQ(e.scenes, kScenes);
  for (const Tally* t : {&e.rgbd_512, &e.rgbd_128, &e.rgb_512, &e.rgb_128}) {
    EXPECT_EQ(t->spurious_arm, 0);
    EXPECT_EQ(t->spurious_table, 0);
  }
  EXPECT_LE(e.rgbd_512.spurious_fragment, e.scenes / 20);
}

// Under the realistic sensing profile (services/simulator/sensing.h, docs/SENSING.md): depth
// noise, quantisation and holes, colour noise, exposure and white-balance jitter, per-instance
// colours, and a calibration error in the camera handed to perception; the same held-out
// scenes. Floors just below the figures measured 2026-12-24 with the committed model (trained
// on both profiles) and the foreground's depth-noise handling (SegmentationOptions
// denoise_height: residual plane removed, holes filled or left unknown, a 3 x 3 median at
// 512, thresholds from the measured noise): rgbd 512 recall 1.000, mean IoU 0.953, accuracy
// 1.000, 2 spurious instances (2 on the table); rgbd 128 0.996 / 0.946 / 0.996, 204 spurious
// (all object fragments, none on the arm or the table); rgb-only 512 0.963 / 0.953 / 0.984;
// rgb-only 128 0.946 / 0.914 / 0.925. Before the noise handling: rgbd 512 0.903 / 0.887 /
// 0.997 with 529 spurious (434 on the table), the spatula found half the time; rgbd 128
// 0.935 / 0.839 / 0.983 with 721 (338 on the table, 8 on the arm).
TEST(SimEvalTest, RealisticSensingMeetsItsFloors) {
  const Evaluation& e = RunRealisticEvaluation();
  ASSERT_EQ(e.scenes, kScenes);
  EXPECT_GE(e.rgbd_512.objects, 1590);
  EXPECT_GE(e.rgbd_512.recall(), 0.995);
  EXPECT_GE(e.rgbd_512.mean_iou(), 0.948);
  EXPECT_GE(e.rgbd_512.accuracy(), 0.995);
  EXPECT_GE(e.rgbd_128.recall(), 0.99);
  EXPECT_GE(e.rgbd_128.mean_iou(), 0.935);
  EXPECT_GE(e.rgbd_128.accuracy(), 0.99);
  EXPECT_GE(e.rgb_512.recall(), 0.955);
  EXPECT_GE(e.rgb_512.mean_iou(), 0.945);
  EXPECT_GE(e.rgb_512.accuracy(), 0.98);
  EXPECT_GE(e.rgb_128.recall(), 0.94);
  EXPECT_GE(e.rgb_128.mean_iou(), 0.905);
  EXPECT_GE(e.rgb_128.accuracy(), 0.915);
  EXPECT_LE(e.rgbd_512.spurious(), 12);
  EXPECT_LE(e.rgbd_512.spurious_table, 8);
  EXPECT_EQ(e.rgbd_512.spurious_arm, 0);
  EXPECT_LE(e.rgbd_128.spurious(), 230);
  EXPECT_LE(e.rgbd_128.spurious_table, 4);
  EXPECT_LE(e.rgbd_128.spurious_arm, 2);
  EXPECT_EQ(e.rgb_512.spurious_arm, 0);
  EXPECT_EQ(e.rgb_128.spurious_arm, 0);
}

// Colour alone no longer names the class under `realistic`; the retrained classifier (shape,
// depth and colour) keeps the ideal profile's accuracy (measured 2026-12-24: rgbd 512 1.000,
// rgbd 128 1.000, rgb-only 512 0.999, rgb-only 128 0.997) and most of it under `realistic`.
TEST(SimEvalTest, ClassifierHoldsUpUnderRealisticSensing) {
  const Evaluation& ideal = RunEvaluation();
  const Evaluation& realistic = RunRealisticEvaluation();
  EXPECT_GE(realistic.rgbd_512.accuracy(), ideal.rgbd_512.accuracy() - 0.01);
  EXPECT_GE(realistic.rgb_512.accuracy(), ideal.rgb_512.accuracy() - 0.02);
}

}  // namespace
}  // namespace clasp::perception
