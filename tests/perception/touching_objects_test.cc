// Touching objects (issue 11): simulator-rendered scenes where objects lie against each other
// (side by side with a 1 mm gap, and piled in a zone the way a sort leaves them), perceived by
// the default geometric pathway from RGB + depth + calibration with the committed classifier.
// The simulator's instance-id image and classes are used only to score: an object is separate
// when one perceived instance overlaps it with mask IoU >= 0.5, and right when that instance's
// best class is its class.
//
// CLASP_TOUCHING_VERBOSE=1 prints every scene; CLASP_TOUCHING_DUMP=DIR writes the misses'
// images and perceived labels.

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "gtest/gtest.h"
#include "opencv2/core.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/robot/wx250s.h"
#include "services/perception/perceiver.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "services/simulator/world_render.h"

#ifndef CLASP_PERCEPTION_MODEL
#error "CLASP_PERCEPTION_MODEL (path of the committed classifier model) must be defined"
#endif

namespace clasp::perception {
namespace {

constexpr double kMinIouFound = 0.5;
constexpr int kMinVisiblePx = 40;

struct SceneScore {
  int objects = 0;   // visible objects (>= kMinVisiblePx)
  int separate = 0;  // found with IoU >= 0.5
  int correct = 0;   // found and the right best class
  int merged = 0;    // objects whose best instance covers half of another object too
  std::string detail;
};

// Scores a perceived frame against the instance ids (ground truth, scoring only).
SceneScore Score(const cv::Mat& ids, const std::vector<sim::ObjectState>& objects,
                 const PerceptionResult& result) {
  SceneScore s;
  for (const sim::ObjectState& o : objects) {
    const cv::Mat gt = ids == o.id;
    const double gt_area = cv::countNonZero(gt);
    if (gt_area < kMinVisiblePx) continue;
    ++s.objects;
    double best = 0.0;
    const ObjectInstance* match = nullptr;
    for (const ObjectInstance& p : result.scene.objects) {
      const double inter = cv::countNonZero(gt & p.mask);
      if (inter == 0) continue;
      const double iou = inter / (gt_area + cv::countNonZero(p.mask) - inter);
      if (iou > best) best = iou, match = &p;
    }
    bool merged = false;
    if (match) {
      for (const sim::ObjectState& other : objects) {
        if (other.id == o.id) continue;
        const cv::Mat gt_other = ids == other.id;
        const double area = cv::countNonZero(gt_other);
        if (area > 0 && cv::countNonZero(gt_other & match->mask) >= 0.5 * area) merged = true;
      }
    }
    s.merged += merged;
    const bool found = best >= kMinIouFound;
    s.separate += found;
    const bool right = found && match->best_class == o.object_class;
    s.correct += right;
    absl::StrAppendFormat(&s.detail, " %s:%s%.2f%s", o.class_name,
                          match ? ObjectClassName(match->best_class) : "-", best,
                          merged ? "(merged)" : "");
  }
  return s;
}

// Holds the arm at its sleep pose for `steps` control steps (objects settle).
void Settle(sim::World* world, int steps) {
  robot::ArmGoal hold;
  hold.position_rad = robot::Wx250s().sleep_pose_rad;
  for (int i = 0; i < steps; ++i) ASSERT_TRUE(world->StepControl(hold).ok());
}

void Add(const SceneScore& s, SceneScore* total) {
  total->objects += s.objects;
  total->separate += s.separate;
  total->correct += s.correct;
  total->merged += s.merged;
}

void Print(const char* what, const SceneScore& t) {
  std::printf("%s: %d objects, %d separate, %d right, %d in merged instances\n", what, t.objects,
              t.separate, t.correct, t.merged);
}

SegmentationOptions Verified(bool on) {
  SegmentationOptions o;
  o.verify_weak_joins = on;
  return o;
}

class TouchingObjects : public ::testing::Test {
 public:
  static void SetUpTestSuite() {
    cv::setNumThreads(1);
    auto p = Perceiver::FromModelFile(CLASP_PERCEPTION_MODEL);
    ASSERT_TRUE(p.ok()) << p.status();
    perceiver_ = new Perceiver(std::move(*p));
    auto cam = sim::DefaultCamera(512, 512, 0.0);
    ASSERT_TRUE(cam.ok()) << cam.status();
    camera_ = new CameraModel(*cam);
  }

