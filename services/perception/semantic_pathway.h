#pragma once
// Semantic pathway: a fixed-length global descriptor of the image and a compact textual
// scene summary, both for the reasoner (the summary goes into a VLM prompt).

#include <string>
#include <vector>

#include "opencv2/core.hpp"
#include "services/common/scene.h"

namespace clasp::perception {

// Descriptor layout: the image (CV_8UC3 RGB) is resized to 64x64 and cut into a 4x4 grid;
// each cell gives 6 saturation-weighted hue bins, a grey share, the mean value and the edge
// density (share of pixels with a Sobel gradient above 40), 9 floats, so 144 in all, each in
// [0, 1]. Returns an empty vector for an empty image.
inline constexpr int kGlobalDescriptorSize = 4 * 4 * 9;
std::vector<float> GlobalDescriptor(const cv::Mat& rgb);

// Cosine similarity of two descriptors (1 = identical); 0 if either is empty or sizes differ.
double DescriptorSimilarity(const std::vector<float>& a, const std::vector<float>& b);

// One line per object, positions in the base frame in centimetres, e.g.
//   "Scene: 2 objects (base frame, cm; x forward, y left).
//    #1 duck p=0.91 (toys) at x=30.1 y=-5.2, 8.0x6.1 cm, 6.0 cm tall, yellow, axis 12 deg
//    Zones: toys at x=56.0 y=20.0 (16x12 cm); ..."
std::string SceneSummary(const Scene& scene);

}  // namespace clasp::perception
