#include "services/controller/pix2base.h"

#include "services/controller/motion_controller.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;

// A camera 0.6 m from a table point, tilted `tilt_rad` from straight down about base y.
CameraModel TiltedCamera(double tilt_rad) {
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(640, 480, 60.0 * kDeg);
  const Eigen::Vector3d target(0.30, 0.0, 0.0);
  const Eigen::Vector3d eye =
      target + 0.6 * Eigen::Vector3d(-std::sin(tilt_rad), 0.0, std::cos(tilt_rad));
  camera.X_BC = LookAt(eye, target, Eigen::Vector3d(0, -1, 0));
  return camera;
}

// An axis-aligned box standing on the table z = 0.
struct Box {
  Eigen::Vector3d min;
  Eigen::Vector3d max;
};

// Ray-casts the table plus the box: depth along the optical axis at each pixel centre.
cv::Mat RenderDepth(const CameraModel& camera, const Box& box) {
  const PinholeIntrinsics& k = camera.intrinsics;
  cv::Mat depth(k.height_px, k.width_px, CV_32FC1);
  const Eigen::Vector3d o = camera.X_BC.translation();
  for (int v = 0; v < k.height_px; ++v) {
    for (int u = 0; u < k.width_px; ++u) {
      // Ray with unit optical-axis component: the parameter t is the depth.
      const Eigen::Vector3d d = camera.X_BC.linear() * PixelToCamera(k, {u + 0.5, v + 0.5}, 1.0);
      double t_best = std::numeric_limits<double>::infinity();
      if (d.z() < 0) t_best = -o.z() / d.z();
      // Slab test against the box.
      double t0 = 0.0;
      double t1 = std::numeric_limits<double>::infinity();
      bool hit = true;
      for (int i = 0; i < 3 && hit; ++i) {
        if (std::abs(d[i]) < 1e-12) {
          hit = o[i] >= box.min[i] && o[i] <= box.max[i];
          continue;
        }
        double a = (box.min[i] - o[i]) / d[i];
        double b = (box.max[i] - o[i]) / d[i];
        if (a > b) std::swap(a, b);
        t0 = std::max(t0, a);
        t1 = std::min(t1, b);
        hit = t0 <= t1;
      }
      if (hit) t_best = std::min(t_best, t0);
      depth.at<float>(v, u) = static_cast<float>(t_best);
    }
  }
  return depth;
}

Eigen::Vector2d Project(const CameraModel& camera, const Eigen::Vector3d& p_BQ) {
  return *ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * p_BQ);
}

double Fold(double a) {
  a = std::remainder(a, kPi);
  if (a <= -kPi / 2) a += kPi;
  return a;
}

class Pix2BaseTiltTest : public ::testing::TestWithParam<double> {};

TEST_P(Pix2BaseTiltTest, PixelDepthRoundTripWithinOneMillimetre) {
  const CameraModel camera = TiltedCamera(GetParam() * kDeg);
  for (const Eigen::Vector3d& p :
       {Eigen::Vector3d(0.30, 0.0, 0.0), Eigen::Vector3d(0.25, 0.1, 0.05),
        Eigen::Vector3d(0.38, -0.12, 0.02)}) {
    const Eigen::Vector3d p_CP = camera.X_BC.inverse() * p;
    const Eigen::Vector2d uv = *ProjectToPixel(camera.intrinsics, p_CP);
    absl::StatusOr<Eigen::Vector3d> back = PixelDepthToBase(camera, uv, p_CP.z());
    ASSERT_THAT(back, IsOk());
    EXPECT_LT((*back - p).norm(), 1e-3) << back->transpose() << " vs " << p.transpose();
  }
}

