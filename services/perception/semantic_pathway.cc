#include "services/perception/semantic_pathway.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"
#include "services/perception/target_resolver.h"

namespace clasp::perception {

std::vector<float> GlobalDescriptor(const cv::Mat& rgb) {
  if (rgb.empty()) return {};
  cv::Mat small, hsv, grey, gx, gy;
  cv::resize(rgb, small, cv::Size(64, 64), 0, 0, cv::INTER_AREA);
  cv::cvtColor(small, hsv, cv::COLOR_RGB2HSV_FULL);
  cv::cvtColor(small, grey, cv::COLOR_RGB2GRAY);
  cv::Sobel(grey, gx, CV_16S, 1, 0);
  cv::Sobel(grey, gy, CV_16S, 0, 1);
  std::vector<float> d(kGlobalDescriptorSize, 0.0f);
  constexpr int kCell = 16;
  for (int cy = 0; cy < 4; ++cy) {
    for (int cx = 0; cx < 4; ++cx) {
      float* out = &d[(cy * 4 + cx) * 9];
      for (int v = cy * kCell; v < (cy + 1) * kCell; ++v) {
        for (int u = cx * kCell; u < (cx + 1) * kCell; ++u) {
          const cv::Vec3b c = hsv.at<cv::Vec3b>(v, u);
          const float s = c[1] / 255.0f;
          if (s < 0.18f) {
            out[6] += 1.0f;
          } else {
            out[c[0] * 6 / 256] += s;
          }
          out[7] += c[2] / 255.0f;
          const int g = std::abs(gx.at<short>(v, u)) + std::abs(gy.at<short>(v, u));
          out[8] += g > 40 ? 1.0f : 0.0f;
        }
      }
      for (int i = 0; i < 9; ++i) out[i] /= kCell * kCell;
    }
  }
  return d;
}

double DescriptorSimilarity(const std::vector<float>& a, const std::vector<float>& b) {
  if (a.empty() || a.size() != b.size()) return 0.0;
  double ab = 0, aa = 0, bb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ab += a[i] * b[i];
    aa += a[i] * a[i];
    bb += b[i] * b[i];
  }
  return aa > 0 && bb > 0 ? ab / std::sqrt(aa * bb) : 0.0;
}

std::string SceneSummary(const Scene& scene) {
  std::string s = absl::StrFormat("Scene: %d object%s (base frame, cm; x forward, y left).\n",
                                  scene.objects.size(), scene.objects.size() == 1 ? "" : "s");
  for (const auto& o : scene.objects) {
    absl::StrAppendFormat(&s, "#%d %s p=%.2f (%s) at x=%.1f y=%.1f, %.1fx%.1f cm, %.1f cm tall",
                          o.id, ObjectClassName(o.best_class), o.best_score,
                          CategoryName(CategoryOf(o.best_class)), 100 * o.p_BCentroid.x(),
                          100 * o.p_BCentroid.y(), 100 * o.length_m, 100 * o.width_m,
                          100 * o.height_m);
    if (!o.dominant_colours_rgb.empty()) {
      absl::StrAppend(&s, ", ", ColourNameString(ColourOf(o.dominant_colours_rgb[0])));
    }
    absl::StrAppendFormat(&s, ", axis %.0f deg\n", o.principal_angle_rad * 180.0 / M_PI);
  }
  if (!scene.zones.empty()) {
    absl::StrAppend(&s, "Zones:");
    for (size_t i = 0; i < scene.zones.size(); ++i) {
      const Zone& z = scene.zones[i];
      absl::StrAppendFormat(&s, "%s %s at x=%.1f y=%.1f (%.0fx%.0f cm)", i ? ";" : "",
                            z.name.empty() ? CategoryName(z.category) : z.name.c_str(),
                            100 * z.center_B.x(), 100 * z.center_B.y(), 100 * z.size_m.x(),
                            100 * z.size_m.y());
    }
    absl::StrAppend(&s, "\n");
  }
  return s;
}

}  // namespace clasp::perception
