// Segmentation and geometric descriptors on synthetic RGB-D scenes drawn with OpenCV through a
// synthetic pinhole camera: boxes, a cylinder and two touching boxes at known sizes, heights
// and yaws, over zone markings that must be ignored.

#include "services/perception/geometric_pathway.h"

#include <cmath>
#include <map>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/perception/perceiver.h"
#include "services/perception/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::perception {
namespace {

using synthetic::SyntheticObject;
using synthetic::SyntheticScene;

struct Truth {
  double length_m, width_m, height_m, yaw_rad;
};

SyntheticObject Box(double l, double w, double h, const Eigen::Vector2d& p, double yaw,
                    const cv::Vec3b& rgb) {
  SyntheticObject o;
  o.object_class = ObjectClass::kCuboid;
  o.p_BO = p;
  o.yaw_rad = yaw;
  o.parts.push_back({synthetic::RectPolygon(l, w), h, rgb, false});
  return o;
}

// Four objects: a yawed box, a cylinder, and two touching boxes of different colour and
// height; the three flat zone markings around them.
SyntheticScene TestScene(const CameraModel& camera, std::vector<Truth>* truth) {
  SyntheticScene s;
  s.camera = camera;
  s.zones = synthetic::DefaultZones();
  // A fourth marking in the middle of the table, not passed to perception as a zone.
  s.zones.push_back({Category::kUnknown, {0.17, -0.05}, {0.16, 0.12}, 0.2, 0.002, {170, 120, 200}});
  s.objects.push_back(Box(0.08, 0.04, 0.05, {0.25, 0.10}, 0.5, {200, 40, 40}));
  truth->push_back({0.08, 0.04, 0.05, 0.5});
  SyntheticObject cyl;
  cyl.object_class = ObjectClass::kCylinder;
  cyl.p_BO = {0.33, -0.12};
  cyl.parts.push_back(
      {synthetic::EllipsePolygon(0.03, 0.03, 0, 0, 64), 0.07, {40, 80, 200}, false});
  s.objects.push_back(cyl);
  truth->push_back({0.06, 0.06, 0.07, 0.0});
  s.objects.push_back(Box(0.06, 0.05, 0.04, {0.40, 0.12}, 0.0, {40, 160, 60}));
  truth->push_back({0.06, 0.05, 0.04, 0.0});
  s.objects.push_back(
      Box(0.07, 0.04, 0.025, {0.40, 0.12 - 0.025 - 0.035}, M_PI / 2, {230, 200, 40}));
  truth->push_back({0.07, 0.04, 0.025, M_PI / 2});
  return s;
}

double IoU(const cv::Mat& a, const cv::Mat& b) {
  const double inter = cv::countNonZero(a & b);
  const double uni = cv::countNonZero(a | b);
  return uni > 0 ? inter / uni : 0.0;
}

// The best-overlapping perceived instance for each ground-truth object id (1-based).
std::map<int, const ObjectInstance*> MatchToTruth(const Scene& scene, const cv::Mat& ids,
                                                  int num_objects, std::map<int, double>* iou) {
  std::map<int, const ObjectInstance*> match;
  for (int id = 1; id <= num_objects; ++id) {
    const cv::Mat gt = ids == id;
    double best = 0;
    for (const auto& o : scene.objects) {
      const double v = IoU(gt, o.mask);
      if (v > best) {
        best = v;
        match[id] = &o;
      }
    }
    (*iou)[id] = best;
  }
  return match;
}

// The image angle of a base-frame yaw, wrapped into (-pi/2, pi/2].
double ImageAngle(const CameraModel& cam, const Eigen::Vector2d& p, double yaw, double z) {
  const Eigen::Isometry3d X_CB = cam.X_BC.inverse();
  const Eigen::Vector3d d(std::cos(yaw), std::sin(yaw), 0);
  const Eigen::Vector3d c(p.x(), p.y(), z);
  const auto a = ProjectToPixel(cam.intrinsics, X_CB * (c - 0.01 * d));
  const auto b = ProjectToPixel(cam.intrinsics, X_CB * (c + 0.01 * d));
  double angle = std::atan2(b->y() - a->y(), b->x() - a->x());
  while (angle <= -M_PI / 2) angle += M_PI;
  while (angle > M_PI / 2) angle -= M_PI;
  return angle;
}

double AngleError(double a, double b) {
  double d = std::fmod(std::abs(a - b), M_PI);
  return std::min(d, M_PI - d);
}

struct Case {
  int size_px;
  double tilt_rad;
  bool depth;
  bool extrinsics_known;
  double min_iou;
  double size_tol_m;
  double height_tol_m;
  double centroid_tol_m;
};

class SegmentationTest : public ::testing::TestWithParam<Case> {};

TEST_P(SegmentationTest, FindsEveryObjectWithMetricDescriptors) {
  const Case c = GetParam();
  const CameraModel cam = synthetic::TopDownCamera(c.size_px, 0.9, 0.62, c.tilt_rad);
  std::vector<Truth> truth;
  const SyntheticScene scene = TestScene(cam, &truth);
  const synthetic::SyntheticFrame frame = synthetic::Render(scene);
  PerceiveOptions options;
  options.extrinsics_known = c.extrinsics_known;
  options.zones = synthetic::ToZones(scene.zones);
  options.zones.pop_back();
  const Perceiver perceiver;
  const auto result =
      perceiver.Perceive(frame.rgb, c.depth ? frame.depth : cv::Mat(), cam, "", options);
  ASSERT_TRUE(result.ok()) << result.status();
  const Scene& s = result->scene;
  // Exactly the four objects: zone markings and the table are not objects.
  EXPECT_EQ(s.objects.size(), 4u);
  std::map<int, double> iou;
  const auto match = MatchToTruth(s, frame.instance_ids, 4, &iou);
  for (int id = 1; id <= 4; ++id) {
    SCOPED_TRACE(::testing::Message() << "object " << id);
    EXPECT_GE(iou[id], c.min_iou);
    ASSERT_TRUE(match.count(id));
    const ObjectInstance& o = *match.at(id);
    const Truth& t = truth[id - 1];
    EXPECT_NEAR(o.length_m, t.length_m, c.size_tol_m);
    EXPECT_NEAR(o.width_m, t.width_m, c.size_tol_m);
    if (c.depth) {
      EXPECT_NEAR(o.height_m, t.height_m, c.height_tol_m);
      EXPECT_NEAR(o.p_BCentroid.z(), t.height_m, c.height_tol_m + 0.001);
    }
    if (c.extrinsics_known) {
      // The centroid of the top in B, within a few mm of the object's axis.
      EXPECT_NEAR(o.p_BCentroid.x(), scene.objects[id - 1].p_BO.x(), c.centroid_tol_m);
      EXPECT_NEAR(o.p_BCentroid.y(), scene.objects[id - 1].p_BO.y(), c.centroid_tol_m);
    }
    if (t.length_m > t.width_m + 0.01) {
      const double want = ImageAngle(s.camera, scene.objects[id - 1].p_BO, t.yaw_rad, t.height_m);
      if (c.extrinsics_known) {
        EXPECT_LT(AngleError(o.principal_angle_rad, want), 0.05);
      }
    }
    EXPECT_GT(o.principal_angle_rad, -M_PI / 2);
    EXPECT_LE(o.principal_angle_rad, M_PI / 2);
    // The remaining fields are consistent with the mask.
    EXPECT_EQ(o.mask.type(), CV_8UC1);
    EXPECT_EQ(o.mask.size(), frame.rgb.size());
    EXPECT_DOUBLE_EQ(o.area_px, cv::countNonZero(o.mask));
    const cv::Rect box(o.box.x_px, o.box.y_px, o.box.width_px, o.box.height_px);
    EXPECT_EQ(cv::countNonZero(o.mask(box)), cv::countNonZero(o.mask));
    EXPECT_GE(o.convex_hull_px.size(), 3u);
    EXPECT_NEAR(o.min_area_rect.center.x, o.centroid_px.x() - 0.5, 2.0);
    ASSERT_EQ(o.width_profile_m.size(), 16u);
    // Mid-profile width of a box or disc close to its width.
    EXPECT_NEAR(o.width_profile_m[8], t.width_m, 2 * c.size_tol_m);
    ASSERT_FALSE(o.dominant_colours_rgb.empty());
    const cv::Vec3b want_rgb = scene.objects[id - 1].parts[0].rgb;
    EXPECT_LT(cv::norm(cv::Vec3d(o.dominant_colours_rgb[0]) - cv::Vec3d(want_rgb)), 10.0);
  }
  EXPECT_EQ(s.global_descriptor.size(), 144u);
  EXPECT_THAT(s.summary, ::testing::HasSubstr("Scene: 4 objects"));
}

INSTANTIATE_TEST_SUITE_P(
    Cameras, SegmentationTest,
    // RGB only projects onto the table, so tall tops away from the optical axis shift and
    // grow by height / camera height (7 cm / 0.9 m here): wider tolerances.
    ::testing::Values(Case{512, 0.0, true, true, 0.95, 0.003, 0.002, 0.003},
                      Case{512, 0.17, true, true, 0.93, 0.003, 0.002, 0.003},
                      Case{128, 0.0, true, true, 0.80, 0.006, 0.003, 0.004},
                      Case{512, 0.0, true, false, 0.95, 0.003, 0.002, 0.003},
                      Case{512, 0.0, false, true, 0.90, 0.007, 0.0, 0.012},
                      Case{128, 0.0, false, true, 0.75, 0.010, 0.0, 0.014}),
    [](const ::testing::TestParamInfo<Case>& info) {
      const Case& c = info.param;
      return std::to_string(c.size_px) + (c.tilt_rad > 0 ? "_tilted" : "") +
             (c.depth ? "_rgbd" : "_rgb_only") + (c.extrinsics_known ? "" : "_ransac");
    });

}  // namespace
}  // namespace clasp::perception

