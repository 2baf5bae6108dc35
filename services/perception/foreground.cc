// Geometric pathway, foreground stage: what is not table (height above it, or the table's
// learnt colour model when there is no depth), minus zone markings and the arm.

#include "services/perception/geometric_pathway.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <random>

#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace clasp::perception {
namespace {

// Quantised RGB bin (16 levels a channel) of one pixel.
inline int ColourBin(const cv::Vec3b& c) {
  return (c[0] >> 4) << 8 | (c[1] >> 4) << 4 | (c[2] >> 4);
}

// Marks a bin and its 26 neighbours as background.
void MarkBinNeighbourhood(int bin, std::vector<std::uint8_t>* flags) {
  const int r = bin >> 8, g = (bin >> 4) & 15, b = bin & 15;
  for (int dr = -1; dr <= 1; ++dr) {
    for (int dg = -1; dg <= 1; ++dg) {
      for (int db = -1; db <= 1; ++db) {
        const int rr = r + dr, gg = g + dg, bb = b + db;
        if (rr < 0 || rr > 15 || gg < 0 || gg > 15 || bb < 0 || bb > 15) continue;
        (*flags)[rr << 8 | gg << 4 | bb] = 1;
      }
    }
  }
}

void ForegroundFromColourModel(const cv::Mat& rgb, const TableColourModel& model, cv::Mat* out) {
  out->create(rgb.size(), CV_8UC1);
  cv::Mat& fg = *out;
  for (int v = 0; v < rgb.rows; ++v) {
    const cv::Vec3b* row = rgb.ptr<cv::Vec3b>(v);
    std::uint8_t* out = fg.ptr<std::uint8_t>(v);
    for (int u = 0; u < rgb.cols; ++u) out[u] = model.background_bin[ColourBin(row[u])] ? 0 : 255;
  }
}

}  // namespace

TableColourModel LearnTableColourModel(const cv::Mat& rgb) {
  TableColourModel model;
  model.background_bin.assign(4096, 0);
  std::vector<int> border(4096, 0), all(4096, 0);
  const int margin_u = std::max(1, rgb.cols / 20), margin_v = std::max(1, rgb.rows / 20);
  int border_count = 0;
  for (int v = 0; v < rgb.rows; ++v) {
    const cv::Vec3b* row = rgb.ptr<cv::Vec3b>(v);
    const bool edge_row = v < margin_v || v >= rgb.rows - margin_v;
    for (int u = 0; u < rgb.cols; ++u) {
      const int bin = ColourBin(row[u]);
      ++all[bin];
      if (edge_row || u < margin_u || u >= rgb.cols - margin_u) {
        ++border[bin];
        ++border_count;
      }
    }
  }
  const double total = static_cast<double>(rgb.total());
  for (int bin = 0; bin < 4096; ++bin) {
    if (border[bin] > 0.03 * border_count || all[bin] > 0.12 * total) {
      MarkBinNeighbourhood(bin, &model.background_bin);
    }
  }
  return model;
}

