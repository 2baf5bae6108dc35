// Geometric pathway, instance stage: the foreground cut at depth steps and colour edges into
// instances, necks split, and the arm's base column dropped.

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

// Chromaticity (r, g of r+g+b); dark pixels get a neutral value so they do not make edges.
inline cv::Vec2f Chroma(const cv::Vec3b& c) {
  const float s = static_cast<float>(c[0]) + c[1] + c[2];
  if (s < 45.0f) return {1.0f / 3.0f, 1.0f / 3.0f};
  return {c[0] / s, c[1] / s};
}

// A continuous rows x cols Mat of `type` on the memory of *backing (grown to `capacity` once),
// so that per-frame crops of varying size reuse one allocation.
cv::Mat ContinuousView(cv::Mat* backing, const cv::Size& capacity, int type, int rows, int cols) {
  backing->create(capacity, type);
  return cv::Mat(rows, cols, type, backing->data);
}

// LabelInstances on continuous inputs cropped to the foreground's bounding box (`g.height_m`
// cropped likewise); labels written into a view of ws.crop_labels.
cv::Mat LabelCroppedInstances(const cv::Mat& rgb, const cv::Mat& foreground, const FrameGeometry& g,
                              const SegmentationOptions& options, const cv::Size& capacity,
                              SegmentationWorkspace& ws, int* num_labels) {
  const int rows = foreground.rows, cols = foreground.cols;
  const bool has_height = !g.height_m.empty();
  const float jump = static_cast<float>(options.depth_jump_m);
  const float chroma_cut = static_cast<float>(options.colour_edge_threshold);
  // Chromaticity of the foreground, computed once.
  cv::Mat chroma = ContinuousView(&ws.chroma, capacity, CV_32FC2, rows, cols);
  for (int v = 0; v < rows; ++v) {
    const std::uint8_t* f = foreground.ptr<std::uint8_t>(v);
    const cv::Vec3b* c = rgb.ptr<cv::Vec3b>(v);
    cv::Vec2f* out = chroma.ptr<cv::Vec2f>(v);
    for (int u = 0; u < cols; ++u) {
      if (f[u]) out[u] = Chroma(c[u]);
    }
  }
  // Cut pixels: one side of every depth step and colour edge between foreground neighbours.
  cv::Mat cut = ContinuousView(&ws.cut, capacity, CV_8UC1, rows, cols);
  foreground.copyTo(cut);
  for (int v = 0; v < rows; ++v) {
    const std::uint8_t* f = foreground.ptr<std::uint8_t>(v);
    const std::uint8_t* f1 = v + 1 < rows ? foreground.ptr<std::uint8_t>(v + 1) : nullptr;
    const float* h = has_height ? g.height_m.ptr<float>(v) : nullptr;
    const float* h1 = has_height && f1 ? g.height_m.ptr<float>(v + 1) : nullptr;
    const cv::Vec2f* c = chroma.ptr<cv::Vec2f>(v);
    const cv::Vec2f* c1 = f1 ? chroma.ptr<cv::Vec2f>(v + 1) : nullptr;
    std::uint8_t* out = cut.ptr<std::uint8_t>(v);
    for (int u = 0; u < cols; ++u) {
      if (!f[u]) continue;
      bool edge = false;
      const bool right = u + 1 < cols && f[u + 1];
      const bool down = f1 && f1[u];
      if (has_height) {
        if (right && std::abs(h[u] - h[u + 1]) > jump) edge = true;
        if (down && std::abs(h[u] - h1[u]) > jump) edge = true;
      }
      if (!edge && options.split_by_colour) {
        const cv::Vec2f& a = c[u];
        if (right) {
          const cv::Vec2f& b = c[u + 1];
          edge |= std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) > chroma_cut;
        }
        if (down && !edge) {
          const cv::Vec2f& b = c1[u];
          edge |= std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) > chroma_cut;
        }
      }
      if (edge) out[u] = 0;
    }
  }
  // Components of the cut foreground; small ones are dropped (their pixels reassigned).
  cv::Mat labels = ContinuousView(&ws.crop_labels, capacity, CV_32SC1, rows, cols);
  const int n = cv::connectedComponents(cut, labels, 4, CV_32S);
  std::vector<int> component_area(n, 0);
  for (int p = 0; p < rows * cols; ++p) ++component_area[labels.ptr<int>(0)[p]];
  const double pixel_area = std::pow(PixelSizeAtTable(g), 2);
  const int min_area =
      std::max(options.min_area_px, static_cast<int>(options.min_area_m2 / pixel_area));
  std::vector<int> remap(n, 0);
  int next = 0;
  for (int i = 1; i < n; ++i) {
    if (component_area[i] >= std::max(2, min_area / 4)) remap[i] = ++next;
  }
  // Multi-source BFS: every unlabelled foreground pixel joins the nearest component.
  // Seeds are the labelled pixels next to an unlabelled foreground pixel.
  std::vector<int>& queue = ws.queue;
  queue.clear();
  int* lab = labels.ptr<int>(0);
  const std::uint8_t* fgp = foreground.ptr<std::uint8_t>(0);
  for (int p = 0; p < rows * cols; ++p) lab[p] = remap[lab[p]];
  for (int p = 0; p < rows * cols; ++p) {
    if (lab[p] > 0 || !fgp[p]) continue;
    const int u = p % cols;
    if ((u > 0 && lab[p - 1] > 0) || (u + 1 < cols && lab[p + 1] > 0) ||
        (p >= cols && lab[p - cols] > 0) || (p + cols < rows * cols && lab[p + cols] > 0)) {
      queue.push_back(p);  // an unlabelled pixel touching a component: expand from it
    }
  }
  // Assign the frontier to a neighbouring label, then keep growing breadth first.
  for (size_t head = 0; head < queue.size(); ++head) {
    const int p = queue[head];
    if (lab[p] != 0) continue;
    const int u = p % cols;
    int l = 0;
    if (u > 0 && lab[p - 1] > 0)
      l = lab[p - 1];
    else if (u + 1 < cols && lab[p + 1] > 0)
      l = lab[p + 1];
    else if (p >= cols && lab[p - cols] > 0)
      l = lab[p - cols];
    else if (p + cols < rows * cols && lab[p + cols] > 0)
      l = lab[p + cols];
    lab[p] = l;
    const int v = p / cols;
    const int nb[4] = {u > 0 ? p - 1 : -1, u + 1 < cols ? p + 1 : -1, v > 0 ? p - cols : -1,
                       v + 1 < rows ? p + cols : -1};
    for (int q : nb) {
      if (q >= 0 && lab[q] == 0 && fgp[q]) queue.push_back(q);
    }
  }
  // Merge neighbours that meet on a continuous surface (no depth step along most of their
  // shared boundary: a multi-coloured tool) or that have the same colour (parts of one
  // object separated by a depth step: a duck's head over its body).
  std::vector<cv::Vec3d> chroma_sum(next + 1, cv::Vec3d(0, 0, 0));
  std::map<std::pair<int, int>, std::pair<int, int>> shared;  // (pairs, pairs with a step)
  auto note = [&](int a, int b, float ha, float hb) {
    auto& e = shared[a < b ? std::make_pair(a, b) : std::make_pair(b, a)];
    ++e.first;
    if (has_height && !(std::abs(ha - hb) <= jump)) ++e.second;
  };
  for (int v = 0; v < rows; ++v) {
    const int* l = labels.ptr<int>(v);
    const int* l1 = v + 1 < rows ? labels.ptr<int>(v + 1) : nullptr;
    const float* h = has_height ? g.height_m.ptr<float>(v) : nullptr;
    const float* h1 = has_height && l1 ? g.height_m.ptr<float>(v + 1) : nullptr;
    const cv::Vec2f* c = chroma.ptr<cv::Vec2f>(v);
    for (int u = 0; u < cols; ++u) {
      if (l[u] == 0) continue;
      const cv::Vec2f& ch = c[u];
      chroma_sum[l[u]] += cv::Vec3d(ch[0], ch[1], 1.0);
      if (u + 1 < cols && l[u + 1] > 0 && l[u + 1] != l[u]) {
        note(l[u], l[u + 1], h ? h[u] : 0.0f, h ? h[u + 1] : 0.0f);
      }
      if (l1 && l1[u] > 0 && l1[u] != l[u]) note(l[u], l1[u], h ? h[u] : 0.0f, h1 ? h1[u] : 0.0f);
    }
  }
  // Outline length (border pixels) of every segment.
  std::vector<int> outline(next + 1, 0);
  for (int v = 0; v < rows; ++v) {
    for (int u = 0; u < cols; ++u) {
      const int l = lab[v * cols + u];
      if (l == 0) continue;
      const bool border = u == 0 || u + 1 == cols || v == 0 || v + 1 == rows ||
                          lab[v * cols + u - 1] != l || lab[v * cols + u + 1] != l ||
                          lab[(v - 1) * cols + u] != l || lab[(v + 1) * cols + u] != l;
      outline[l] += border;
    }
  }
  std::vector<int> parent(next + 1);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const auto& [pair, counts] : shared) {
    if (counts.first < 2) continue;
    const cv::Vec3d& a = chroma_sum[pair.first];
    const cv::Vec3d& b = chroma_sum[pair.second];
    const double dr = a[0] / a[2] - b[0] / b[2], dg = a[1] / a[2] - b[1] / b[2];
    const bool same_colour = std::abs(dr) + std::abs(dg) < 0.6 * chroma_cut;
    // A short shared boundary relative to the smaller outline (a hammer's head on its
    // handle, a screwdriver's shaft) rather than a long contact (two boxes side by side), or
    // with depth, no step along most of the boundary.
    const bool attached = counts.first < 0.15 * std::min(outline[pair.first], outline[pair.second]);
    const bool continuous = attached || (has_height && counts.second < 0.5 * counts.first);
    if (!options.split_by_colour || same_colour || continuous) {
      parent[find(pair.first)] = find(pair.second);
    }
  }
  // Final consecutive labels; instances below the minimum area are dropped.
  std::vector<int> segment_area(next + 1, 0), area(next + 1, 0);
  for (int p = 0; p < rows * cols; ++p) ++segment_area[lab[p]];
  for (int i = 1; i <= next; ++i) area[find(i)] += segment_area[i];
  std::vector<int> final_id(next + 1, 0);
  int count = 0;
  for (int i = 1; i <= next; ++i) {
    if (find(i) == i && area[i] >= min_area) final_id[i] = ++count;
  }
  for (int i = 1; i <= next; ++i) final_id[i] = final_id[find(i)];
  for (int p = 0; p < rows * cols; ++p) lab[p] = final_id[lab[p]];
  *num_labels = count;
  return labels;
}

