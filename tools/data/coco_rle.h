#pragma once
// COCO run-length masks as COCO tools read them (pycocotools' uncompressed RLE): column-major
// runs over an h x w mask, `size` = [h, w], counts starting with the zeros (a first count of 0
// when the mask starts with a one). Pure OpenCV, for writing and validating datasets.

#include <array>
#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core/mat.hpp"

namespace clasp::data {

struct CocoRle {
  int height_px = 0;
  int width_px = 0;
  std::vector<std::int64_t> counts;
};

// The RLE of a CV_8UC1 mask (non-zero = inside). An empty Mat gives an empty RLE of size 0x0.
CocoRle EncodeRle(const cv::Mat& mask);

// The CV_8UC1 0/255 mask of `rle`. INVALID_ARGUMENT when the size is negative, a count is
// negative or the counts do not sum to h * w.
absl::StatusOr<cv::Mat> DecodeRle(const CocoRle& rle);

// Pixels inside (the sum of the odd-indexed counts).
std::int64_t RleArea(const CocoRle& rle);

// COCO box [x, y, w, h] in pixels of the non-zero pixels of `mask` (x, y the top-left corner of
// the top-left pixel, w, h whole pixels); all zero for an empty mask.
std::array<double, 4> MaskBox(const cv::Mat& mask);

}  // namespace clasp::data