cv::Mat ForegroundMask(const cv::Mat& rgb, const FrameGeometry& g,
                       const SegmentationOptions& options, const cv::Mat& exclusion_mask,
                       TableColourModel* colour_model, const std::vector<Zone>& zones,
                       SegmentationWorkspace* workspace) {
  SegmentationWorkspace local;
  SegmentationWorkspace& ws = workspace ? *workspace : local;
  cv::Mat& fg = ws.foreground;
  if (!g.height_m.empty()) {
    // Between the height limits; everything connected to something taller is the arm.
    fg.create(g.height_m.size(), CV_8UC1);
    cv::Mat& arm = ws.arm;
    arm.create(g.height_m.size(), CV_8UC1);
    const float lo = static_cast<float>(options.min_object_height_m);
    const float hi = static_cast<float>(options.max_object_height_m);
    int arm_pixels = 0;
    for (int v = 0; v < fg.rows; ++v) {
      const float* h = g.height_m.ptr<float>(v);
      std::uint8_t* f = fg.ptr<std::uint8_t>(v);
      std::uint8_t* a = arm.ptr<std::uint8_t>(v);
      for (int u = 0; u < fg.cols; ++u) {
        f[u] = h[u] > lo && h[u] < hi ? 255 : 0;  // NaN: neither
        a[u] = h[u] >= hi ? 255 : 0;
        arm_pixels += a[u] != 0;
      }
    }
    // Thin parts: grow the foreground into connected pixels above min_attached_height_m.
    const float thin = static_cast<float>(options.min_attached_height_m);
    if (thin < lo) {
      const int rows = fg.rows, cols = fg.cols;
      std::vector<int>& queue = ws.queue;
      queue.clear();
      std::uint8_t* fp = fg.ptr<std::uint8_t>(0);
      const float* hp = g.height_m.ptr<float>(0);
      auto thin_part = [&](int q) { return fp[q] == 0 && hp[q] > thin && hp[q] <= lo; };
      for (int v = 0; v < rows; ++v) {
        for (int u = 0; u < cols; ++u) {
          const int p = v * cols + u;
          if (!fp[p]) continue;
          if ((u > 0 && thin_part(p - 1)) || (u + 1 < cols && thin_part(p + 1)) ||
              (v > 0 && thin_part(p - cols)) || (v + 1 < rows && thin_part(p + cols))) {
            queue.push_back(p);
          }
        }
      }
      for (size_t head = 0; head < queue.size(); ++head) {
        const int p = queue[head];
        const int u = p % cols, v = p / cols;
        const int nb[4] = {u > 0 ? p - 1 : -1, u + 1 < cols ? p + 1 : -1, v > 0 ? p - cols : -1,
                           v + 1 < rows ? p + cols : -1};
        for (int q : nb) {
          if (q >= 0 && thin_part(q)) {
            fp[q] = 255;
            queue.push_back(q);
          }
        }
      }
    }
    if (arm_pixels > 0) {
      cv::dilate(arm, arm, cv::Mat(), cv::Point(-1, -1), 2);
      cv::Mat& labels = ws.component_labels;
      const int n = cv::connectedComponents(fg, labels, 8, CV_32S);
      std::vector<std::uint8_t> touches(n, 0);
      for (int v = 0; v < fg.rows; ++v) {
        const int* l = labels.ptr<int>(v);
        const std::uint8_t* a = arm.ptr<std::uint8_t>(v);
        for (int u = 0; u < fg.cols; ++u) {
          if (l[u] > 0 && a[u]) touches[l[u]] = 1;
        }
      }
      for (int v = 0; v < fg.rows; ++v) {
        const int* l = labels.ptr<int>(v);
        std::uint8_t* f = fg.ptr<std::uint8_t>(v);
        for (int u = 0; u < fg.cols; ++u) {
          if (touches[l[u]]) f[u] = 0;
        }
      }
    }
  } else {
    // RGB only: not the table's colour; large components are zone markings, whose colour
    // joins the background model.
    if (!colour_model->learnt()) {
      *colour_model = LearnTableColourModel(rgb);
      // Known zones: the dominant colour inside each (inner 80%) rectangle.
      const Eigen::Isometry3d X_CB = g.camera.X_BC.inverse();
      for (const Zone& z : zones) {
        std::vector<cv::Point> poly;
        const double c = std::cos(z.yaw_rad), s = std::sin(z.yaw_rad);
        for (const auto& [fx, fy] : {std::pair{-0.4, -0.4}, {0.4, -0.4}, {0.4, 0.4}, {-0.4, 0.4}}) {
          const double x = fx * z.size_m.x(), y = fy * z.size_m.y();
          const Eigen::Vector3d p_B(z.center_B.x() + c * x - s * y, z.center_B.y() + s * x + c * y,
                                    0);
          const auto uv = ProjectToPixel(g.camera.intrinsics, X_CB * p_B);
          if (uv) poly.emplace_back(cvRound(uv->x() - 0.5), cvRound(uv->y() - 0.5));
        }
        if (poly.size() != 4) continue;
        cv::Mat inside = cv::Mat::zeros(rgb.size(), CV_8UC1);
        cv::fillConvexPoly(inside, poly, cv::Scalar(255));
        std::vector<int> bins(4096, 0);
        int count = 0;
        for (int v = 0; v < rgb.rows; ++v) {
          const std::uint8_t* m = inside.ptr<std::uint8_t>(v);
          const cv::Vec3b* px = rgb.ptr<cv::Vec3b>(v);
          for (int u = 0; u < rgb.cols; ++u) {
            if (!m[u]) continue;
            ++bins[ColourBin(px[u])];
            ++count;
          }
        }
        for (int bin = 0; bin < 4096; ++bin) {
          if (count > 0 && bins[bin] > 0.2 * count) {
            MarkBinNeighbourhood(bin, &colour_model->background_bin);
          }
        }
      }
    }
    const double pixel_area = std::pow(PixelSizeAtTable(g), 2);
    for (int pass = 0; pass < 4; ++pass) {
      ForegroundFromColourModel(rgb, *colour_model, &fg);
      cv::Mat& labels = ws.component_labels;
      cv::Mat stats, centroids;
      const int n = cv::connectedComponentsWithStats(fg, labels, stats, centroids, 8, CV_32S);
      bool changed = false;
      for (int i = 1; i < n; ++i) {
        const double area_m2 = stats.at<int>(i, cv::CC_STAT_AREA) * pixel_area;
        if (area_m2 <= options.min_zone_area_m2) continue;
        const cv::Rect r(stats.at<int>(i, cv::CC_STAT_LEFT), stats.at<int>(i, cv::CC_STAT_TOP),
                         stats.at<int>(i, cv::CC_STAT_WIDTH), stats.at<int>(i, cv::CC_STAT_HEIGHT));
        if (area_m2 <= options.max_object_area_m2) {
          // A zone-sized component must fill its minimum-area rectangle.
          std::vector<cv::Point> pts;
          cv::findNonZero(labels(r) == i, pts);
          const cv::RotatedRect box = cv::minAreaRect(pts);
          if (stats.at<int>(i, cv::CC_STAT_AREA) < 0.85 * box.size.area()) continue;
        }
        std::map<int, int> bins;
        int count = 0;
        for (int v = r.y; v < r.y + r.height; ++v) {
          for (int u = r.x; u < r.x + r.width; ++u) {
            if (labels.at<int>(v, u) != i) continue;
            ++bins[ColourBin(rgb.at<cv::Vec3b>(v, u))];
            ++count;
          }
        }
        for (const auto& [bin, c] : bins) {
          if (c > 0.2 * count && !colour_model->background_bin[bin]) {
            MarkBinNeighbourhood(bin, &colour_model->background_bin);
            changed = true;
          }
        }
      }
      if (!changed) break;
    }
  }
  if (!exclusion_mask.empty()) fg.setTo(0, exclusion_mask);
  return fg;
}

}  // namespace clasp::perception
