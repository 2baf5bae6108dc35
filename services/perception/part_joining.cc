// Classifier-verified joins of weakly linked segments (part_joining.h).

#include "services/perception/part_joining.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <utility>

#include "opencv2/imgproc.hpp"
#include "services/common/status_macros.h"

namespace clasp::perception {
namespace {

// The classifier's best class score on clusters of instances (unions of labels), cached.
class ClusterScorer {
 public:
  ClusterScorer(const cv::Mat& labels, int num_labels, const cv::Mat& rgb, const FrameGeometry& g,
                const SegmentationOptions& options, const ObjectClassifier& classifier)
      : labels_(labels),
        rgb_(rgb),
        g_(g),
        options_(options),
        classifier_(classifier),
        box_(num_labels + 1),
        area_px_(num_labels + 1, 0),
        member_(num_labels + 1, false),
        pixel_area_m2_(std::pow(PixelSizeAtTable(g), 2)) {
    for (int v = 0; v < labels.rows; ++v) {
      const int* l = labels.ptr<int>(v);
      for (int u = 0; u < labels.cols; ++u) {
        if (l[u] <= 0 || l[u] > num_labels) continue;
        box_[l[u]] =
            area_px_[l[u]]++ == 0 ? cv::Rect(u, v, 1, 1) : (box_[l[u]] | cv::Rect(u, v, 1, 1));
      }
    }
    mask_ = cv::Mat::zeros(labels.size(), CV_8UC1);
  }

  // Visible area of the cluster of `members` (m^2 at the table's distance).
  double AreaM2(const std::vector<int>& members) const {
    double px = 0.0;
    for (int m : members) px += area_px_[m];
    return px * pixel_area_m2_;
  }

  // The best class score of the cluster of `members` (sorted labels); 0 when it cannot be
  // described.
  absl::StatusOr<double> Score(const std::vector<int>& members) {
    if (auto it = cache_.find(members); it != cache_.end()) return it->second;
    cv::Rect box;
    for (int m : members) {
      box = box.area() == 0 ? box_[m] : (box | box_[m]);
      member_[m] = true;
    }
    for (int v = box.y; v < box.y + box.height; ++v) {
      const int* l = labels_.ptr<int>(v);
      std::uint8_t* out = mask_.ptr<std::uint8_t>(v);
      for (int u = box.x; u < box.x + box.width; ++u) out[u] = l[u] > 0 && member_[l[u]] ? 255 : 0;
    }
    for (int m : members) member_[m] = false;
    double best = 0.0;
    absl::StatusOr<ObjectInstance> o = DescribeInstance(mask_, rgb_, g_, options_, 1, box);
    if (o.ok()) {
      ASSIGN_OR_RETURN(const ClassScores scores,
                       classifier_.Score(ExtractFeatures(*o, rgb_, g_.height_m)));
      best = *std::max_element(scores.begin(), scores.end());
    }
    mask_(box).setTo(0);
    cache_[members] = best;
    return best;
  }