TEST_P(Pix2BaseTiltTest, GraspOnBoxTopRecoversPointHeightYawAndWidth) {
  const CameraModel camera = TiltedCamera(GetParam() * kDeg);
  const Box box{{0.26, -0.04, 0.0}, {0.34, 0.05, 0.05}};
  const cv::Mat depth = RenderDepth(camera, box);
  const Eigen::Vector3d centre(0.30, 0.005, 0.05);
  for (double jaw_deg : {0.0, 30.0, 60.0, 90.0, -45.0}) {
    const Eigen::Vector3d dir(std::cos(jaw_deg * kDeg), std::sin(jaw_deg * kDeg), 0.0);
    ImageGrasp g;
    g.p1_px = Project(camera, centre - 0.015 * dir);
    g.p2_px = Project(camera, centre + 0.015 * dir);
    absl::StatusOr<BaseGrasp> out = Pix2Base(camera, depth, g);
    ASSERT_THAT(out, IsOk());
    EXPECT_EQ(out->height_source, HeightSource::kDepth);
    EXPECT_GT(out->depth_samples, 20);
    EXPECT_NEAR(out->top_height_m, 0.05, 1e-3);
    EXPECT_LT((out->p_BTop - centre).norm(), 1e-3) << out->p_BTop.transpose();
    // Fingertip: top - 0.02 insertion.
    EXPECT_NEAR(out->p_BG.z(), 0.03, 1e-3);
    EXPECT_NEAR(out->p_BG.x(), centre.x(), 1e-3);
    EXPECT_NEAR(out->p_BG.y(), centre.y(), 1e-3);
    // Jaw yaw: TopDownRotation's jaw axis (-sin yaw, cos yaw) is the jaw direction.
    EXPECT_NEAR(std::abs(Fold(out->yaw_rad - Fold(jaw_deg * kDeg - kPi / 2))), 0.0, 0.5 * kDeg)
        << "jaw " << jaw_deg << " yaw " << out->yaw_rad;
    EXPECT_NEAR(out->width_m, 0.03, 1e-3);
  }
}

TEST_P(Pix2BaseTiltTest, WithoutDepthUsesTheGivenObjectHeight) {
  const CameraModel camera = TiltedCamera(GetParam() * kDeg);
  const Eigen::Vector3d top(0.33, -0.06, 0.04);
  ImageGrasp g;
  g.p1_px = Project(camera, top - Eigen::Vector3d(0, 0.02, 0));
  g.p2_px = Project(camera, top + Eigen::Vector3d(0, 0.02, 0));
  absl::StatusOr<BaseGrasp> out = Pix2Base(camera, cv::Mat(), g, {}, 0.04);
  ASSERT_THAT(out, IsOk());
  EXPECT_EQ(out->height_source, HeightSource::kAssumedObjectHeight);
  EXPECT_LT((out->p_BTop - top).norm(), 1e-3);
  EXPECT_NEAR(out->p_BG.z(), 0.02, 1e-9);
  EXPECT_NEAR(out->width_m, 0.04, 1e-3);
  // Jaws along base y: yaw 0.
  EXPECT_NEAR(std::abs(Fold(out->yaw_rad)), 0.0, 0.5 * kDeg);
}

INSTANTIATE_TEST_SUITE_P(Tilts, Pix2BaseTiltTest, ::testing::Values(0.0, 5.0, 10.0));

TEST(Pix2BaseTest, LowObjectKeepsTheFingertipClearOfTheTable) {
  const CameraModel camera = TiltedCamera(5 * kDeg);
  const Box box{{0.27, -0.03, 0.0}, {0.33, 0.03, 0.015}};
  const cv::Mat depth = RenderDepth(camera, box);
  ImageGrasp g;
  g.p1_px = Project(camera, {0.30, -0.02, 0.015});
  g.p2_px = Project(camera, {0.30, 0.02, 0.015});
  absl::StatusOr<BaseGrasp> out = Pix2Base(camera, depth, g);
  ASSERT_THAT(out, IsOk());
  EXPECT_NEAR(out->top_height_m, 0.015, 1e-3);
  // 0.015 - 0.02 would be below the fingertip floor.
  EXPECT_NEAR(out->p_BG.z(), Pix2BaseOptions{}.min_fingertip_height_m, 1e-9);
}

