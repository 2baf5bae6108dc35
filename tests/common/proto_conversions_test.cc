#include "services/common/grpc/proto_conversions.h"

#include <cmath>
#include <limits>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "tests/status_matchers.h"

namespace clasp {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

cv::Mat TestImage(int w, int h) {
  cv::Mat img(h, w, CV_8UC3);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) img.at<cv::Vec3b>(r, c) = cv::Vec3b(r * 7 % 256, c * 3 % 256, 42);
  }
  return img;
}

bool Equal(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0.0;
}

TEST(ImageConversionTest, PngRoundTripIsLossless) {
  const cv::Mat img = TestImage(37, 21);
  auto proto = ToProtoImage(img);
  ASSERT_TRUE(proto.ok());
  EXPECT_EQ(proto->encoding(), v1::IMAGE_ENCODING_PNG);
  auto back = FromProtoColorImage(*proto, "rgb");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(Equal(img, *back));
}

TEST(ImageConversionTest, RawRoundTripIsLossless) {
  const cv::Mat img = TestImage(16, 9);
  auto proto = ToProtoImage(img, /*raw=*/true);
  ASSERT_TRUE(proto.ok());
  EXPECT_EQ(proto->encoding(), v1::IMAGE_ENCODING_RGB8);
  auto back = FromProtoColorImage(*proto, "rgb");
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(Equal(img, *back));
}

TEST(ImageConversionTest, RawWithWrongByteCountIsRejected) {
  auto proto = ToProtoImage(TestImage(16, 9), true);
  ASSERT_TRUE(proto.ok());
  proto->set_width_px(17);
  EXPECT_THAT(FromProtoColorImage(*proto, "frame.rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame.rgb")));
}

