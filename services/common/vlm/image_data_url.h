#pragma once
// Images in the form chat-completions APIs take them: a PNG data URL inside an "image_url"
// content part.

#include <string>

#include "opencv2/core.hpp"

namespace clasp::vlm {

// `rgb` (CV_8UC3, RGB order) as "data:image/png;base64,...". An empty image gives an empty
// PNG payload ("data:image/png;base64,").
std::string PngDataUrl(const cv::Mat& rgb);

}  // namespace clasp::vlm
