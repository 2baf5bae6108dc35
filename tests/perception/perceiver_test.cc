// Perceiver: input validation (codes and field names), depth encodings, the oracle backend,
// arm exclusion, streaming state, target grounding on a perceived scene, semantic pathway.

#include "services/perception/perceiver.h"

#include <cmath>
#include <limits>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/perception/semantic_pathway.h"
#include "services/perception/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::perception {
namespace {

using ::clasp::testing::StatusIs;
using synthetic::SyntheticObject;
using ::testing::HasSubstr;

SyntheticObject Disc(ObjectClass c, double r, double h, const Eigen::Vector2d& p,
                     const cv::Vec3b& rgb) {
  SyntheticObject o;
  o.object_class = c;
  o.p_BO = p;
  o.parts.push_back({synthetic::EllipsePolygon(r, r), h, rgb, false});
  return o;
}

// banana in the middle, a small red ball on its left (+y), a big blue ball on its right, a
// green cube in front (nearer the robot).
synthetic::SyntheticScene GroundingScene(int size_px) {
  synthetic::SyntheticScene s;
  s.camera = synthetic::TopDownCamera(size_px);
  s.zones = synthetic::DefaultZones();
  std::mt19937_64 rng(1);
  s.objects.push_back(synthetic::MakeObject(ObjectClass::kBanana, {0.33, 0.0}, 0.0, rng));
  s.objects.push_back(Disc(ObjectClass::kBall, 0.025, 0.05, {0.33, 0.16}, {200, 30, 30}));
  s.objects.push_back(Disc(ObjectClass::kBall, 0.035, 0.07, {0.33, -0.16}, {30, 60, 200}));
  s.objects.push_back(Disc(ObjectClass::kCuboid, 0.025, 0.05, {0.16, 0.0}, {40, 170, 60}));
  return s;
}

class PerceiverTest : public ::testing::Test {
 protected:
  void SetUp() override {
    scene_ = GroundingScene(256);
    frame_ = synthetic::Render(scene_);
    camera_ = scene_.camera;
    for (const auto& o : scene_.objects) oracle_.classes.push_back(o.object_class);
    oracle_.instance_ids = frame_.instance_ids;
    oracle_options_.backend = PerceptionBackend::kOracle;
    oracle_options_.oracle = &oracle_;
    oracle_options_.zones = synthetic::ToZones(scene_.zones);
  }
  // The perceived id of the object drawn as scene_.objects[k] (by mask overlap).
  int IdOf(const Scene& scene, int k) const {
    const cv::Mat gt = frame_.instance_ids == k + 1;
    for (const auto& o : scene.objects) {
      if (cv::countNonZero(o.mask & gt) > 0.5 * cv::countNonZero(gt)) return o.id;
    }
    return -1;
  }
  synthetic::SyntheticScene scene_;
  synthetic::SyntheticFrame frame_;
  CameraModel camera_;
  OracleInput oracle_;
  PerceiveOptions oracle_options_;
  Perceiver perceiver_;
};

TEST_F(PerceiverTest, RejectsBadInputsNamingTheField) {
  const auto bad = [&](const cv::Mat& rgb, const cv::Mat& depth, const CameraModel& cam,
                       const PerceiveOptions& opts = {}) {
    return perceiver_.Perceive(rgb, depth, cam, "", opts).status();
  };
  const auto kInvalid = absl::StatusCode::kInvalidArgument;
  EXPECT_THAT(bad(cv::Mat(), frame_.depth, camera_), StatusIs(kInvalid, HasSubstr("rgb is empty")));
  cv::Mat grey(frame_.rgb.size(), CV_8UC1, cv::Scalar(0));
  EXPECT_THAT(bad(grey, frame_.depth, camera_),
              StatusIs(kInvalid, HasSubstr("rgb must be CV_8UC3")));
  cv::Mat rgbf;
  frame_.rgb.convertTo(rgbf, CV_32FC3);
  EXPECT_THAT(bad(rgbf, frame_.depth, camera_), StatusIs(kInvalid, HasSubstr("CV_32FC3")));
  EXPECT_THAT(bad(frame_.rgb, cv::Mat(64, 64, CV_32FC1, cv::Scalar(1.0)), camera_),
              StatusIs(kInvalid, HasSubstr("depth size 64x64 differs from the rgb size 256x256")));
  cv::Mat d64;
  frame_.depth.convertTo(d64, CV_64FC1);
  EXPECT_THAT(bad(frame_.rgb, d64, camera_),
              StatusIs(kInvalid, HasSubstr("depth must be CV_32FC1")));
  const cv::Mat nan(frame_.rgb.size(), CV_32FC1,
                    cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  EXPECT_THAT(bad(frame_.rgb, nan, camera_), StatusIs(kInvalid, HasSubstr("no valid pixel")));
  const cv::Mat negative(frame_.rgb.size(), CV_32FC1, cv::Scalar(-1.0));
  EXPECT_THAT(bad(frame_.rgb, negative, camera_), StatusIs(kInvalid, HasSubstr("no valid pixel")));
  CameraModel zero_f = camera_;
  zero_f.intrinsics.fx_px = 0.0;
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, zero_f),
              StatusIs(kInvalid, HasSubstr("intrinsics.fx_px")));
  CameraModel other_size = camera_;
  other_size.intrinsics.width_px = 640;
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, other_size),
              StatusIs(kInvalid, HasSubstr("intrinsics.width_px")));
  CameraModel nan_pose = camera_;
  nan_pose.X_BC.translation().x() = std::nan("");
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, nan_pose),
              StatusIs(kInvalid, HasSubstr("camera.X_BC")));
  PerceiveOptions small;
  small.max_image_side_px = 200;
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, camera_, small),
              StatusIs(kInvalid, HasSubstr("max_image_side_px=200")));
  PerceiveOptions bad_mask;
  bad_mask.exclusion_mask = cv::Mat(10, 10, CV_8UC1, cv::Scalar(0));
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, camera_, bad_mask),
              StatusIs(kInvalid, HasSubstr("exclusion_mask")));
  PerceiveOptions no_oracle;
  no_oracle.backend = PerceptionBackend::kOracle;
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, camera_, no_oracle),
              StatusIs(kInvalid, HasSubstr("options.oracle")));
  OracleInput float_ids{cv::Mat(frame_.rgb.size(), CV_32FC1, cv::Scalar(0)), {}};
  no_oracle.oracle = &float_ids;
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, camera_, no_oracle),
              StatusIs(kInvalid, HasSubstr("oracle.instance_ids")));
  OracleInput few_classes{frame_.instance_ids, {ObjectClass::kBanana}};
  no_oracle.oracle = &few_classes;
  EXPECT_THAT(bad(frame_.rgb, frame_.depth, camera_, no_oracle),
              StatusIs(kInvalid, HasSubstr("oracle.classes has 1 entries")));
  PerceiveOptions unknown_extrinsics;
  unknown_extrinsics.extrinsics_known = false;
  EXPECT_THAT(bad(frame_.rgb, cv::Mat(), camera_, unknown_extrinsics),
              StatusIs(kInvalid, HasSubstr("camera.X_BC")));
}

