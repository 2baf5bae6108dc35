// Geometric pathway, foreground stage: what is not table (height above it, or the table's
// learnt colour model when there is no depth), minus zone markings and the arm.

#include "services/perception/geometric_pathway.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <optional>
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

// Height of an unknown pixel (a depth hole that could not be filled) in the filtered map:
// below the table, so never foreground, and never the arm.
constexpr float kUnknownHeight = -1.0f;

// A residual plane left on the height map by a calibration error: h_err = a x + b y + c, with
// x = (u + 0.5) / cols - 0.5 and y = (v + 0.5) / rows - 0.5 (for a camera looking down on the
// table the error of the plane is, to first order, affine in the pixel).
struct ResidualPlane {
  double a = 0.0, b = 0.0, c = 0.0;
  // Largest |h_err| in the image (at a corner).
  double max_abs() const { return std::abs(c) + 0.5 * std::abs(a) + 0.5 * std::abs(b); }
};

// Least-squares plane through the samples (x, y, h triples) whose residual to `prior` is
// below `tolerance`; `prior` when fewer than 30 qualify.
ResidualPlane FitResidualPlane(const std::vector<float>& xyh, const ResidualPlane& prior,
                               double tolerance) {
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  int used = 0;
  for (size_t i = 0; i + 2 < xyh.size(); i += 3) {
    const double x = xyh[i], y = xyh[i + 1], h = xyh[i + 2];
    if (std::abs(h - (prior.a * x + prior.b * y + prior.c)) >= tolerance) continue;
    const Eigen::Vector3d row(x, y, 1.0);
    ata += row * row.transpose();
    atb += row * h;
    ++used;
  }
  if (used < 30) return prior;
  const Eigen::Vector3d p = ata.ldlt().solve(atb);
  return ResidualPlane{p.x(), p.y(), p.z()};
}

// Robust spread (1.4826 * median absolute residual, the standard deviation for Gaussian
// noise) of the samples' heights about `plane`.
double RobustSpread(const std::vector<float>& xyh, const ResidualPlane& plane,
                    std::vector<float>* scratch) {
  scratch->clear();
  for (size_t i = 0; i + 2 < xyh.size(); i += 3) {
    scratch->push_back(std::abs(
        xyh[i + 2] - static_cast<float>(plane.a * xyh[i] + plane.b * xyh[i + 1] + plane.c)));
  }
  if (scratch->empty()) return 0.0;
  auto mid = scratch->begin() + scratch->size() / 2;
  std::nth_element(scratch->begin(), mid, scratch->end());
  return 1.4826 * *mid;
}

// Strided sample (about 64 x 64) of the pixels whose height is valid and below `band`
// (table and zone markings), as (x, y, h) triples.
void SampleTable(const cv::Mat& height, float band, std::vector<float>* xyh) {
  xyh->clear();
  const int step = std::max(1, std::min(height.cols, height.rows) / 64);
  for (int v = step / 2; v < height.rows; v += step) {
    const float* h = height.ptr<float>(v);
    const float y = (v + 0.5f) / height.rows - 0.5f;
    for (int u = step / 2; u < height.cols; u += step) {
      if (!(std::abs(h[u]) < band)) continue;  // NaN and the unknown sentinel fail too
      xyh->insert(xyh->end(), {(u + 0.5f) / height.cols - 0.5f, y, h[u]});
    }
  }
}

// Thresholds for one frame, and the height map they apply to: g.height_m as it is (exact
// depth), or ws.height_filtered (see SegmentationOptions denoise_height).
struct HeightThresholds {
  const cv::Mat* height = nullptr;
  float object_m = 0.0f, attached_m = 0.0f;
  int unknown_px = 0;  // unknown pixels (kUnknownHeight) in *height
};

// The table's residual plane in the height map (left by a calibration error) and the noise
// about it, from a sample of table pixels; nullopt when the raw map needs no correction.
struct TableResidual {
  ResidualPlane plane;
  double spread = 0.0;  // robust sigma of the table pixels about the plane, m
  bool median = false;  // the noise would cross the fixed thresholds: filter with a median
};