 private:
  const cv::Mat& labels_;
  const cv::Mat& rgb_;
  const FrameGeometry& g_;
  const SegmentationOptions& options_;
  const ObjectClassifier& classifier_;
  std::vector<cv::Rect> box_;
  std::vector<int> area_px_;
  std::vector<bool> member_;
  double pixel_area_m2_;
  cv::Mat mask_;
  std::map<std::vector<int>, double> cache_;
};

using Links = std::map<std::pair<int, int>, bool>;  // (a, b) -> stepped

// One union-find over instance labels 1..n.
struct Clusters {
  explicit Clusters(int n) : parent(n + 1) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  // The labels of the cluster with root `root`, sorted.
  std::vector<int> Members(int root) {
    std::vector<int> m;
    for (int i = 1; i < static_cast<int>(parent.size()); ++i) {
      if (Find(i) == root) m.push_back(i);
    }
    return m;
  }
  std::vector<int> parent;
};

// The weak links between distinct instances of `labels` (1..n); a pair is stepped only when
// every link between them is.
Links CollectLinks(const std::vector<WeakJoin>& weak_joins, const cv::Mat& labels, int n) {
  Links links;
  const int total = labels.rows * labels.cols;
  for (const WeakJoin& j : weak_joins) {
    if (j.pixel_a < 0 || j.pixel_b < 0 || j.pixel_a >= total || j.pixel_b >= total) continue;
    const int a = labels.ptr<int>(0)[j.pixel_a], b = labels.ptr<int>(0)[j.pixel_b];
    if (a <= 0 || b <= 0 || a > n || b > n || a == b) continue;
    const auto [it, added] = links.emplace(std::minmax(a, b), j.stepped);
    if (!added) it->second = it->second && j.stepped;
  }
  return links;
}

// Occlusion links: two instances of one colour that both lie under the same instance (a depth
// step over occluder_step_m, up onto it, along most of their boundary with it) may be the
// pieces of one object that another lies across (a hammer's handle under scissors). Added to
// `links` as stepped links, so that they join only on the classifier's word.
void AddOcclusionLinks(const cv::Mat& rgb, const FrameGeometry& g,
                       const SegmentationOptions& options, const cv::Mat& labels, int n,
                       Links* links) {
  if (g.height_m.empty()) return;
  const float step = static_cast<float>(options.occluder_step_m);
  // Boundary pixel pairs between instances: all, and those where the second is higher.
  std::map<std::pair<int, int>, std::pair<int, int>> boundary;  // (lower, upper) -> (n, up)
  std::vector<cv::Vec4d> colour(n + 1, cv::Vec4d(0, 0, 0, 0));  // r, g chroma, grey, pixels
  auto note = [&](int a, int b, float ha, float hb) {
    if (a == b || a <= 0 || b <= 0 || a > n || b > n) return;
    auto& ab = boundary[{a, b}];
    auto& ba = boundary[{b, a}];
    ++ab.first;
    ++ba.first;
    if (hb - ha > step) ++ab.second;
    if (ha - hb > step) ++ba.second;
  };
  for (int v = 0; v < labels.rows; ++v) {
    const int* l = labels.ptr<int>(v);
    const int* l1 = v + 1 < labels.rows ? labels.ptr<int>(v + 1) : nullptr;
    const float* h = g.height_m.ptr<float>(v);
    const float* h1 = l1 ? g.height_m.ptr<float>(v + 1) : nullptr;
    const cv::Vec3b* c = rgb.ptr<cv::Vec3b>(v);
    for (int u = 0; u < labels.cols; ++u) {
      if (l[u] <= 0 || l[u] > n) continue;
      const double sum = std::max(1.0, 1.0 * c[u][0] + c[u][1] + c[u][2]);
      colour[l[u]] += cv::Vec4d(c[u][0] / sum, c[u][1] / sum, sum / 3.0, 1.0);
      if (u + 1 < labels.cols && l[u + 1] != l[u]) note(l[u], l[u + 1], h[u], h[u + 1]);
      if (l1 && l1[u] != l[u]) note(l[u], l1[u], h[u], h1[u]);
    }
  }
  // Instances under each instance.
  std::map<int, std::vector<int>> under;
  for (const auto& [pair, counts] : boundary) {
    if (counts.first >= 4 && counts.second >= 0.5 * counts.first) {
      under[pair.second].push_back(pair.first);
    }
  }
  const double chroma_cut = options.colour_edge_threshold;
  for (const auto& [upper, lower] : under) {
    for (size_t i = 0; i < lower.size(); ++i) {
      for (size_t j = i + 1; j < lower.size(); ++j) {
        const cv::Vec4d a = colour[lower[i]] / colour[lower[i]][3];
        const cv::Vec4d b = colour[lower[j]] / colour[lower[j]][3];
        const bool same_colour = std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) < 0.6 * chroma_cut &&
                                 std::abs(a[2] - b[2]) < 0.6 * options.grey_edge_threshold;
        if (!same_colour || boundary.count({lower[i], lower[j]}) > 0) continue;
        links->emplace(std::minmax(lower[i], lower[j]), true);
      }
    }
  }
}

// Instances with a pixel in `region` take every weak neighbour, transitively.
void JoinInRegion(const Links& links, const cv::Mat& labels, int n, const cv::Mat& region,
                  Clusters* clusters) {
  std::vector<bool> forced(n + 1, false);
  const cv::Rect box = cv::boundingRect(region);
  for (int v = box.y; v < box.y + box.height; ++v) {
    const int* l = labels.ptr<int>(v);
    const std::uint8_t* r = region.ptr<std::uint8_t>(v);
    for (int u = box.x; u < box.x + box.width; ++u) {
      if (r[u] && l[u] > 0 && l[u] <= n) forced[l[u]] = true;
    }
  }
  for (bool changed = true; changed;) {
    changed = false;
    for (const auto& [link, stepped] : links) {
      const int ra = clusters->Find(link.first), rb = clusters->Find(link.second);
      if (ra == rb || !(forced[ra] || forced[rb])) continue;
      clusters->parent[ra] = rb;
      forced[rb] = true;
      changed = true;
    }
  }
}

// The best join among the current clusters' links ({0, 0} when none may be made): fragments
// first (the best-recognised union), then the join that lifts the weaker side's score most.
absl::StatusOr<std::pair<int, int>> BestJoin(const Links& links, const SegmentationOptions& options,
                                             ClusterScorer* scorer, Clusters* clusters) {
  Links cluster_links;
  for (const auto& [link, stepped] : links) {
    const int ra = clusters->Find(link.first), rb = clusters->Find(link.second);
    if (ra == rb) continue;
    const auto [it, added] = cluster_links.emplace(std::minmax(ra, rb), stepped);
    if (!added) it->second = it->second && stepped;
  }
  double best_priority = -std::numeric_limits<double>::infinity();
  std::pair<int, int> best{0, 0};
  for (const auto& [pair, stepped] : cluster_links) {
    const std::vector<int> ma = clusters->Members(pair.first);
    const std::vector<int> mb = clusters->Members(pair.second);
    std::vector<int> mab = ma;
    mab.insert(mab.end(), mb.begin(), mb.end());
    std::sort(mab.begin(), mab.end());
    // A fragment needs only the union's score; two parts need all three.
    ASSIGN_OR_RETURN(const double sab, scorer->Score(mab));
    double priority;
    if (std::min(scorer->AreaM2(ma), scorer->AreaM2(mb)) < options.min_part_area_m2) {
      priority = 2.0 + sab;  // a fragment joins its best-recognised neighbour
    } else {
      ASSIGN_OR_RETURN(const double sa, scorer->Score(ma));
      ASSIGN_OR_RETURN(const double sb, scorer->Score(mb));
      const bool joins = sab >= std::min(sa, sb) &&
                         (!stepped || sab >= std::max(sa, sb) - options.stepped_join_score_drop);
      if (!joins) continue;  // two objects: kept apart
      priority = sab - std::min(sa, sb);
    }
    if (priority > best_priority) {
      best_priority = priority;
      best = pair;
    }
  }
  return best;
}

// Consecutive labels, in the order of each cluster's first label; the count.
int Renumber(int n, Clusters* clusters, cv::Mat* labels) {
  std::vector<int> new_id(n + 1, 0);
  int next = 0;
  for (int i = 1; i <= n; ++i) {
    const int root = clusters->Find(i);
    if (new_id[root] == 0) new_id[root] = ++next;
    new_id[i] = new_id[root];
  }
  if (next == n) return n;
  for (int v = 0; v < labels->rows; ++v) {
    int* l = labels->ptr<int>(v);
    for (int u = 0; u < labels->cols; ++u) {
      if (l[u] > 0 && l[u] <= n) l[u] = new_id[l[u]];
    }
  }
  return next;
}

}  // namespace