TEST(Pix2BaseTest, HeightIsRobustToMissingAndNoisyDepth) {
  const CameraModel camera = TiltedCamera(10 * kDeg);
  const Box box{{0.26, -0.04, 0.0}, {0.34, 0.04, 0.06}};
  cv::Mat depth = RenderDepth(camera, box);
  // 30% invalid pixels, the rest with 1 mm noise.
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::normal_distribution<float> noise(0.f, 0.001f);
  for (int v = 0; v < depth.rows; ++v) {
    for (int c = 0; c < depth.cols; ++c) {
      float& z = depth.at<float>(v, c);
      z = u(rng) < 0.3f ? std::numeric_limits<float>::quiet_NaN() : z + noise(rng);
    }
  }
  ImageGrasp g;
  g.p1_px = Project(camera, {0.27, 0.0, 0.06});
  g.p2_px = Project(camera, {0.33, 0.0, 0.06});
  absl::StatusOr<BaseGrasp> out = Pix2Base(camera, depth, g);
  ASSERT_THAT(out, IsOk());
  EXPECT_NEAR(out->top_height_m, 0.06, 3e-3);
  EXPECT_NEAR(out->p_BG.z(), 0.04, 3e-3);
}

TEST(Pix2BaseTest, AcceptsSixteenBitMillimetreDepth) {
  const CameraModel camera = TiltedCamera(0.0);
  const Box box{{0.26, -0.04, 0.0}, {0.34, 0.04, 0.05}};
  cv::Mat depth_m = RenderDepth(camera, box);
  cv::Mat depth_mm;
  depth_m.convertTo(depth_mm, CV_16UC1, 1000.0);
  depth_mm(cv::Rect(318, 238, 4, 4)).setTo(0);  // a hole in the middle
  ImageGrasp g;
  g.p1_px = Project(camera, {0.28, 0.0, 0.05});
  g.p2_px = Project(camera, {0.32, 0.0, 0.05});
  absl::StatusOr<BaseGrasp> out = Pix2Base(camera, depth_mm, g);
  ASSERT_THAT(out, IsOk());
  EXPECT_EQ(out->height_source, HeightSource::kDepth);
  EXPECT_NEAR(out->top_height_m, 0.05, 1.5e-3);  // millimetre quantisation
}

TEST(Pix2BaseTest, AllInvalidDepthFallsBackToTheAssumedHeight) {
  const CameraModel camera = TiltedCamera(0.0);
  cv::Mat depth(480, 640, CV_32FC1, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  ImageGrasp g;
  g.p1_px = {300, 240};
  g.p2_px = {340, 240};
  Pix2BaseOptions options;
  options.fallback_object_height_m = 0.05;
  absl::StatusOr<BaseGrasp> out = Pix2Base(camera, depth, g, options);
  ASSERT_THAT(out, IsOk());
  EXPECT_EQ(out->height_source, HeightSource::kAssumedObjectHeight);
  EXPECT_NEAR(out->top_height_m, 0.05, 1e-12);
  EXPECT_NEAR(out->p_BG.z(), 0.03, 1e-12);
}

TEST(Pix2BaseTest, DecisionBecomesAGraspPlaceCommand) {
  const CameraModel camera = TiltedCamera(5 * kDeg);
  const Box box{{0.26, -0.04, 0.0}, {0.34, 0.05, 0.05}};
  const cv::Mat depth = RenderDepth(camera, box);
  GraspDecision decision;
  decision.grasp.p1_px = Project(camera, {0.30, -0.02, 0.05});
  decision.grasp.p2_px = Project(camera, {0.30, 0.02, 0.05});
  decision.category = Category::kBlocks;
  BaseGrasp base;
  absl::StatusOr<GraspPlaceCommand> cmd =
      GraspPlaceCommandFromDecision(decision, camera, depth, {}, std::nullopt, &base);
  ASSERT_THAT(cmd, IsOk());
  EXPECT_EQ(cmd->zone, "blocks");
  EXPECT_NEAR(cmd->width_m, 0.04, 1e-3);  // measured: the decision has no width
  EXPECT_LT((cmd->p_BG - Eigen::Vector3d(0.30, 0.0, 0.03)).norm(), 1e-3);
  EXPECT_EQ(cmd->p_BG, base.p_BG);
  EXPECT_NEAR(std::abs(Fold(cmd->yaw_rad)), 0.0, 0.5 * kDeg);
  decision.width_m = 0.045;
  decision.zone = "tools";
  cmd = GraspPlaceCommandFromDecision(decision, camera, depth);
  ASSERT_THAT(cmd, IsOk());
  EXPECT_EQ(cmd->zone, "tools");
  EXPECT_EQ(cmd->width_m, 0.045);
  decision.zone.clear();
  decision.category = Category::kUnknown;
  EXPECT_THAT(GraspPlaceCommandFromDecision(decision, camera, depth),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("zone")));
}