// Splits instances of a continuous label image at narrow necks of their distance transform
// (see SegmentationOptions::split_core_radius_m). New parts get labels after *num_labels.
void SplitAtNecks(const FrameGeometry& g, const SegmentationOptions& options, cv::Mat* labels_in,
                  int* num_labels) {
  if (!(options.split_core_radius_m > 0.0) || *num_labels == 0) return;
  cv::Mat& labels = *labels_in;
  const double pixel_m = PixelSizeAtTable(g);
  const double core_px = options.split_core_radius_m / pixel_m;
  const double neck_px = options.split_neck_radius_m / pixel_m;
  // Only instances with room for two cores are candidates.
  const double min_area_px = 2.0 * M_PI * core_px * core_px;
  const int n = *num_labels;
  std::vector<int> area(n + 1, 0);
  std::vector<cv::Rect> box(n + 1);
  for (int v = 0; v < labels.rows; ++v) {
    const int* l = labels.ptr<int>(v);
    for (int u = 0; u < labels.cols; ++u) {
      if (l[u] == 0) continue;
      box[l[u]] = area[l[u]]++ == 0 ? cv::Rect(u, v, 1, 1) : (box[l[u]] | cv::Rect(u, v, 1, 1));
    }
  }
  for (int id = 1; id <= n; ++id) {
    if (area[id] < min_area_px) continue;
    // Distance to the outline inside the instance (padded so that the box edge is outside).
    const cv::Rect r = box[id];
    cv::Mat mask = cv::Mat::zeros(r.height + 2, r.width + 2, CV_8UC1);
    cv::Mat inner = mask(cv::Rect(1, 1, r.width, r.height));
    cv::compare(labels(r), id, inner, cv::CMP_EQ);
    cv::Mat dist;
    cv::distanceTransform(mask, dist, cv::DIST_L2, cv::DIST_MASK_5);
    if (cv::norm(dist, cv::NORM_INF) < core_px) continue;
    // Cores: components above the neck radius whose peak reaches the core radius.
    cv::Mat core_labels;
    const cv::Mat above = dist >= neck_px;
    const int cores = cv::connectedComponents(above, core_labels, 8, CV_32S);
    std::vector<float> peak(cores, 0.0f);
    for (int v = 0; v < dist.rows; ++v) {
      const float* d = dist.ptr<float>(v);
      const int* c = core_labels.ptr<int>(v);
      for (int u = 0; u < dist.cols; ++u) peak[c[u]] = std::max(peak[c[u]], d[u]);
    }
    std::vector<int> seed_label(cores, 0);
    int big = 0;
    for (int c = 1; c < cores; ++c) {
      if (peak[c] >= core_px) seed_label[c] = big++ == 0 ? id : ++*num_labels;
    }
    if (big < 2) continue;  // one core: nothing to split (its label stayed `id`)
    // Every pixel of the instance goes to the nearest core (breadth first inside the mask).
    const int rows = mask.rows, cols = mask.cols;
    std::vector<int> owner(rows * cols, 0), queue;
    for (int v = 0; v < rows; ++v) {
      const int* c = core_labels.ptr<int>(v);
      for (int u = 0; u < cols; ++u) {
        if (seed_label[c[u]] != 0) {
          owner[v * cols + u] = seed_label[c[u]];
          queue.push_back(v * cols + u);
        }
      }
    }
    const std::uint8_t* m = mask.ptr<std::uint8_t>(0);
    for (size_t head = 0; head < queue.size(); ++head) {
      const int p = queue[head];
      const int u = p % cols;
      for (int q : {u > 0 ? p - 1 : -1, u + 1 < cols ? p + 1 : -1, p - cols, p + cols}) {
        if (q < 0 || q >= rows * cols || !m[q] || owner[q] != 0) continue;
        owner[q] = owner[p];
        queue.push_back(q);
      }
    }
    for (int v = 0; v < r.height; ++v) {
      int* l = labels.ptr<int>(r.y + v);
      for (int u = 0; u < r.width; ++u) {
        if (l[r.x + u] != id) continue;
        const int o = owner[(v + 1) * cols + u + 1];
        if (o != 0) l[r.x + u] = o;  // pixels no core reaches stay with `id`
      }
    }
  }
}

}  // namespace