  // Renders the world as its sensing profile delivers it, perceives it with the camera as
  // calibration reports it, and scores it.
  SceneScore PerceiveAndScore(sim::World& world, const std::string& name,
                              const SegmentationOptions& segmentation) {
    auto sensed = sim::RenderSensed(world, *camera_);
    EXPECT_TRUE(sensed.ok()) << sensed.status();
    if (!sensed.ok()) return {};
    const render::RenderedFrame* frame = &sensed->frame;
    auto truth = world.GetGroundTruth();
    EXPECT_TRUE(truth.ok());
    PerceiveOptions options;
    options.zones = sim::DefaultZones();
    options.segmentation = segmentation;
    auto result =
        perceiver_->Perceive(frame->rgb, frame->depth, sensed->reported_camera, "", options);
    EXPECT_TRUE(result.ok()) << result.status();
    if (!result.ok()) return {};
    SceneScore s = Score(frame->instance, truth->objects, *result);
    if (std::getenv("CLASP_TOUCHING_VERBOSE") && segmentation.verify_weak_joins) {
      std::printf("%-40s %d/%d separate, %d right, %d merged:%s\n", name.c_str(), s.separate,
                  s.objects, s.correct, s.merged, s.detail.c_str());
    }
    if (const char* dir = std::getenv("CLASP_TOUCHING_DUMP");
        dir && s.correct < s.objects && segmentation.verify_weak_joins) {
      cv::Mat bgr, labels = cv::Mat::zeros(frame->rgb.size(), CV_8UC3);
      cv::cvtColor(frame->rgb, bgr, cv::COLOR_RGB2BGR);
      for (const ObjectInstance& o : result->scene.objects) {
        labels.setTo(cv::Scalar(40 * (o.id % 6) + 50, 70 * (o.id % 3) + 60, 30 * (o.id % 7) + 40),
                     o.mask);
      }
      cv::Mat depth_vis, depth_bgr;
      frame->depth.convertTo(depth_vis, CV_8U, -2500.0, 2500.0 * 0.97);
      cv::cvtColor(depth_vis, depth_bgr, cv::COLOR_GRAY2BGR);
      // One picture: RGB | perceived labels | depth, cropped to the objects.
      const cv::Mat objects_px = (frame->instance >= 1) & (frame->instance < 100);
      const cv::Rect crop = (cv::boundingRect(objects_px) + cv::Size(40, 40) - cv::Point(20, 20)) &
                            cv::Rect(0, 0, bgr.cols, bgr.rows);
      cv::Mat row;
      cv::hconcat(std::vector<cv::Mat>{bgr(crop), labels(crop), depth_bgr(crop)}, row);
      cv::resize(row, row, cv::Size(), 2.0, 2.0, cv::INTER_NEAREST);
      cv::imwrite(absl::StrCat(dir, "/", name, ".png"), row);
    }
    return s;
  }