std::optional<TableResidual> FitTableResidual(const cv::Mat& raw,
                                              const SegmentationOptions& options, double pixel_m,
                                              float object_m, SegmentationWorkspace* ws) {
  thread_local std::vector<float> residuals;
  std::vector<float>& samples = ws->height_samples;
  SampleTable(raw, object_m, &samples);
  if (samples.size() < size_t{90}) return std::nullopt;  // 30 (u, v, h) samples
  // Start from the samples' median height (the table holds most of them; zone markings, 1-3
  // mm and large, and low object pixels do not), then fit to the inliers of the previous
  // estimate, four times. A fit to every sample would be pulled up by the markings.
  TableResidual r;
  {
    residuals.clear();
    for (size_t i = 2; i < samples.size(); i += 3) residuals.push_back(samples[i]);
    auto mid = residuals.begin() + residuals.size() / 2;
    std::nth_element(residuals.begin(), mid, residuals.end());
    r.plane.c = *mid;
  }
  r.spread = RobustSpread(samples, r.plane, &residuals);
  // Exact depth of a flat table (the `ideal` profile): done, for the cost of the sample.
  if (r.spread < 1e-5 && std::abs(r.plane.c) <= options.plane_correction_trigger_m) {
    return std::nullopt;
  }
  for (int it = 0; it < 4; ++it) {
    // 2 sigma: zone markings 2 mm high under 0.5 mm of noise drop out (all on one side of
    // the image, they would tilt the fit).
    r.plane = FitResidualPlane(samples, r.plane, std::max(5e-4, 2.0 * r.spread));
    r.spread = RobustSpread(samples, r.plane, &residuals);
  }
  // The median only where the noise would cross the fixed thresholds (at 512 x 512 with
  // sigma 1.5 mm, not at 128 x 128, whose pixels average the sensor's), and only on fine
  // pixels: it removes anything narrower than two pixels (at 128 x 128, 13 mm: tool handles).
  r.median = r.spread > options.noise_trigger_m &&
             options.attached_noise_sigmas * r.spread > options.min_attached_height_m &&
             pixel_m <= options.max_median_pixel_m;
  if (!r.median && r.plane.max_abs() <= options.plane_correction_trigger_m) {
    // The fixed thresholds hold (they sit at >= 3 sigma) and the plane is right: the raw map,
    // as with exact depth.
    return std::nullopt;
  }
  return r;
}

// `raw` minus the residual plane into `pre`; holes stay NaN. Returns the number of holes.
int SubtractPlane(const cv::Mat& raw, const ResidualPlane& plane, cv::Mat& pre) {
  const int rows = raw.rows, cols = raw.cols;
  pre.create(raw.size(), CV_32FC1);
  int holes = 0;
  for (int v = 0; v < rows; ++v) {
    const float* h = raw.ptr<float>(v);
    float* out = pre.ptr<float>(v);
    const double y = (v + 0.5) / rows - 0.5;
    const float base = static_cast<float>(plane.b * y + plane.c);
    const float slope = static_cast<float>(plane.a / cols);
    const float x0 = static_cast<float>(plane.a * (0.5 / cols - 0.5));
    for (int u = 0; u < cols; ++u) {
      out[u] = h[u] - (base + x0 + slope * u);  // NaN stays NaN
      holes += std::isnan(h[u]);
    }
  }
  return holes;
}

// Fills the hole at (u, v) with the median of its valid 8-neighbours when there are enough
// of them and they agree; false when it has too few valid neighbours (it may fill next pass).
bool FillHole(cv::Mat& pre, int u, int v, const SegmentationOptions& options) {
  float nb[8];
  int n = 0;
  for (int dv = -1; dv <= 1; ++dv) {
    const int vv = v + dv;
    if (vv < 0 || vv >= pre.rows) continue;
    const float* r = pre.ptr<float>(vv);
    for (int du = -1; du <= 1; ++du) {
      const int uu = u + du;
      if ((dv == 0 && du == 0) || uu < 0 || uu >= pre.cols) continue;
      if (std::isfinite(r[uu]) && r[uu] != kUnknownHeight) nb[n++] = r[uu];
    }
  }
  if (n < options.hole_fill_min_valid) return false;
  for (int i = 1; i < n; ++i) {  // insertion sort of at most 8
    const float x = nb[i];
    int j = i;
    for (; j > 0 && nb[j - 1] > x; --j) nb[j] = nb[j - 1];
    nb[j] = x;
  }
  if (nb[n - 1] - nb[0] <= static_cast<float>(options.depth_jump_m)) {
    pre.ptr<float>(v)[u] = nb[n / 2];
  }
  return true;
}