TEST(ImageConversionTest, BadSizesAreRejected) {
  v1::Image img;
  img.set_encoding(v1::IMAGE_ENCODING_RGB8);
  img.set_width_px(0);
  img.set_height_px(4);
  EXPECT_THAT(FromProtoColorImage(img, "rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("size")));
  img.set_width_px(5000);
  EXPECT_THAT(FromProtoColorImage(img, "rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("4096")));
}

TEST(ImageConversionTest, DeclaredSizeMustMatchPng) {
  auto proto = ToProtoImage(TestImage(20, 10));
  ASSERT_TRUE(proto.ok());
  proto->set_width_px(21);
  EXPECT_THAT(FromProtoColorImage(*proto, "rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("declared size")));
}

TEST(ImageConversionTest, GarbageAndUnknownEncodingsAreRejected) {
  v1::Image img;
  img.set_encoding(v1::IMAGE_ENCODING_PNG);
  img.set_data("not a png");
  EXPECT_THAT(FromProtoColorImage(img, "rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("decode")));
  img.set_encoding(v1::IMAGE_ENCODING_UNSPECIFIED);
  EXPECT_THAT(FromProtoColorImage(img, "rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("encoding")));
  img.set_encoding(v1::IMAGE_ENCODING_PNG);
  img.clear_data();
  EXPECT_THAT(FromProtoColorImage(img, "rgb"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("empty")));
}

TEST(DepthConversionTest, Float32RoundTripKeepsNaN) {
  cv::Mat depth(5, 7, CV_32FC1, cv::Scalar(0.75f));
  depth.at<float>(2, 3) = std::numeric_limits<float>::quiet_NaN();
  auto back = FromProtoDepth(ToProtoDepth(depth), "depth");
  ASSERT_TRUE(back.ok());
  EXPECT_FLOAT_EQ(back->at<float>(0, 0), 0.75f);
  EXPECT_TRUE(std::isnan(back->at<float>(2, 3)));
}

TEST(DepthConversionTest, MillimetresAreConvertedAndZeroIsInvalid) {
  cv::Mat mm(2, 2, CV_16UC1, cv::Scalar(1234));
  mm.at<uint16_t>(1, 1) = 0;
  v1::Image img;
  img.set_width_px(2);
  img.set_height_px(2);
  img.set_encoding(v1::IMAGE_ENCODING_UINT16);
  img.set_data(reinterpret_cast<const char*>(mm.data), 8);
  auto back = FromProtoDepth(img, "depth");
  ASSERT_TRUE(back.ok());
  EXPECT_NEAR(back->at<float>(0, 0), 1.234f, 1e-6);
  EXPECT_TRUE(std::isnan(back->at<float>(1, 1)));
}

TEST(RleTest, RoundTripAndCocoConvention) {
  cv::Mat mask(4, 3, CV_8UC1, cv::Scalar(0));
  mask.at<uchar>(0, 0) = 255;  // first pixel set: counts start with an empty zero run
  mask.at<uchar>(1, 2) = 255;
  const v1::RleMask rle = ToProtoRle(mask);
  ASSERT_EQ(rle.size_size(), 2);
  EXPECT_EQ(rle.size(0), 4);  // [h, w]
  EXPECT_EQ(rle.size(1), 3);
  ASSERT_GE(rle.counts_size(), 2);
  EXPECT_EQ(rle.counts(0), 0);
  EXPECT_EQ(rle.counts(1), 1);
  // Column-major: (row 1, col 2) is linear index 2 * 4 + 1 = 9.
  EXPECT_EQ(rle.counts(2), 8);
  auto back = FromProtoRle(rle, "mask");
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(Equal(mask, *back));
}

TEST(RleTest, OverrunIsRejected) {
  v1::RleMask rle;
  rle.add_size(2);
  rle.add_size(2);
  rle.add_counts(3);
  rle.add_counts(5);
  EXPECT_THAT(FromProtoRle(rle, "objects[0].mask"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("objects[0].mask")));
}

TEST(PoseConversionTest, RoundTrip) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  X.translation() = Eigen::Vector3d(0.1, -0.2, 0.3);
  auto back = FromProtoPose(ToProtoPose(X), "pose");
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(back->isApprox(X, 1e-12));
}

TEST(PoseConversionTest, ZeroQuaternionIsRejected) {
  v1::Pose p;
  p.mutable_orientation()->set_w(0.0);
  EXPECT_THAT(FromProtoPose(p, "x_base_camera"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("x_base_camera.orientation")));
}

TEST(CameraConversionTest, ZeroFocalLengthIsRejected) {
  CameraModel cam;
  cam.intrinsics = IntrinsicsFromFov(64, 64, 1.0);
  v1::CameraInfo info = ToProtoCamera(cam);
  auto back = FromProtoCamera(info, "camera");
  ASSERT_TRUE(back.ok());
  EXPECT_DOUBLE_EQ(back->intrinsics.fx_px, cam.intrinsics.fx_px);
  info.mutable_intrinsics()->set_fx_px(0.0);
  EXPECT_THAT(FromProtoCamera(info, "camera"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("camera.intrinsics.fx_px")));
}

TEST(FrameConversionTest, MismatchedDepthSizeIsRejected) {
  CameraModel cam;
  cam.intrinsics = IntrinsicsFromFov(8, 8, 1.0);
  auto frame = ToProtoFrame(TestImage(8, 8), cv::Mat(4, 4, CV_32FC1, cv::Scalar(1.0f)), cam);
  ASSERT_TRUE(frame.ok());
  EXPECT_THAT(FromProtoFrame(*frame, "frame"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame.depth")));
}

// Issue 18: frames travel raw by default; PNG/JPEG on request; every encoding stays validated.
TEST(FrameEncodingTest, UnspecifiedIsRawAndEachKindTakesOnlyItsEncodings) {
  auto raw = FrameEncodingFrom(v1::IMAGE_ENCODING_UNSPECIFIED, v1::IMAGE_ENCODING_UNSPECIFIED,
                               "rgb_encoding", "depth_encoding");
  ASSERT_TRUE(raw.ok());
  EXPECT_EQ(raw->rgb, v1::IMAGE_ENCODING_RGB8);
  EXPECT_EQ(raw->depth, v1::IMAGE_ENCODING_FLOAT32);
  auto png = FrameEncodingFrom(v1::IMAGE_ENCODING_JPEG, v1::IMAGE_ENCODING_UINT16, "rgb_encoding",
                               "depth_encoding");
  ASSERT_TRUE(png.ok());
  EXPECT_EQ(png->rgb, v1::IMAGE_ENCODING_JPEG);
  EXPECT_EQ(png->depth, v1::IMAGE_ENCODING_UINT16);
  EXPECT_THAT(FrameEncodingFrom(v1::IMAGE_ENCODING_FLOAT32, v1::IMAGE_ENCODING_UNSPECIFIED,
                                "req.rgb_encoding", "req.depth_encoding"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("req.rgb_encoding: unsupported encoding IMAGE_ENCODING_FLOAT32")));
  EXPECT_THAT(FrameEncodingFrom(v1::IMAGE_ENCODING_UNSPECIFIED, v1::IMAGE_ENCODING_JPEG,
                                "req.rgb_encoding", "req.depth_encoding"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("req.depth_encoding")));
  EXPECT_THAT(FrameEncodingFrom(static_cast<v1::ImageEncoding>(99), v1::IMAGE_ENCODING_UNSPECIFIED,
                                "req.rgb_encoding", "req.depth_encoding"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("req.rgb_encoding: unsupported encoding 99")));
}

TEST(FrameEncodingTest, EveryColourEncodingDecodesToTheSameImage) {
  const cv::Mat img = TestImage(33, 17);
  for (v1::ImageEncoding e : {v1::IMAGE_ENCODING_RGB8, v1::IMAGE_ENCODING_PNG}) {
    v1::Image proto;
    ASSERT_TRUE(SetProtoColorImage(img, e, &proto).ok());
    EXPECT_EQ(proto.encoding(), e);
    auto back = FromProtoColorImage(proto, "rgb");
    ASSERT_TRUE(back.ok());
    EXPECT_TRUE(Equal(img, *back)) << v1::ImageEncoding_Name(e);
  }
  v1::Image jpeg;
  ASSERT_TRUE(SetProtoColorImage(img, v1::IMAGE_ENCODING_JPEG, &jpeg).ok());
  auto back = FromProtoColorImage(jpeg, "rgb");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->size(), img.size());
  EXPECT_LT(cv::norm(img, *back, cv::NORM_L1) / img.total() / 3.0, 12.0);  // lossy, close
  EXPECT_THAT(SetProtoColorImage(img, v1::IMAGE_ENCODING_FLOAT32, &jpeg),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("rgb")));
}

TEST(FrameEncodingTest, DepthInMillimetresRoundTripsWithinHalfAMillimetre) {
  cv::Mat depth(6, 5, CV_32FC1, cv::Scalar(0.7504f));
  depth.at<float>(1, 2) = std::numeric_limits<float>::quiet_NaN();
  depth.at<float>(3, 4) = -1.0f;
  for (v1::ImageEncoding e : {v1::IMAGE_ENCODING_UINT16, v1::IMAGE_ENCODING_PNG}) {
    v1::Image proto;
    ASSERT_TRUE(SetProtoDepth(depth, e, &proto).ok());
    EXPECT_EQ(proto.encoding(), e);
    auto back = FromProtoDepth(proto, "depth");
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_NEAR(back->at<float>(0, 0), 0.7504f, 0.0005f) << v1::ImageEncoding_Name(e);
    EXPECT_TRUE(std::isnan(back->at<float>(1, 2)));
    EXPECT_TRUE(std::isnan(back->at<float>(3, 4)));
  }
  v1::Image proto;
  EXPECT_THAT(SetProtoDepth(depth, v1::IMAGE_ENCODING_JPEG, &proto),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("depth")));
}

TEST(FrameEncodingTest, ReusedMessageIsOverwrittenNotAppended) {
  CameraModel cam;
  cam.intrinsics = IntrinsicsFromFov(8, 8, 1.0);
  v1::Frame frame;
  ASSERT_TRUE(SetProtoFrame(TestImage(8, 8), cv::Mat(8, 8, CV_32FC1, cv::Scalar(1.0f)), cam,
                            FrameEncoding{}, &frame)
                  .ok());
  ASSERT_TRUE(SetProtoFrame(TestImage(8, 8), cv::Mat(8, 8, CV_32FC1, cv::Scalar(2.0f)), cam,
                            FrameEncoding{}, &frame)
                  .ok());
  EXPECT_EQ(frame.rgb().data().size(), 8u * 8u * 3u);
  EXPECT_EQ(frame.depth().data().size(), 8u * 8u * 4u);
  auto back = FromProtoFrame(frame, "frame");
  ASSERT_TRUE(back.ok());
  EXPECT_FLOAT_EQ(back->depth.at<float>(7, 7), 2.0f);
  // A raw frame whose byte count does not match its size names the field.
  frame.mutable_depth()->mutable_data()->resize(10);
  EXPECT_THAT(FromProtoFrame(frame, "frame"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("frame.depth: data has 10 bytes, expected 256")));
  frame.mutable_rgb()->set_encoding(v1::IMAGE_ENCODING_INT32);
  EXPECT_THAT(FromProtoFrame(frame, "frame"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame.rgb")));
}

TEST(SceneConversionTest, WithoutTheFrameCarriesResultsOnly) {
  Scene scene;
  scene.rgb = TestImage(8, 8);
  scene.depth = cv::Mat(8, 8, CV_32FC1, cv::Scalar(1.0f));
  scene.camera.intrinsics = IntrinsicsFromFov(8, 8, 1.0);
  scene.summary = "one block";
  auto with = ToProtoScene(scene);
  auto without = ToProtoScene(scene, FrameEncoding{}, /*include_frame=*/false);
  ASSERT_TRUE(with.ok() && without.ok());
  EXPECT_TRUE(with->has_frame());
  EXPECT_EQ(with->frame().rgb().encoding(), v1::IMAGE_ENCODING_RGB8);
  EXPECT_FALSE(without->has_frame());
  EXPECT_EQ(without->summary(), "one block");
}

TEST(DecisionConversionTest, RoundTripAndNaNRejected) {
  GraspDecision d;
  d.target_id = 3;
  d.target_class = ObjectClass::kHammer;
  d.grasp.p1_px = {10, 20};
  d.grasp.p2_px = {14, 26};
  d.width_m = 0.03;
  d.category = Category::kTools;
  d.zone = "tools";
  d.source = DecisionSource::kAnalytic;
  auto back = FromProtoDecision(ToProtoDecision(d), "decision");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->target_class, ObjectClass::kHammer);
  EXPECT_EQ(back->grasp.p2_px, d.grasp.p2_px);
  EXPECT_EQ(back->zone, "tools");
  v1::GraspDecision bad = ToProtoDecision(d);
  bad.mutable_grasp()->mutable_p1()->set_u_px(std::nan(""));
  EXPECT_THAT(FromProtoDecision(bad, "decision"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("decision.grasp")));
}

TEST(JointConversionTest, WrongCountAndNaNAreRejected) {
  google::protobuf::RepeatedField<double> q;
  for (int i = 0; i < 5; ++i) q.Add(0.0);
  EXPECT_THAT(FromProtoJoints(q, "command.position_rad"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("6 values")));
  q.Add(std::nan(""));
  EXPECT_THAT(FromProtoJoints(q, "command.position_rad"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("[5]")));
}

}  // namespace
}  // namespace clasp