TEST(Pix2BaseTest, RejectsBadInputsNamingTheField) {
  const CameraModel camera = TiltedCamera(0.0);
  const cv::Mat depth(480, 640, CV_32FC1, cv::Scalar(0.6f));
  ImageGrasp g;
  g.p1_px = {300, 240};
  g.p2_px = {340, 240};
  ASSERT_THAT(Pix2Base(camera, depth, g), IsOk());

  ImageGrasp off = g;
  off.p1_px = {-1, 240};
  EXPECT_THAT(Pix2Base(camera, depth, off),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("grasp.p1_px")));
  off = g;
  off.p2_px = {100, 480};
  EXPECT_THAT(Pix2Base(camera, depth, off),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("grasp.p2_px")));
  off = g;
  off.p2_px.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(Pix2Base(camera, depth, off), StatusIs(absl::StatusCode::kInvalidArgument,
                                                     HasSubstr("grasp.p2_px must be finite")));
  off = g;
  off.p2_px = off.p1_px;
  EXPECT_THAT(Pix2Base(camera, depth, off),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("coincide")));

  EXPECT_THAT(Pix2Base(camera, cv::Mat(480, 640, CV_8UC1, cv::Scalar(60)), g),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth must be CV_32FC1")));
  EXPECT_THAT(Pix2Base(camera, cv::Mat(240, 320, CV_32FC1, cv::Scalar(0.6f)), g),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth is 320x240")));

  CameraModel bad = camera;
  bad.X_BC.translation().x() = std::numeric_limits<double>::infinity();
  EXPECT_THAT(Pix2Base(bad, depth, g),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("camera.X_BC")));
  bad = camera;
  bad.intrinsics.fx_px = 0.0;
  EXPECT_THAT(Pix2Base(bad, depth, g),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fx_px")));
  // A camera looking up never sees the table.
  bad = camera;
  bad.X_BC = LookAt({0.3, 0, 0.6}, {0.3, 0, 1.2}, {0, -1, 0});
  EXPECT_THAT(Pix2Base(bad, cv::Mat(), g),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("never meets")));

  Pix2BaseOptions options;
  options.top_surface.height_percentile = 1.5;
  EXPECT_THAT(Pix2Base(camera, depth, g, options),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("height_percentile")));
  EXPECT_THAT(Pix2Base(camera, cv::Mat(), g, {}, -0.01),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("object_height_m")));
  EXPECT_THAT(PixelDepthToBase(camera, {10, 10}, std::numeric_limits<double>::quiet_NaN()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth")));
  EXPECT_THAT(ImageAngleToBaseYaw(camera, {10, 10}, std::numeric_limits<double>::infinity()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("theta_rad")));
}

// A box with its long axis along base x: the footprint centre and axis come back in B.
TEST_P(Pix2BaseTiltTest, FootprintCentreAndAxisComeBackInTheBaseFrame) {
  const CameraModel camera = TiltedCamera(GetParam() * kDeg);
  const Box box{{0.26, -0.03, 0.0}, {0.38, 0.01, 0.02}};
  const cv::Mat depth = RenderDepth(camera, box);
  const Eigen::Vector3d centre(0.32, -0.01, 0.02);
  for (double axis_B : {0.0, 0.4, -1.1, kPi / 2}) {
    SCOPED_TRACE(axis_B);
    // The image direction of the base axis through the centre on the top plane.
    const Eigen::Vector3d a(std::cos(axis_B), std::sin(axis_B), 0.0);
    const Eigen::Vector2d duv =
        Project(camera, centre + 0.01 * a) - Project(camera, centre - 0.01 * a);
    ImageFootprint f;
    f.centroid_px = Project(camera, centre);
    f.principal_angle_rad = std::atan2(duv.y(), duv.x());
    f.length_m = 0.12;
    f.width_m = 0.04;
    absl::StatusOr<BaseFootprint> b = FootprintToBase(camera, depth, f, 0.05);
    ASSERT_THAT(b, IsOk());
    // The depth at the centroid (0.02 m) is used, not the 0.05 m fallback.
    EXPECT_LT((b->p_BCenter_xy - centre.head<2>()).norm(), 1e-3);
    EXPECT_LT(std::abs(Fold(b->axis_angle_rad - axis_B)), 0.5 * kDeg);
    EXPECT_DOUBLE_EQ(b->length_m, 0.12);
    EXPECT_DOUBLE_EQ(b->width_m, 0.04);
  }
  // Without depth the centroid's ray meets the given top height.
  ImageFootprint f;
  f.centroid_px = Project(camera, Eigen::Vector3d(0.30, 0.05, 0.03));
  absl::StatusOr<BaseFootprint> b = FootprintToBase(camera, cv::Mat(), f, 0.03);
  ASSERT_THAT(b, IsOk());
  EXPECT_LT((b->p_BCenter_xy - Eigen::Vector2d(0.30, 0.05)).norm(), 1e-6);
}

TEST(Pix2BaseTest, FootprintWhoseCentroidSeesTheTableUsesTheTopHeight) {
  // A tilted camera, the centroid pixel off the box (on the table): the grasp's top height is
  // used, so the point is where that ray meets z = top.
  const CameraModel camera = TiltedCamera(10.0 * kDeg);
  const Box box{{0.26, -0.03, 0.0}, {0.30, 0.01, 0.03}};
  const cv::Mat depth = RenderDepth(camera, box);
  const Eigen::Vector3d p(0.34, 0.05, 0.03);
  ImageFootprint f;
  f.centroid_px = Project(camera, p);
  absl::StatusOr<BaseFootprint> b = FootprintToBase(camera, depth, f, 0.03);
  ASSERT_THAT(b, IsOk());
  EXPECT_LT((b->p_BCenter_xy - p.head<2>()).norm(), 1e-6);
}

TEST(Pix2BaseTest, FootprintRejectsBadFieldsNamingThem) {
  const CameraModel camera = TiltedCamera(0.0);
  const cv::Mat depth(480, 640, CV_32FC1, cv::Scalar(0.6f));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  ImageFootprint f;
  f.centroid_px = {320, 240};
  ASSERT_THAT(FootprintToBase(camera, depth, f, 0.02), IsOk());
  ImageFootprint bad = f;
  bad.centroid_px.x() = nan;
  EXPECT_THAT(FootprintToBase(camera, depth, bad, 0.02),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("target_footprint.centroid_px must be finite")));
  bad = f;
  bad.centroid_px = {640, 10};
  EXPECT_THAT(FootprintToBase(camera, depth, bad, 0.02),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("target_footprint.centroid_px (640.00, 10.00) is outside")));
  bad = f;
  bad.principal_angle_rad = std::numeric_limits<double>::infinity();
  EXPECT_THAT(FootprintToBase(camera, depth, bad, 0.02),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("target_footprint.principal_angle_rad")));
  bad = f;
  bad.length_m = -0.01;
  EXPECT_THAT(FootprintToBase(camera, depth, bad, 0.02),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("target_footprint.length_m")));
  bad = f;
  bad.width_m = nan;
  EXPECT_THAT(FootprintToBase(camera, depth, bad, 0.02),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("target_footprint.width_m")));

  // Through GraspPlaceCommandFromDecision: the footprint error passes through; a good one
  // fills the command's object.
  GraspDecision d;
  d.grasp.p1_px = {300, 240};
  d.grasp.p2_px = {340, 240};
  d.zone = "tools";
  EXPECT_THAT(GraspPlaceCommandFromDecision(d, camera, depth, {}, std::nullopt, nullptr, bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("target_footprint.width_m")));
  absl::StatusOr<GraspPlaceCommand> cmd =
      GraspPlaceCommandFromDecision(d, camera, depth, {}, std::nullopt, nullptr, f);
  ASSERT_THAT(cmd, IsOk());
  ASSERT_TRUE(cmd->object.has_value());
  EXPECT_LT((cmd->object->p_BCenter_xy - cmd->p_BG.head<2>()).norm(), 1e-3);
  absl::StatusOr<GraspPlaceCommand> without = GraspPlaceCommandFromDecision(d, camera, depth);
  ASSERT_THAT(without, IsOk());
  EXPECT_FALSE(without->object.has_value());
}

}  // namespace
}  // namespace clasp::controller
