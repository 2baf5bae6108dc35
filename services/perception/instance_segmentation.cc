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

// Grey level (mean of the channels) of an unsaturated pixel, or -1 for a coloured one: greys
// (steel, black handles) have one chromaticity, so only their brightness tells them apart.
inline int NeutralLevel(const cv::Vec3b& c) {
  const int hi = std::max({c[0], c[1], c[2]}), lo = std::min({c[0], c[1], c[2]});
  if (hi - lo > 40) return -1;
  return (c[0] + c[1] + c[2]) / 3;
}

// A continuous rows x cols Mat of `type` on the memory of *backing (grown to `capacity` once),
// so that per-frame crops of varying size reuse one allocation.
cv::Mat ContinuousView(cv::Mat* backing, const cv::Size& capacity, int type, int rows, int cols) {
  backing->create(capacity, type);
  return cv::Mat(rows, cols, type, backing->data);
}

// Instances smaller than this are noise (pixels at the table's distance).
int MinAreaPx(const FrameGeometry& g, const SegmentationOptions& options) {
  const double pixel_area = std::pow(PixelSizeAtTable(g), 2);
  return std::max(options.min_area_px, static_cast<int>(options.min_area_m2 / pixel_area));
}

// One union-find over segment ids 1..n.
struct SegmentSets {
  explicit SegmentSets(int n) : parent(n + 1) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void Join(int a, int b) { parent[Find(a)] = Find(b); }
  std::vector<int> parent;
};

// Grey-level cuts only when the weak joins are verified (they make parts of one grey object,
// a hammer's head in light and shade, that only the verification joins again), with depth and
// fine pixels: without depth, or at 6.7 mm pixels, colour noise on steel cut objects into
// fragments that the verification did not all join again (the realistic 200-scene RGB-only
// recall fell from 0.946 to 0.927).
int GreyCut(const FrameGeometry& g, const SegmentationOptions& options, bool verified) {
  return verified && !g.height_m.empty() && PixelSizeAtTable(g) <= options.max_median_pixel_m
             ? options.grey_edge_threshold
             : 0;
}

// The foreground with one side of every depth step and colour edge removed (ws.cut); the
// foreground's chromaticity in ws.chroma.
cv::Mat CutAtEdges(const cv::Mat& rgb, const cv::Mat& foreground, const FrameGeometry& g,
                   const SegmentationOptions& options, int grey_cut, const cv::Size& capacity,
                   SegmentationWorkspace& ws) {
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
    const cv::Vec3b* px = rgb.ptr<cv::Vec3b>(v);
    const cv::Vec3b* px1 = f1 ? rgb.ptr<cv::Vec3b>(v + 1) : nullptr;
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
        // Between greys: a brightness step (a black handle on a steel blade).
        if (!edge && grey_cut > 0) {
          const int la = NeutralLevel(px[u]);
          if (la >= 0 && right) {
            const int lb = NeutralLevel(px[u + 1]);
            edge |= lb >= 0 && std::abs(la - lb) > grey_cut;
          }
          if (la >= 0 && down && !edge) {
            const int lb = NeutralLevel(px1[u]);
            edge |= lb >= 0 && std::abs(la - lb) > grey_cut;
          }
        }
      }
      if (edge) out[u] = 0;
    }
  }
  return cut;
}

// Segment labels (1..*num_segments) of the cut foreground in a view of ws.crop_labels: its
// components, the small ones dropped, and every cut pixel given to the nearest component.
cv::Mat GrowSegments(const cv::Mat& foreground, const cv::Mat& cut, const FrameGeometry& g,
                     const SegmentationOptions& options, const cv::Size& capacity,
                     SegmentationWorkspace& ws, int* num_segments) {
  const int rows = foreground.rows, cols = foreground.cols;
  // Components of the cut foreground; small ones are dropped (their pixels reassigned).
  cv::Mat labels = ContinuousView(&ws.crop_labels, capacity, CV_32SC1, rows, cols);
  const int n = cv::connectedComponents(cut, labels, 4, CV_32S);
  std::vector<int> component_area(n, 0);
  for (int p = 0; p < rows * cols; ++p) ++component_area[labels.ptr<int>(0)[p]];
  const int min_area = MinAreaPx(g, options);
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
  *num_segments = next;
  return labels;
}

// What the join decision needs about segments and their shared boundaries.
struct SegmentBoundaries {
  std::vector<cv::Vec3d> chroma_sum;                           // (r, g, pixels)
  std::vector<cv::Vec2d> grey_sum;                             // (level sum, grey pixels)
  std::vector<int> outline;                                    // border pixels
  std::map<std::pair<int, int>, std::pair<int, int>> shared;   // (pairs, pairs with a step)
  std::map<std::pair<int, int>, std::pair<int, int>> witness;  // one pixel pair per boundary
  std::map<std::pair<int, int>, int> soft_steps;  // boundary pairs with a step over soft_jump
};