TEST_F(PerceiverTest, AcceptsMillimetreDepth) {
  cv::Mat mm;
  frame_.depth.convertTo(mm, CV_16UC1, 1000.0);
  const auto metres = perceiver_.Perceive(frame_.rgb, frame_.depth, camera_, "");
  const auto millis = perceiver_.Perceive(frame_.rgb, mm, camera_, "");
  ASSERT_TRUE(metres.ok() && millis.ok());
  ASSERT_EQ(millis->scene.objects.size(), 4u);
  ASSERT_EQ(metres->scene.objects.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_NEAR(millis->scene.objects[i].height_m, metres->scene.objects[i].height_m, 0.0015);
  }
}

TEST_F(PerceiverTest, OracleBackendUsesGroundTruthMasksAndClasses) {
  const auto r = perceiver_.Perceive(frame_.rgb, frame_.depth, camera_, "", oracle_options_);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->scene.objects.size(), 4u);
  for (const auto& o : r->scene.objects) {
    EXPECT_EQ(cv::countNonZero(o.mask != (frame_.instance_ids == o.id)), 0);
    EXPECT_EQ(o.best_class, scene_.objects[o.id - 1].object_class);
    EXPECT_DOUBLE_EQ(o.best_score, 1.0);
  }
  // The same geometry as the default backend for an isolated object.
  const auto geo = perceiver_.Perceive(frame_.rgb, frame_.depth, camera_, "");
  ASSERT_TRUE(geo.ok());
  const int ball = IdOf(geo->scene, 2);
  ASSERT_GT(ball, 0);
  EXPECT_NEAR(geo->scene.objects[ball - 1].length_m, r->scene.objects[2].length_m, 1e-9);
  // The default backend never uses ground truth: with no classifier every class is unknown.
  for (const auto& o : geo->scene.objects) EXPECT_EQ(o.best_class, ObjectClass::kUnknown);
}