  static Perceiver* perceiver_;
  static CameraModel* camera_;
};

void PerceivePairs(TouchingObjects* t, sim::SensingProfile profile, SceneScore* on, SceneScore* off,
                   int* scenes);

Perceiver* TouchingObjects::perceiver_ = nullptr;
CameraModel* TouchingObjects::camera_ = nullptr;

// Every pair of different classes side by side, 1 mm between their footprint boxes, yaw 0,
// under the given sensing profile; totals with the joins verified and with every weak join made.
void PerceivePairs(TouchingObjects* t, sim::SensingProfile profile, SceneScore* on, SceneScore* off,
                   int* scenes) {
  sim::World world;
  for (int a = 1; a <= kNumObjectClasses; ++a) {
    for (int b = a + 1; b <= kNumObjectClasses; ++b) {
      const auto ca = static_cast<ObjectClass>(a), cb = static_cast<ObjectClass>(b);
      const Eigen::Vector2d ha = sim::CatalogModel(ca).footprint_half_extents_m;
      const Eigen::Vector2d hb = sim::CatalogModel(cb).footprint_half_extents_m;
      sim::ResetRequest reset;
      reset.objects.push_back({ObjectClassName(ca), 0.27, 0.0, 0.0});
      reset.objects.push_back({ObjectClassName(cb), 0.27, ha.y() + hb.y() + 0.001, 0.0});
      reset.seed = 100 * a + b;  // the sensing draws
      reset.sensing = profile;
      ASSERT_TRUE(world.Reset(reset).ok()) << ObjectClassName(ca) << " " << ObjectClassName(cb);
      ++*scenes;
      const std::string name = absl::StrCat("pair_", std::string(sim::SensingProfileName(profile)),
                                            "_", ObjectClassName(ca), "_", ObjectClassName(cb));
      Add(t->PerceiveAndScore(world, name, Verified(true)), on);
      Add(t->PerceiveAndScore(world, name, Verified(false)), off);
    }
  }
}

TEST_F(TouchingObjects, PairsOfDifferentClassesComeOutAsTwoInstancesWithTheirClasses) {
  SceneScore on, off;
  int scenes = 0;
  PerceivePairs(this, sim::SensingProfile::kIdeal, &on, &off, &scenes);
  Print("pairs side by side, joins verified", on);
  Print("pairs side by side, every weak join made", off);
  EXPECT_EQ(scenes, 105);
  EXPECT_EQ(on.objects, 210);
  // Measured 2026-12-24 (ideal sensing, 512 x 512): 207 separate, 207 right, 4 objects in
  // merged instances (banana + screwdriver, duck + screwdriver: yellow against yellow, no
  // depth step); every weak join made: 188 separate, 175 right, 42 merged.
  EXPECT_GE(on.separate, 205);
  EXPECT_GE(on.correct, 205);
  EXPECT_LE(on.merged, 6);
  EXPECT_GE(on.correct, off.correct + 25);
}

// The same pairs under the realistic profile (depth noise and holes, colour noise, a
// calibration error; docs/SENSING.md).
TEST_F(TouchingObjects, PairsUnderRealisticSensing) {
  SceneScore on, off;
  int scenes = 0;
  PerceivePairs(this, sim::SensingProfile::kRealistic, &on, &off, &scenes);
  Print("pairs side by side, realistic, joins verified", on);
  Print("pairs side by side, realistic, every weak join made", off);
  EXPECT_EQ(scenes, 105);
  EXPECT_EQ(on.objects, 210);
  // Measured 2026-12-24: 206 separate, 202 right, 4 merged; every weak join made: 180
  // separate, 164 right, 54 merged.
  EXPECT_GE(on.separate, 204);
  EXPECT_GE(on.correct, 200);
  EXPECT_LE(on.merged, 6);
  EXPECT_GE(on.correct, off.correct + 25);
}

// Each category's five classes piled into its zone the way a sort leaves them: dropped one
// after another near the zone's centre (offsets of a few cm) and settled by the physics.
TEST_F(TouchingObjects, ZonePilesComeOutAsSeparateInstances) {
  sim::World world;
  SceneScore on, off;
  const std::vector<Zone> zones = sim::DefaultZones();
  int scenes = 0;
  for (const Zone& zone : zones) {
    std::vector<ObjectClass> classes;
    for (int c = 1; c <= kNumObjectClasses; ++c) {
      if (CategoryOf(static_cast<ObjectClass>(c)) == zone.category) {
        classes.push_back(static_cast<ObjectClass>(c));
      }
    }
    for (int variant = 0; variant < 6; ++variant) {
      for (size_t k = 2; k <= 3; ++k) {
        // Spawned apart in front of the arm, then moved into the zone one by one.
        sim::ResetRequest reset;
        std::vector<ObjectClass> chosen;
        for (size_t i = 0; i < k; ++i) chosen.push_back(classes[(variant + 2 * i) % 5]);
        reset.seed = 1000 + variant * 10 + k;
        for (ObjectClass c : chosen) reset.class_names.push_back(ObjectClassName(c));
        reset.num_objects = static_cast<int>(k);
        reset.episode = sim::EpisodeKind::kTask;
        auto objects = world.Reset(reset);
        if (!objects.ok()) continue;
        ++scenes;
        for (size_t i = 0; i < objects->size(); ++i) {
          const double angle = 2.0 * M_PI * (variant * 0.37 + i * 0.29);
          const double r = 0.025 + 0.005 * variant;
          Eigen::Isometry3d X_BO = Eigen::Isometry3d::Identity();
          X_BO.translation() = Eigen::Vector3d(zone.center_B.x() + r * std::cos(angle),
                                               zone.center_B.y() + r * std::sin(angle),
                                               0.03 + 0.04 * static_cast<double>(i));
          X_BO.linear() = Eigen::AngleAxisd(1.3 * variant + 0.9 * i, Eigen::Vector3d::UnitZ())
                              .toRotationMatrix();
          ASSERT_TRUE(world.SetObjectPose((*objects)[i].id, X_BO).ok());
          Settle(&world, 5);
        }
        const std::string name = absl::StrCat("pile_", zone.name, "_", variant, "_", k);
        Add(PerceiveAndScore(world, name, Verified(true)), &on);
        Add(PerceiveAndScore(world, name, Verified(false)), &off);
      }
    }
  }
  Print("zone piles, joins verified", on);
  Print("zone piles, every weak join made", off);
  EXPECT_EQ(scenes, 36);
  EXPECT_EQ(on.objects, 90);
  // Measured 2026-12-24: 85 separate, 80 right, 4 in merged instances; every weak join made:
  // 71 separate, 63 right, 25 merged. Most wrong classes left are objects tipped over or
  // lying on another (a semi-cylinder on its side seen as a cuboid).
  EXPECT_GE(on.separate, 83);
  EXPECT_GE(on.correct, 78);
  EXPECT_LE(on.merged, 6);
  EXPECT_GE(on.correct, off.correct + 12);
}

}  // namespace
}  // namespace clasp::perception