SegmentBoundaries MeasureBoundaries(const cv::Mat& rgb, const cv::Mat& chroma,
                                    const cv::Mat& labels, int next, const FrameGeometry& g,
                                    const SegmentationOptions& options, int grey_cut,
                                    bool verified) {
  const int rows = labels.rows, cols = labels.cols;
  const bool has_height = !g.height_m.empty();
  const float jump = static_cast<float>(options.depth_jump_m);
  const int* lab = labels.ptr<int>(0);
  SegmentBoundaries sb;
  sb.chroma_sum.assign(next + 1, cv::Vec3d(0, 0, 0));
  sb.grey_sum.assign(next + 1, cv::Vec2d(0, 0));
  const float soft_jump = static_cast<float>(options.soft_depth_step_m);
  auto note = [&](int a, int b, float ha, float hb, int pa, int pb) {
    const auto key = a < b ? std::make_pair(a, b) : std::make_pair(b, a);
    auto& e = sb.shared[key];
    if (e.first == 0 && verified) {
      sb.witness[key] = a < b ? std::make_pair(pa, pb) : std::make_pair(pb, pa);
    }
    ++e.first;
    if (has_height && !(std::abs(ha - hb) <= jump)) ++e.second;
    if (verified && has_height && !(std::abs(ha - hb) <= soft_jump)) ++sb.soft_steps[key];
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
      sb.chroma_sum[l[u]] += cv::Vec3d(ch[0], ch[1], 1.0);
      if (grey_cut > 0) {
        const int level = NeutralLevel(rgb.ptr<cv::Vec3b>(v)[u]);
        if (level >= 0) sb.grey_sum[l[u]] += cv::Vec2d(level, 1.0);
      }
      const int p = v * cols + u;
      if (u + 1 < cols && l[u + 1] > 0 && l[u + 1] != l[u]) {
        note(l[u], l[u + 1], h ? h[u] : 0.0f, h ? h[u + 1] : 0.0f, p, p + 1);
      }
      if (l1 && l1[u] > 0 && l1[u] != l[u]) {
        note(l[u], l1[u], h ? h[u] : 0.0f, h1 ? h1[u] : 0.0f, p, p + cols);
      }
    }
  }
  // Outline length (border pixels) of every segment.
  sb.outline.assign(next + 1, 0);
  for (int v = 0; v < rows; ++v) {
    for (int u = 0; u < cols; ++u) {
      const int l = lab[v * cols + u];
      if (l == 0) continue;
      const bool border = u == 0 || u + 1 == cols || v == 0 || v + 1 == rows ||
                          lab[v * cols + u - 1] != l || lab[v * cols + u + 1] != l ||
                          lab[(v - 1) * cols + u] != l || lab[(v + 1) * cols + u] != l;
      sb.outline[l] += border;
    }
  }
  return sb;
}

// Joins the segments that are one object by colour and depth (*sets); with `weak_pairs`, the
// weak joins are listed there instead of made.
void JoinSegments(const SegmentBoundaries& sb, const FrameGeometry& g,
                  const SegmentationOptions& options, int grey_cut, SegmentSets* sets,
                  std::vector<std::pair<int, int>>* weak_pairs) {
  const bool has_height = !g.height_m.empty();
  const float chroma_cut = static_cast<float>(options.colour_edge_threshold);
  const auto& chroma_sum = sb.chroma_sum;
  const auto& grey_sum = sb.grey_sum;
  const auto& outline = sb.outline;
  for (const auto& [pair, counts] : sb.shared) {
    if (counts.first < 2) continue;
    const cv::Vec3d& a = chroma_sum[pair.first];
    const cv::Vec3d& b = chroma_sum[pair.second];
    const double dr = a[0] / a[2] - b[0] / b[2], dg = a[1] / a[2] - b[1] / b[2];
    bool same_colour = std::abs(dr) + std::abs(dg) < 0.6 * chroma_cut;
    // Two mostly grey segments are one colour only at one grey level.
    const cv::Vec2d& ga = grey_sum[pair.first];
    const cv::Vec2d& gb = grey_sum[pair.second];
    if (grey_cut > 0 && ga[1] > 0.5 * a[2] && gb[1] > 0.5 * b[2] &&
        std::abs(ga[0] / ga[1] - gb[0] / gb[1]) > 0.6 * grey_cut) {
      same_colour = false;
    }
    // A short shared boundary relative to the smaller outline (a hammer's head on its
    // handle, a screwdriver's shaft) rather than a long contact (two boxes side by side), or
    // with depth, no step along most of the boundary.
    const bool attached = counts.first < 0.15 * std::min(outline[pair.first], outline[pair.second]);
    const bool no_step = has_height && counts.second < 0.5 * counts.first;
    const bool continuous = attached || no_step;
    if (!options.split_by_colour || same_colour || continuous) {
      // Deferred: everything but one colour on one surface (no depth step), which only
      // colour noise can have cut.
      const bool strong = !options.split_by_colour || (same_colour && (no_step || !has_height));
      if (weak_pairs && !strong) {
        weak_pairs->push_back(pair);
        continue;
      }
      sets->Join(pair.first, pair.second);
    }
  }
}

