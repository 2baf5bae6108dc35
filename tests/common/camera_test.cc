#include "services/common/camera.h"

#include <cmath>
#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"

namespace clasp {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

TEST(CameraTest, ProjectAndBackProjectRoundTrip) {
  const PinholeIntrinsics k = IntrinsicsFromFov(640, 480, 1.0);
  const Eigen::Vector3d p_CP(0.12, -0.07, 0.9);
  const auto uv = ProjectToPixel(k, p_CP);
  ASSERT_TRUE(uv.has_value());
  const Eigen::Vector3d back = PixelToCamera(k, *uv, p_CP.z());
  EXPECT_LT((back - p_CP).norm(), 1e-12);
}

TEST(CameraTest, PointsBehindTheCameraDoNotProject) {
  const PinholeIntrinsics k = IntrinsicsFromFov(64, 64, 1.0);
  EXPECT_FALSE(ProjectToPixel(k, Eigen::Vector3d(0, 0, -1)).has_value());
}

TEST(CameraTest, RayHitsTablePlaneUnderTiltedCamera) {
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(128, 128, 1.2);
  // Camera 0.8 m above a point ahead of the base, tilted by ~8 degrees.
  camera.X_BC = LookAt({0.2, 0.0, 0.8}, {0.31, 0.0, 0.0}, {0.0, -1.0, 0.0});
  const Eigen::Vector3d p_BQ(0.35, 0.05, 0.0);
  const auto uv = ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * p_BQ);
  ASSERT_TRUE(uv.has_value());
  const auto hit = PixelRayToBasePlane(camera, *uv, 0.0);
  ASSERT_TRUE(hit.has_value());
  EXPECT_LT((*hit - p_BQ).norm(), 1e-9);
}

TEST(CameraTest, LookAtGivesARightHandedOpticalFrame) {
  const Eigen::Isometry3d X = LookAt({0, 0, 1}, {0, 0, 0}, {0, -1, 0});
  EXPECT_NEAR(X.linear().determinant(), 1.0, 1e-12);
  // Optical z points down at the table.
  EXPECT_NEAR(X.linear().col(2).z(), -1.0, 1e-12);
}

TEST(CameraTest, ValidateIntrinsicsNamesTheField) {
  PinholeIntrinsics k = IntrinsicsFromFov(128, 128, 1.0);
  EXPECT_TRUE(ValidateIntrinsics(k).ok());
  k.fx_px = 0.0;
  EXPECT_THAT(ValidateIntrinsics(k),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fx_px")));
  k = IntrinsicsFromFov(0, 128, 1.0);
  EXPECT_THAT(ValidateIntrinsics(k),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width_px")));
  k = IntrinsicsFromFov(128, 4097, 1.0);
  EXPECT_THAT(ValidateIntrinsics(k),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("height_px")));
}

}  // namespace
}  // namespace clasp