// Holes: filled with the median of their valid 8-neighbours where there are enough of them
// and they agree (a smooth surface: a dark handle, a ball's steep side); a hole on a depth
// step (between an object and the table, or two objects) stays unknown (kUnknownHeight), as
// the step cuts instances apart there. Two passes, so that a hole two pixels wide fills from
// both sides. Returns the number of unknown pixels left.
int FillHoles(cv::Mat& pre, int holes, const SegmentationOptions& options) {
  for (int pass = 0; pass < 2 && holes > 0; ++pass) {
    bool any_hole = false;
    for (int v = 0; v < pre.rows; ++v) {
      const float* row = pre.ptr<float>(v);
      for (int u = 0; u < pre.cols; ++u) {
        if (std::isnan(row[u]) && !FillHole(pre, u, v, options)) any_hole = true;
      }
    }
    if (!any_hole) break;
  }
  int unknown = 0;
  for (int v = 0; v < pre.rows && holes > 0; ++v) {
    float* row = pre.ptr<float>(v);
    for (int u = 0; u < pre.cols; ++u) {
      if (std::isnan(row[u])) {
        row[u] = kUnknownHeight;
        ++unknown;
      }
    }
  }
  return unknown;
}

HeightThresholds PrepareHeight(const cv::Mat& raw, const SegmentationOptions& options,
                               double pixel_m, SegmentationWorkspace* ws) {
  HeightThresholds t{&raw, static_cast<float>(options.min_object_height_m),
                     static_cast<float>(options.min_attached_height_m)};
  if (!options.denoise_height) return t;
  const std::optional<TableResidual> r = FitTableResidual(raw, options, pixel_m, t.object_m, ws);
  if (!r) return t;
  cv::Mat& pre = ws->height_scratch;
  const int holes = SubtractPlane(raw, r->plane, pre);
  t.unknown_px = FillHoles(pre, holes, options);
  cv::Mat& filtered = ws->height_filtered;
  const int k = options.height_median_px == 5 ? 5 : 3;
  if (r->median) {
    cv::medianBlur(pre, filtered, k);
  } else {
    cv::swap(pre, filtered);  // both stay workspace buffers, reused next frame
  }
  // Unknown stays unknown (the median would otherwise hand a step's hole to one side).
  for (int v = 0; r->median && t.unknown_px > 0 && v < pre.rows; ++v) {
    const float* p = pre.ptr<float>(v);
    float* f = filtered.ptr<float>(v);
    for (int u = 0; u < pre.cols; ++u) {
      if (p[u] == kUnknownHeight) f[u] = kUnknownHeight;
    }
  }
  // The thresholds from the filtered table's spread: the median of n = k * k independent
  // Gaussian samples has sigma * sqrt(pi / (2 n)) (0.418 sigma for 3 x 3, 0.251 for 5 x 5).
  // Measured on the filtered map instead, the spread is inflated by the zone markings (flat,
  // 1-3 mm, large) that the residual-plane fit rejects but a mean of the map does not.
  const double filtered_spread =
      r->median ? r->spread * std::sqrt(M_PI / (2.0 * k * k)) : r->spread;
  t.height = &filtered;
  t.object_m = static_cast<float>(
      std::max(options.min_object_height_m, options.object_noise_sigmas * filtered_spread));
  t.attached_m = static_cast<float>(
      std::max(options.min_attached_height_m, options.attached_noise_sigmas * filtered_spread));
  return t;
}