TEST_F(PerceiverTest, GroundsInstructionsOnThePerceivedScene) {
  auto run = [&](const std::string& text) {
    auto r = perceiver_.Perceive(frame_.rgb, frame_.depth, camera_, text, oracle_options_);
    EXPECT_TRUE(r.ok()) << r.status();
    return *r;
  };
  // Relation: the ball left (+y) of the banana is object 2 (id 2).
  PerceptionResult r = run("pick up the ball left of the banana");
  ASSERT_TRUE(r.target_status.ok()) << r.target_status;
  ASSERT_EQ(r.candidates.size(), 1u);
  EXPECT_EQ(r.candidates[0].object_id, 2);
  EXPECT_THAT(r.candidates[0].reason, HasSubstr("left_of 1:banana"));
  ASSERT_TRUE(r.destination.has_value());
  EXPECT_EQ(r.destination->category, Category::kBlocks);  // a ball's own zone
  // Superlatives and colours.
  EXPECT_EQ(run("grab the biggest ball").candidates.at(0).object_id, 3);
  EXPECT_EQ(run("grab the smallest ball").candidates.at(0).object_id, 2);
  EXPECT_EQ(run("take the blue ball").candidates.at(0).object_id, 3);
  EXPECT_EQ(run("take the red sphere").candidates.at(0).object_id, 2);
  EXPECT_EQ(run("pick up the rightmost ball").candidates.at(0).object_id, 3);
  EXPECT_EQ(run("pick the cube in front of the banana").candidates.at(0).object_id, 4);
  EXPECT_EQ(run("the object nearest to the red ball").candidates.at(0).object_id, 1);
  // Ambiguity: both balls, ranked.
  r = run("pick up a ball");
  EXPECT_EQ(r.candidates.size(), 2u);
  // Destination by name and by side.
  r = run("put the banana into the tools zone");
  ASSERT_TRUE(r.destination.has_value());
  EXPECT_EQ(r.destination->category, Category::kTools);
  r = run("put the banana on the left zone");
  ASSERT_TRUE(r.destination.has_value());
  EXPECT_EQ(r.destination->category, Category::kToys);  // toys zone has the largest y
  // Every object, nearest to the robot first.
  r = run("sort the table");
  ASSERT_EQ(r.candidates.size(), 4u);
  EXPECT_EQ(r.candidates[0].object_id, 4);
  // Not found: unknown word, and a known class that is not on the table.
  r = run("pick up the giraffe");
  EXPECT_THAT(r.target_status, StatusIs(absl::StatusCode::kNotFound, HasSubstr("'giraffe'")));
  EXPECT_TRUE(r.candidates.empty());
  r = run("pick up the hammer");
  EXPECT_THAT(r.target_status,
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("seen: 1:banana(1.00)")));
  r = run("pick up the green ball");
  EXPECT_THAT(r.target_status, StatusIs(absl::StatusCode::kNotFound, HasSubstr("green ball")));
  // The scene itself is still returned.
  EXPECT_EQ(r.scene.objects.size(), 4u);
}

TEST_F(PerceiverTest, IgnoresTheArmAndExcludedPixels) {
  synthetic::SyntheticScene with_arm = scene_;
  with_arm.arm_footprint_B = synthetic::RectPolygon(0.2, 0.05, 0.1, 0.12);
  with_arm.arm_top_m = 0.4;
  const synthetic::SyntheticFrame f = synthetic::Render(with_arm);
  const auto r = perceiver_.Perceive(f.rgb, f.depth, camera_, "");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->scene.objects.size(), 4u);
  const cv::Mat arm = f.instance_ids == synthetic::kArmId;
  ASSERT_GT(cv::countNonZero(arm), 100);
  for (const auto& o : r->scene.objects) EXPECT_EQ(cv::countNonZero(o.mask & arm), 0);
  // An exclusion mask over the big ball removes it.
  PerceiveOptions options;
  options.exclusion_mask = frame_.instance_ids == 3;
  const auto excluded = perceiver_.Perceive(frame_.rgb, frame_.depth, camera_, "", options);
  ASSERT_TRUE(excluded.ok());
  EXPECT_EQ(excluded->scene.objects.size(), 3u);
}