// Final consecutive labels in *labels_io (instances below the minimum area dropped); the count.
// A group joined to others only weakly is kept when all of them together are large enough (a
// banana's green tip), so that the verification can still join it.
int FinalLabels(const std::vector<std::pair<int, int>>& weak_pairs, int next,
                const FrameGeometry& g, const SegmentationOptions& options, SegmentSets* sets,
                cv::Mat* labels_io) {
  const int rows = labels_io->rows, cols = labels_io->cols;
  int* lab = labels_io->ptr<int>(0);
  const int min_area = MinAreaPx(g, options);
  auto find = [&](int x) { return sets->Find(x); };
  std::vector<int> segment_area(next + 1, 0), area(next + 1, 0);
  for (int p = 0; p < rows * cols; ++p) ++segment_area[lab[p]];
  for (int i = 1; i <= next; ++i) area[find(i)] += segment_area[i];
  std::vector<int> joint_area = area;
  if (!weak_pairs.empty()) {
    std::vector<int> joint(next + 1);
    std::iota(joint.begin(), joint.end(), 0);
    auto find_joint = [&](int x) {
      while (joint[x] != x) x = joint[x] = joint[joint[x]];
      return x;
    };
    for (const auto& [a, b] : weak_pairs) joint[find_joint(find(a))] = find_joint(find(b));
    std::vector<int> sum(next + 1, 0);
    for (int i = 1; i <= next; ++i) {
      if (find(i) == i) sum[find_joint(i)] += area[i];
    }
    for (int i = 1; i <= next; ++i) {
      if (find(i) == i) joint_area[i] = sum[find_joint(i)];
    }
  }
  std::vector<int> final_id(next + 1, 0);
  int count = 0;
  for (int i = 1; i <= next; ++i) {
    if (find(i) == i && joint_area[i] >= min_area && area[i] >= 2) final_id[i] = ++count;
  }
  for (int i = 1; i <= next; ++i) final_id[i] = final_id[find(i)];
  for (int p = 0; p < rows * cols; ++p) lab[p] = final_id[lab[p]];
  return count;
}

// LabelInstances on continuous inputs cropped to the foreground's bounding box (`g.height_m`
// cropped likewise); labels written into a view of ws.crop_labels. With `weak` given, joins of
// differently coloured segments (or same-coloured ones across a depth step) are not made but
// recorded there (pixel indices inside the crop).
cv::Mat LabelCroppedInstances(const cv::Mat& rgb, const cv::Mat& foreground, const FrameGeometry& g,
                              const SegmentationOptions& options, const cv::Size& capacity,
                              SegmentationWorkspace& ws, int* num_labels,
                              std::vector<WeakJoin>* weak) {
  const int grey_cut = GreyCut(g, options, weak != nullptr);
  const cv::Mat cut = CutAtEdges(rgb, foreground, g, options, grey_cut, capacity, ws);
  int next = 0;
  cv::Mat labels = GrowSegments(foreground, cut, g, options, capacity, ws, &next);
  const cv::Mat chroma(foreground.rows, foreground.cols, CV_32FC2, ws.chroma.data);
  // Merge neighbours that meet on a continuous surface (no depth step along most of their
  // shared boundary: a multi-coloured tool) or that have the same colour (parts of one
  // object separated by a depth step: a duck's head over its body).
  SegmentBoundaries sb =
      MeasureBoundaries(rgb, chroma, labels, next, g, options, grey_cut, weak != nullptr);
  SegmentSets sets(next);
  std::vector<std::pair<int, int>> weak_pairs;
  JoinSegments(sb, g, options, grey_cut, &sets, weak ? &weak_pairs : nullptr);
  *num_labels = FinalLabels(weak_pairs, next, g, options, &sets, &labels);
  if (weak) {
    const int* lab = labels.ptr<int>(0);
    for (const auto& pair : weak_pairs) {
      const auto [pa, pb] = sb.witness[pair];
      const bool stepped = sb.soft_steps[pair] >= 0.5 * sb.shared[pair].first;
      if (lab[pa] > 0 && lab[pb] > 0 && lab[pa] != lab[pb]) weak->push_back({pa, pb, stepped});
    }
  }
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
    std::vector<int> owner(static_cast<size_t>(rows) * cols, 0), queue;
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
                       SegmentationWorkspace* workspace, std::vector<WeakJoin>* weak_joins) {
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
  if (weak_joins) weak_joins->clear();
  cv::Mat crop_labels = LabelCroppedInstances(rgb_crop, fg_crop, g_crop, options, capacity, ws,
                                              num_labels, weak_joins);
  SplitAtNecks(g_crop, options, &crop_labels, num_labels);
  crop_labels.copyTo(labels(box));
  // Witness pixels from crop to image indices.
  if (weak_joins) {
    for (WeakJoin& j : *weak_joins) {
      for (int* p : {&j.pixel_a, &j.pixel_b}) {
        *p = (*p / box.width + box.y) * foreground.cols + *p % box.width + box.x;
      }
    }
  }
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