absl::Status JoinPartsByClassifier(const std::vector<WeakJoin>& weak_joins, const cv::Mat& rgb,
                                   const FrameGeometry& geometry,
                                   const SegmentationOptions& options,
                                   const ObjectClassifier& classifier,
                                   const cv::Mat& always_join_region, cv::Mat* labels,
                                   int* num_labels) {
  if (!classifier.trained()) {
    return absl::FailedPreconditionError("JoinPartsByClassifier needs a trained classifier");
  }
  const int n = *num_labels;
  Links links = CollectLinks(weak_joins, *labels, n);
  AddOcclusionLinks(rgb, geometry, options, *labels, n, &links);
  if (links.empty()) return absl::OkStatus();
  Clusters clusters(n);
  if (!always_join_region.empty()) {
    JoinInRegion(links, *labels, n, always_join_region, &clusters);
  }
  // Greedy, one join at a time, until every remaining join would leave the union recognised
  // worse than one of its sides.
  ClusterScorer scorer(*labels, n, rgb, geometry, options, classifier);
  for (;;) {
    ASSIGN_OR_RETURN(const auto join, BestJoin(links, options, &scorer, &clusters));
    if (join.first == 0) break;
    clusters.parent[join.first] = join.second;
  }
  *num_labels = Renumber(n, &clusters, labels);
  return absl::OkStatus();
}

}  // namespace clasp::perception
