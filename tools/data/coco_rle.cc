#include "tools/data/coco_rle.h"

#include "absl/strings/str_cat.h"
#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::data {

CocoRle EncodeRle(const cv::Mat& mask) {
  CocoRle rle;
  rle.height_px = mask.rows;
  rle.width_px = mask.cols;
  if (mask.empty()) return rle;
  // Column-major: walk x outer, y inner; runs alternate zeros, ones, starting with zeros.
  bool inside = false;
  std::int64_t run = 0;
  for (int x = 0; x < mask.cols; ++x) {
    for (int y = 0; y < mask.rows; ++y) {
      const bool v = mask.at<std::uint8_t>(y, x) != 0;
      if (v != inside) {
        rle.counts.push_back(run);
        run = 0;
        inside = v;
      }
      ++run;
    }
  }
  rle.counts.push_back(run);
  return rle;
}

absl::StatusOr<cv::Mat> DecodeRle(const CocoRle& rle) {
  if (rle.height_px < 0 || rle.width_px < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("size [", rle.height_px, ", ", rle.width_px, "] is negative"));
  }
  const std::int64_t total = static_cast<std::int64_t>(rle.height_px) * rle.width_px;
  std::int64_t sum = 0;
  for (const std::int64_t c : rle.counts) {
    if (c < 0) return absl::InvalidArgumentError(absl::StrCat("counts has a negative run ", c));
    sum += c;
  }
  if (sum != total) {
    return absl::InvalidArgumentError(absl::StrCat("counts sum to ", sum, ", not h * w = ", total));
  }
  cv::Mat mask = cv::Mat::zeros(rle.height_px, rle.width_px, CV_8UC1);
  std::int64_t at = 0;
  for (size_t i = 0; i < rle.counts.size(); ++i) {
    if (i % 2 == 1) {
      for (std::int64_t k = at; k < at + rle.counts[i]; ++k) {
        mask.at<std::uint8_t>(static_cast<int>(k % rle.height_px),
                              static_cast<int>(k / rle.height_px)) = 255;
      }
    }
    at += rle.counts[i];
  }
  return mask;
}

std::int64_t RleArea(const CocoRle& rle) {
  std::int64_t area = 0;
  for (size_t i = 1; i < rle.counts.size(); i += 2) area += rle.counts[i];
  return area;
}

std::array<double, 4> MaskBox(const cv::Mat& mask) {
  if (mask.empty() || cv::countNonZero(mask) == 0) return {0.0, 0.0, 0.0, 0.0};
  const cv::Rect r = cv::boundingRect(mask);
  return {static_cast<double>(r.x), static_cast<double>(r.y), static_cast<double>(r.width),
          static_cast<double>(r.height)};
}

}  // namespace clasp::data