namespace clasp::perception {
namespace {

SyntheticObject Ball(const Eigen::Vector2d& p, const cv::Vec3b& rgb) {
  SyntheticObject o;
  o.object_class = ObjectClass::kBall;
  o.p_BO = p;
  o.parts.push_back({synthetic::EllipsePolygon(0.025, 0.025, 0, 0, 64), 0.05, rgb, false});
  return o;
}

// Two same-coloured balls that touch: neither colour nor a depth step separates them; the
// neck of their distance transform does. A hammer beside them (head on a handle, a narrower
// part on a wider one) must stay one instance.
TEST(NeckSplitTest, SeparatesTouchingSameColouredBallsButNotAHammer) {
  for (const bool with_depth : {true, false}) {
    for (const int size_px : {512}) {  // at 256 px the 7 mm neck is not split yet (README)
      SCOPED_TRACE(::testing::Message() << size_px << " px, depth " << with_depth);
      SyntheticScene scene;
      scene.camera = synthetic::TopDownCamera(size_px);
      scene.objects.push_back(Ball({0.30, 0.05}, {220, 60, 150}));
      scene.objects.push_back(Ball({0.30, 0.098}, {220, 60, 150}));  // pressed into the first
      std::mt19937_64 rng(7);
      scene.objects.push_back(synthetic::MakeObject(ObjectClass::kHammer, {0.40, -0.12}, 0.4, rng));
      const synthetic::SyntheticFrame frame = synthetic::Render(scene);
      const Perceiver perceiver;
      const auto result =
          perceiver.Perceive(frame.rgb, with_depth ? frame.depth : cv::Mat(), scene.camera, "");
      ASSERT_TRUE(result.ok()) << result.status();
      ASSERT_EQ(result->scene.objects.size(), 3u);
      for (int k = 0; k < 3; ++k) {
        const cv::Mat gt = frame.instance_ids == k + 1;
        double best = 0.0;
        for (const ObjectInstance& o : result->scene.objects) {
          const double inter = cv::countNonZero(gt & o.mask);
          best = std::max(best, inter / (cv::countNonZero(gt) + o.area_px - inter));
        }
        EXPECT_GT(best, 0.85) << "object " << k;
      }
    }
  }
}

TEST(NeckSplitTest, DisabledLeavesTouchingBallsMerged) {
  SyntheticScene scene;
  scene.camera = synthetic::TopDownCamera(512);
  scene.objects.push_back(Ball({0.30, 0.05}, {220, 60, 150}));
  scene.objects.push_back(Ball({0.30, 0.098}, {220, 60, 150}));
  const synthetic::SyntheticFrame frame = synthetic::Render(scene);
  PerceiveOptions options;
  options.segmentation.split_core_radius_m = 0.0;
  const auto result = Perceiver().Perceive(frame.rgb, frame.depth, scene.camera, "", options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->scene.objects.size(), 1u);
}

}  // namespace
}  // namespace clasp::perception