cv::Mat LabelInstances(const cv::Mat& rgb, const cv::Mat& foreground, const FrameGeometry& g,
                       const SegmentationOptions& options, int* num_labels,
                       SegmentationWorkspace* workspace) {
  SegmentationWorkspace local;
  SegmentationWorkspace& ws = workspace ? *workspace : local;
  cv::Mat& labels = ws.labels;
  labels.create(foreground.size(), CV_32SC1);
  labels.setTo(0);
  *num_labels = 0;
  // Everything happens inside the foreground's bounding box (most of the image is table).
  const cv::Rect box = cv::boundingRect(foreground);
  if (box.area() == 0) return labels;
  const cv::Size capacity = foreground.size();
  cv::Mat fg_crop = ContinuousView(&ws.crop_foreground, capacity, CV_8UC1, box.height, box.width);
  cv::Mat rgb_crop = ContinuousView(&ws.crop_rgb, capacity, CV_8UC3, box.height, box.width);
  foreground(box).copyTo(fg_crop);
  rgb(box).copyTo(rgb_crop);
  FrameGeometry g_crop = g;
  if (!g.height_m.empty()) {
    g_crop.height_m = ContinuousView(&ws.crop_height, capacity, CV_32FC1, box.height, box.width);
    g.height_m(box).copyTo(g_crop.height_m);
  }
  g_crop.depth_m = cv::Mat();
  cv::Mat crop_labels =
      LabelCroppedInstances(rgb_crop, fg_crop, g_crop, options, capacity, ws, num_labels);
  SplitAtNecks(g_crop, options, &crop_labels, num_labels);
  crop_labels.copyTo(labels(box));
  return labels;
}

