#include "services/common/vlm/image_data_url.h"

#include <vector>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::vlm {

std::string PngDataUrl(const cv::Mat& rgb) {
  std::vector<uchar> png;
  if (!rgb.empty()) {
    // OpenCV encodes BGR.
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imencode(".png", bgr, png);
  }
  return absl::StrCat(
      "data:image/png;base64,",
      absl::Base64Escape(absl::string_view(reinterpret_cast<const char*>(png.data()), png.size())));
}

}  // namespace clasp::vlm