// Unknown pixels (holes left on a depth step, see PrepareHeight) next to the foreground: the
// step's hole band lies on both sides of an object's outline, so each joins the foreground
// when its colour is closer to its foreground 8-neighbours' mean than to its table
// neighbours' (valid, not foreground), or when it has no table neighbour.
void JoinUnknownEdges(const cv::Mat& height, const cv::Mat& rgb, cv::Mat* fg) {
  const int rows = fg->rows, cols = fg->cols;
  for (int v = 0; v < rows; ++v) {
    const float* h = height.ptr<float>(v);
    std::uint8_t* f = fg->ptr<std::uint8_t>(v);
    for (int u = 0; u < cols; ++u) {
      if (h[u] != kUnknownHeight || f[u]) continue;
      int n_fg = 0, n_bg = 0;
      int sum_fg[3] = {0, 0, 0}, sum_bg[3] = {0, 0, 0};
      for (int dv = -1; dv <= 1; ++dv) {
        const int vv = v + dv;
        if (vv < 0 || vv >= rows) continue;
        const float* hr = height.ptr<float>(vv);
        const std::uint8_t* fr = fg->ptr<std::uint8_t>(vv);
        const cv::Vec3b* cr = rgb.ptr<cv::Vec3b>(vv);
        for (int du = -1; du <= 1; ++du) {
          const int uu = u + du;
          if ((dv == 0 && du == 0) || uu < 0 || uu >= cols) continue;
          if (fr[uu] == 255) {
            ++n_fg;
            for (int c = 0; c < 3; ++c) sum_fg[c] += cr[uu][c];
          } else if (fr[uu] == 0 && hr[uu] != kUnknownHeight) {
            ++n_bg;
            for (int c = 0; c < 3; ++c) sum_bg[c] += cr[uu][c];
          }
        }
      }
      if (n_fg == 0) continue;
      bool join = n_bg == 0;
      if (!join) {
        const cv::Vec3b& c0 = rgb.ptr<cv::Vec3b>(v)[u];
        double d_fg = 0, d_bg = 0;
        for (int c = 0; c < 3; ++c) {
          d_fg += std::abs(c0[c] - sum_fg[c] / static_cast<double>(n_fg));
          d_bg += std::abs(c0[c] - sum_bg[c] / static_cast<double>(n_bg));
        }
        join = d_fg < d_bg;
      }
      if (join) f[u] = 254;  // joined (not a seed for later pixels of this pass)
    }
  }
  for (int v = 0; v < rows; ++v) {
    std::uint8_t* f = fg->ptr<std::uint8_t>(v);
    for (int u = 0; u < cols; ++u) {
      if (f[u] == 254) f[u] = 255;
    }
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

namespace {

// Grows the foreground into connected pixels between `thin` and `lo` (thin parts of objects:
// a spatula's blade, a flat tool's tip).
void GrowThinParts(const cv::Mat& height, float thin, float lo, cv::Mat& fg,
                   std::vector<int>& queue) {
  const int rows = fg.rows, cols = fg.cols;
  queue.clear();
  std::uint8_t* fp = fg.ptr<std::uint8_t>(0);
  const float* hp = height.ptr<float>(0);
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

// Removes every foreground component that touches the (dilated) arm.
void RemoveArmComponents(cv::Mat& arm, cv::Mat& fg, cv::Mat& labels) {
  cv::dilate(arm, arm, cv::Mat(), cv::Point(-1, -1), 2);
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

// With depth: between the height limits; everything connected to something taller is the
// arm. Denoised when the depth is noisy (SegmentationOptions denoise_height).
void ForegroundFromDepth(const cv::Mat& rgb, const FrameGeometry& g,
                         const SegmentationOptions& options, SegmentationWorkspace& ws) {
  cv::Mat& fg = ws.foreground;
  const HeightThresholds th = PrepareHeight(g.height_m, options, PixelSizeAtTable(g), &ws);
  const cv::Mat& height = *th.height;
  fg.create(height.size(), CV_8UC1);
  cv::Mat& arm = ws.arm;
  arm.create(height.size(), CV_8UC1);
  const float lo = th.object_m;
  const float hi = static_cast<float>(options.max_object_height_m);
  int arm_pixels = 0;
  for (int v = 0; v < fg.rows; ++v) {
    const float* h = height.ptr<float>(v);
    std::uint8_t* f = fg.ptr<std::uint8_t>(v);
    std::uint8_t* a = arm.ptr<std::uint8_t>(v);
    for (int u = 0; u < fg.cols; ++u) {
      f[u] = h[u] > lo && h[u] < hi ? 255 : 0;  // NaN: neither
      a[u] = h[u] >= hi ? 255 : 0;
      arm_pixels += a[u] != 0;
    }
  }
  // Thin parts: grow the foreground into connected pixels above min_attached_height_m.
  if (th.attached_m < lo) GrowThinParts(height, th.attached_m, lo, fg, ws.queue);
  if (th.unknown_px > 0) {
    // Two passes: the hole band next to a step is one or two pixels wide.
    for (int pass = 0; pass < 2; ++pass) JoinUnknownEdges(height, rgb, &fg);
  }
  if (arm_pixels > 0) RemoveArmComponents(arm, fg, ws.component_labels);
}

// Known zones: the dominant colour inside each (inner 80%) rectangle joins the background.
void LearnZoneColours(const cv::Mat& rgb, const FrameGeometry& g, const std::vector<Zone>& zones,
                      TableColourModel* colour_model) {
  const Eigen::Isometry3d X_CB = g.camera.X_BC.inverse();
  for (const Zone& z : zones) {
    std::vector<cv::Point> poly;
    const double c = std::cos(z.yaw_rad), s = std::sin(z.yaw_rad);
    for (const auto& [fx, fy] : {std::pair{-0.4, -0.4}, {0.4, -0.4}, {0.4, 0.4}, {-0.4, 0.4}}) {
      const double x = fx * z.size_m.x(), y = fy * z.size_m.y();
      const Eigen::Vector3d p_B(z.center_B.x() + c * x - s * y, z.center_B.y() + s * x + c * y, 0);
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

// A zone-sized component of the RGB-only foreground (component i of `labels`, in `r`): its
// dominant colours join the background model. True when the model changed.
bool AbsorbZoneComponent(const cv::Mat& rgb, const cv::Mat& labels, int i, const cv::Rect& r,
                         TableColourModel* colour_model) {
  std::map<int, int> bins;
  int count = 0;
  for (int v = r.y; v < r.y + r.height; ++v) {
    for (int u = r.x; u < r.x + r.width; ++u) {
      if (labels.at<int>(v, u) != i) continue;
      ++bins[ColourBin(rgb.at<cv::Vec3b>(v, u))];
      ++count;
    }
  }
  bool changed = false;
  for (const auto& [bin, c] : bins) {
    if (c > 0.2 * count && !colour_model->background_bin[bin]) {
      MarkBinNeighbourhood(bin, &colour_model->background_bin);
      changed = true;
    }
  }
  return changed;
}

// RGB only: not the table's colour; large components are zone markings, whose colour joins
// the background model.
void ForegroundFromColour(const cv::Mat& rgb, const FrameGeometry& g,
                          const SegmentationOptions& options, TableColourModel* colour_model,
                          const std::vector<Zone>& zones, SegmentationWorkspace& ws) {
  cv::Mat& fg = ws.foreground;
  if (!colour_model->learnt()) {
    *colour_model = LearnTableColourModel(rgb);
    LearnZoneColours(rgb, g, zones, colour_model);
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
      changed = AbsorbZoneComponent(rgb, labels, i, r, colour_model) || changed;
    }
    if (!changed) break;
  }
}

}  // namespace

cv::Mat ForegroundMask(const cv::Mat& rgb, const FrameGeometry& g,
                       const SegmentationOptions& options, const cv::Mat& exclusion_mask,
                       TableColourModel* colour_model, const std::vector<Zone>& zones,
                       SegmentationWorkspace* workspace) {
  SegmentationWorkspace local;
  SegmentationWorkspace& ws = workspace ? *workspace : local;
  if (!g.height_m.empty()) {
    ForegroundFromDepth(rgb, g, options, ws);
  } else {
    ForegroundFromColour(rgb, g, options, colour_model, zones, ws);
  }
  cv::Mat& fg = ws.foreground;
  if (!exclusion_mask.empty()) fg.setTo(0, exclusion_mask);
  return fg;
}

}  // namespace clasp::perception