cv::Mat ArmBaseRegion(const CameraModel& camera, const SegmentationOptions& options) {
  const PinholeIntrinsics& k = camera.intrinsics;
  cv::Mat region = cv::Mat::zeros(k.height_px, k.width_px, CV_8UC1);
  const double w = options.arm_base_half_width_m;
  if (!(w > 0.0)) return region;
  const Eigen::Isometry3d X_CB = camera.X_BC.inverse();
  std::vector<cv::Point> corners;
  for (double x : {-w, w}) {
    for (double y : {-w, w}) {
      for (double z : {0.0, options.arm_base_height_m}) {
        const auto uv = ProjectToPixel(k, X_CB * Eigen::Vector3d(x, y, z));
        if (!uv) return region;
        // Clamped far outside the image so that the hull stays a valid polygon.
        const double lim = 4.0 * std::max(k.width_px, k.height_px);
        corners.emplace_back(cvRound(std::clamp(uv->x() - 0.5, -lim, lim)),
                             cvRound(std::clamp(uv->y() - 0.5, -lim, lim)));
      }
    }
  }
  std::vector<cv::Point> hull;
  cv::convexHull(corners, hull);
  cv::fillConvexPoly(region, hull, cv::Scalar(255));
  cv::polylines(region, std::vector<std::vector<cv::Point>>{hull}, true, cv::Scalar(255), 3);
  return region;
}

void DropLabelsInRegion(const cv::Mat& region, cv::Mat* labels, int* num_labels) {
  const cv::Rect box = cv::boundingRect(region);
  if (box.area() == 0 || *num_labels == 0) return;
  std::vector<int> new_id(*num_labels + 1, 1);
  new_id[0] = 0;
  for (int v = box.y; v < box.y + box.height; ++v) {
    const std::uint8_t* r = region.ptr<std::uint8_t>(v);
    const int* l = labels->ptr<int>(v);
    for (int u = box.x; u < box.x + box.width; ++u) {
      if (r[u] && l[u] > 0) new_id[l[u]] = 0;
    }
  }
  int next = 0;
  for (int i = 1; i <= *num_labels; ++i) new_id[i] = new_id[i] ? ++next : 0;
  if (next == *num_labels) return;
  for (int v = 0; v < labels->rows; ++v) {
    int* l = labels->ptr<int>(v);
    for (int u = 0; u < labels->cols; ++u) l[u] = new_id[l[u]];
  }
  *num_labels = next;
}

}  // namespace clasp::perception
