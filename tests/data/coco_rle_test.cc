// COCO RLE as pycocotools reads it: column-major, counts from the zeros, size [h, w].

#include "tools/data/coco_rle.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/core.hpp"
#include "tests/status_matchers.h"

namespace clasp::data {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

TEST(CocoRle, RunsAreColumnMajorAndStartWithZeros) {
  // 3 rows x 2 cols; column 0 = (1, 1, 0), column 1 = (0, 1, 1).
  cv::Mat m = cv::Mat::zeros(3, 2, CV_8UC1);
  m.at<uchar>(0, 0) = 1;
  m.at<uchar>(1, 0) = 1;
  m.at<uchar>(1, 1) = 1;
  m.at<uchar>(2, 1) = 1;
  const CocoRle rle = EncodeRle(m);
  EXPECT_EQ(rle.height_px, 3);
  EXPECT_EQ(rle.width_px, 2);
  // Column-major sequence 1 1 0 0 1 1: zero zeros first.
  EXPECT_THAT(rle.counts, ElementsAre(0, 2, 2, 2));
  EXPECT_EQ(RleArea(rle), 4);
  const auto box = MaskBox(m);
  EXPECT_THAT(box, ElementsAre(0.0, 0.0, 2.0, 3.0));
}

TEST(CocoRle, RoundTripsARandomMask) {
  cv::Mat m(37, 53, CV_8UC1);
  cv::RNG rng(7);
  rng.fill(m, cv::RNG::UNIFORM, 0, 2);
  const CocoRle rle = EncodeRle(m);
  const absl::StatusOr<cv::Mat> back = DecodeRle(rle);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(cv::countNonZero(*back != (m * 255)), 0);
  EXPECT_EQ(RleArea(rle), cv::countNonZero(m));
}

TEST(CocoRle, RejectsCountsThatDoNotCoverTheImage) {
  CocoRle rle;
  rle.height_px = 2;
  rle.width_px = 2;
  rle.counts = {1, 2};
  EXPECT_THAT(DecodeRle(rle).status(), clasp::testing::StatusIs(absl::StatusCode::kInvalidArgument,
                                                                HasSubstr("not h * w = 4")));
  rle.counts = {5, -1};
  EXPECT_THAT(DecodeRle(rle).status(),
              clasp::testing::StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("negative")));
}

}  // namespace
}  // namespace clasp::data