TEST_F(PerceiverTest, StreamKeepsTheFittedPlaneAndColourModel) {
  PerceiveOptions ransac;
  ransac.extrinsics_known = false;
  PerceptionStream stream(&perceiver_, ransac);
  auto first = stream.Next(frame_.rgb, frame_.depth, camera_, "");
  ASSERT_TRUE(first.ok()) << first.status();
  ASSERT_TRUE(stream.state().fitted_plane.has_value());
  const TablePlane plane = *stream.state().fitted_plane;
  const TablePlane truth = TablePlaneFromExtrinsics(camera_.X_BC);
  // Within 0.3 degrees and 2 mm (the 2 mm zone markings count as table).
  EXPECT_LT((plane.normal_C - truth.normal_C).norm(), 5e-3);
  EXPECT_NEAR(plane.offset_m, truth.offset_m, 2e-3);
  EXPECT_EQ(first->scene.objects.size(), 4u);
  auto second = stream.Next(frame_.rgb, frame_.depth, camera_, "");
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(stream.state().frames, 2);
  EXPECT_EQ(stream.state().fitted_plane->offset_m, plane.offset_m);  // reused, not refitted

  PerceptionStream rgb_stream(&perceiver_, PerceiveOptions{});
  ASSERT_TRUE(rgb_stream.Next(frame_.rgb, cv::Mat(), camera_, "").ok());
  ASSERT_TRUE(rgb_stream.state().colour_model.learnt());
  const auto model = rgb_stream.state().colour_model.background_bin;
  const auto again = rgb_stream.Next(frame_.rgb, cv::Mat(), camera_, "");
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->scene.objects.size(), 4u);
  EXPECT_EQ(rgb_stream.state().colour_model.background_bin, model);
  rgb_stream.Reset();
  EXPECT_FALSE(rgb_stream.state().colour_model.learnt());
}

TEST_F(PerceiverTest, RansacFailsWithoutATable) {
  // A depth image of random heights holds no dominant plane.
  cv::Mat noise(frame_.depth.size(), CV_32FC1);
  cv::randu(noise, 0.3, 1.5);
  PerceiveOptions ransac;
  ransac.extrinsics_known = false;
  EXPECT_THAT(perceiver_.Perceive(frame_.rgb, noise, camera_, "", ransac).status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("no table plane")));
}

TEST_F(PerceiverTest, SemanticPathwayDescribesTheScene) {
  const auto r = perceiver_.Perceive(frame_.rgb, frame_.depth, camera_, "", oracle_options_);
  ASSERT_TRUE(r.ok());
  const auto& d = r->scene.global_descriptor;
  ASSERT_EQ(d.size(), static_cast<size_t>(kGlobalDescriptorSize));
  for (float v : d) {
    EXPECT_GE(v, 0.0f);
    EXPECT_LE(v, 1.0f);
  }
  EXPECT_NEAR(DescriptorSimilarity(d, GlobalDescriptor(frame_.rgb)), 1.0, 1e-9);
  const synthetic::SyntheticFrame empty = synthetic::Render(
      synthetic::SyntheticScene{camera_, scene_.table_rgb, {}, scene_.zones, {}, 0.4});
  EXPECT_LT(DescriptorSimilarity(d, GlobalDescriptor(empty.rgb)), 0.995);
  const std::string& s = r->scene.summary;
  EXPECT_THAT(s, HasSubstr("Scene: 4 objects"));
  EXPECT_THAT(s, HasSubstr("#1 banana p=1.00 (toys) at x=3"));
  EXPECT_THAT(s, HasSubstr("#3 ball p=1.00 (blocks)"));
  EXPECT_THAT(s, HasSubstr("blue"));
  EXPECT_THAT(s, HasSubstr("Zones: toys at x=56.0 y=20.0 (16x12 cm)"));
}

}  // namespace
}  // namespace clasp::perception
