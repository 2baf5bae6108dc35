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

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

inline bool ValidDepth(float z) { return std::isfinite(z) && z > 0.0f; }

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

// Chromaticity (r, g of r+g+b); dark pixels get a neutral value so they do not make edges.
inline cv::Vec2f Chroma(const cv::Vec3b& c) {
  const float s = static_cast<float>(c[0]) + c[1] + c[2];
  if (s < 45.0f) return {1.0f / 3.0f, 1.0f / 3.0f};
  return {c[0] / s, c[1] / s};
}

// The point in B seen at pixel centre (u + 0.5, v + 0.5): from depth when valid, else from the
// ray cut with the plane z = plane_z_B.
inline Eigen::Vector3d PointInBase(const CameraModel& camera, int u, int v, float depth,
                                   double plane_z_B) {
  const PinholeIntrinsics& k = camera.intrinsics;
  const Eigen::Vector3d ray_C((u + 0.5 - k.cx_px) / k.fx_px, (v + 0.5 - k.cy_px) / k.fy_px, 1.0);
  if (ValidDepth(depth)) return camera.X_BC * (ray_C * static_cast<double>(depth));
  const Eigen::Vector3d ray_B = camera.X_BC.linear() * ray_C;
  const Eigen::Vector3d o = camera.X_BC.translation();
  const double t = std::abs(ray_B.z()) > 1e-12 ? (plane_z_B - o.z()) / ray_B.z() : 0.0;
  return o + t * ray_B;
}

}  // namespace

TablePlane TablePlaneFromExtrinsics(const Eigen::Isometry3d& X_BC) {
  TablePlane plane;
  plane.normal_C = X_BC.linear().row(2).transpose();
  plane.offset_m = X_BC.translation().z();
  return plane;
}

Eigen::Isometry3d BaseFrameFromPlane(const TablePlane& plane) {
  const Eigen::Vector3d n = plane.normal_C.normalized();
  const Eigen::Vector3d foot_C = -plane.offset_m * n;
  Eigen::Vector3d x = Eigen::Vector3d(0, -1, 0);
  x -= x.dot(n) * n;
  if (x.norm() < 1e-9) x = Eigen::Vector3d(1, 0, 0) - n.x() * n;
  x.normalize();
  const Eigen::Vector3d y = n.cross(x);
  Eigen::Isometry3d X_CB = Eigen::Isometry3d::Identity();
  X_CB.linear().col(0) = x;
  X_CB.linear().col(1) = y;
  X_CB.linear().col(2) = n;
  X_CB.translation() = foot_C;
  return X_CB.inverse();
}

absl::StatusOr<TablePlane> FitTablePlaneRansac(const cv::Mat& depth_m, const PinholeIntrinsics& k,
                                               const RansacOptions& options) {
  if (depth_m.empty() || depth_m.type() != CV_32FC1) {
    return absl::InvalidArgumentError("depth for the plane fit must be a non-empty CV_32FC1");
  }
  // Evenly strided sample of valid pixels, in C.
  int valid = 0;
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* row = depth_m.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) valid += ValidDepth(row[u]);
  }
  if (valid < 50) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth has only ", valid, " valid pixels; the plane fit needs 50"));
  }
  const int stride = std::max(1, valid / std::max(3, options.max_samples));
  std::vector<Eigen::Vector3d> pts;
  int seen = 0;
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* row = depth_m.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      if (!ValidDepth(row[u])) continue;
      if (seen++ % stride != 0) continue;
      pts.push_back(PixelToCamera(k, Eigen::Vector2d(u + 0.5, v + 0.5), row[u]));
    }
  }
  std::mt19937_64 rng(options.seed);
  std::uniform_int_distribution<size_t> pick(0, pts.size() - 1);
  int best_inliers = -1;
  Eigen::Vector3d best_n(0, 0, -1);
  double best_d = 0.0;
  for (int it = 0; it < options.iterations; ++it) {
    const Eigen::Vector3d& a = pts[pick(rng)];
    const Eigen::Vector3d& b = pts[pick(rng)];
    const Eigen::Vector3d& c = pts[pick(rng)];
    Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.norm() < 1e-12) continue;
    n.normalize();
    double d = -n.dot(a);
    if (d < 0) {  // orient toward the camera (the optical centre is above the table)
      n = -n;
      d = -d;
    }
    if (std::acos(std::clamp(-n.z(), -1.0, 1.0)) > options.max_tilt_rad) continue;
    int inliers = 0;
    for (const auto& p : pts) inliers += std::abs(n.dot(p) + d) < options.inlier_threshold_m;
    if (inliers > best_inliers) {
      best_inliers = inliers;
      best_n = n;
      best_d = d;
    }
  }
  if (best_inliers < 0.3 * static_cast<double>(pts.size())) {
    return absl::NotFoundError(absl::StrCat("no table plane found: best plane holds ",
                                            std::max(best_inliers, 0), " of ", pts.size(),
                                            " depth samples"));
  }
  // Least-squares refinement on the inliers.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> in;
  for (const auto& p : pts) {
    if (std::abs(best_n.dot(p) + best_d) < options.inlier_threshold_m) in.push_back(p);
  }
  for (const auto& p : in) mean += p;
  mean /= static_cast<double>(in.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : in) cov += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Vector3d n = eig.eigenvectors().col(0).normalized();
  if (n.dot(best_n) < 0) n = -n;
  TablePlane plane;
  plane.normal_C = n;
  plane.offset_m = -n.dot(mean);
  return plane;
}

cv::Mat HeightAboveTable(const cv::Mat& depth_m, const PinholeIntrinsics& k,
                         const TablePlane& plane) {
  cv::Mat height;
  HeightAboveTableInto(depth_m, k, plane, &height);
  return height;
}

void HeightAboveTableInto(const cv::Mat& depth_m, const PinholeIntrinsics& k,
                          const TablePlane& plane, cv::Mat* height_out) {
  height_out->create(depth_m.size(), CV_32FC1);
  cv::Mat& height = *height_out;
  const Eigen::Vector3d& n = plane.normal_C;
  std::vector<float> ax(depth_m.cols);
  for (int u = 0; u < depth_m.cols; ++u) {
    ax[u] = static_cast<float>(n.x() * (u + 0.5 - k.cx_px) / k.fx_px);
  }
  const float d = static_cast<float>(plane.offset_m);
  for (int v = 0; v < depth_m.rows; ++v) {
    const float by = static_cast<float>(n.y() * (v + 0.5 - k.cy_px) / k.fy_px + n.z());
    const float* z = depth_m.ptr<float>(v);
    float* h = height.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      h[u] = ValidDepth(z[u]) ? z[u] * (ax[u] + by) + d : kNaN;
    }
  }
}

double PixelSizeAtTable(const FrameGeometry& g) {
  const double nz = g.plane.normal_C.z();
  const double z = std::abs(nz) > 1e-9 ? std::abs(g.plane.offset_m / nz) : 1.0;
  return z / g.camera.intrinsics.fx_px;
}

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

namespace {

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

absl::StatusOr<ObjectInstance> DescribeInstance(const cv::Mat& mask_in, const cv::Mat& rgb,
                                                const FrameGeometry& g,
                                                const SegmentationOptions& options, int id,
                                                const cv::Rect& box_hint) {
  const cv::Rect roi = box_hint.area() > 0 ? box_hint : cv::boundingRect(mask_in);
  if (roi.area() == 0) {
    return absl::InvalidArgumentError(absl::StrCat("instance ", id, " has an empty mask"));
  }
  ObjectInstance o;
  o.id = id;
  // Share the caller's mask when it is already 0/255 (the pipeline's masks are), else copy.
  bool binary = mask_in.type() == CV_8UC1;
  for (int v = roi.y; binary && v < roi.y + roi.height; ++v) {
    const std::uint8_t* mk = mask_in.ptr<std::uint8_t>(v);
    for (int u = roi.x; u < roi.x + roi.width; ++u) binary &= mk[u] == 0 || mk[u] == 255;
  }
  if (binary) {
    o.mask = mask_in;
  } else {
    o.mask = cv::Mat::zeros(mask_in.size(), CV_8UC1);
    o.mask.setTo(255, mask_in);
  }
  const cv::Mat roi_mask = o.mask(roi);
  o.box = {roi.x, roi.y, roi.width, roi.height};

  // Image moments and outline.
  const cv::Moments m = cv::moments(roi_mask, true);
  o.area_px = m.m00;
  o.centroid_px = Eigen::Vector2d(roi.x + m.m10 / m.m00 + 0.5, roi.y + m.m01 / m.m00 + 0.5);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(roi_mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE, roi.tl());
  std::vector<cv::Point> outline;
  for (const auto& c : contours) outline.insert(outline.end(), c.begin(), c.end());
  o.min_area_rect = cv::minAreaRect(outline);
  cv::convexHull(outline, o.convex_hull_px);

  // Points of the visible surface in B.
  const bool has_depth = !g.depth_m.empty();
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(static_cast<size_t>(o.area_px));
  double depth_sum = 0.0;
  int depth_count = 0;
  for (int v = roi.y; v < roi.y + roi.height; ++v) {
    const std::uint8_t* mk = o.mask.ptr<std::uint8_t>(v);
    const float* z = has_depth ? g.depth_m.ptr<float>(v) : nullptr;
    for (int u = roi.x; u < roi.x + roi.width; ++u) {
      if (!mk[u]) continue;
      const float d = z ? z[u] : kNaN;
      if (has_depth && !ValidDepth(d)) continue;
      if (ValidDepth(d)) {
        depth_sum += d;
        ++depth_count;
      }
      pts.push_back(PointInBase(g.camera, u, v, d, options.rgb_only_projection_height_m));
    }
  }
  if (pts.empty()) {  // depth given but invalid everywhere on the mask: project on the table
    for (int v = roi.y; v < roi.y + roi.height; ++v) {
      for (int u = roi.x; u < roi.x + roi.width; ++u) {
        if (o.mask.at<std::uint8_t>(v, u)) {
          pts.push_back(PointInBase(g.camera, u, v, kNaN, options.rgb_only_projection_height_m));
        }
      }
    }
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  o.p_BCentroid = mean;
  if (depth_count > 0) {
    std::vector<double> zs(pts.size());
    for (size_t i = 0; i < pts.size(); ++i) zs[i] = pts[i].z();
    const size_t k = std::min(zs.size() - 1, static_cast<size_t>(0.98 * zs.size()));
    std::nth_element(zs.begin(), zs.begin() + k, zs.end());
    o.height_m = std::max(0.0, zs[k]);
  }
  const double pixel_m =
      depth_count > 0 ? depth_sum / depth_count / g.camera.intrinsics.fx_px : PixelSizeAtTable(g);

  // Principal axis of the footprint in B (PCA of x, y).
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  for (const auto& p : pts) {
    const Eigen::Vector2d d = p.head<2>() - mean.head<2>();
    cov += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  Eigen::Vector2d a = eig.eigenvectors().col(1).normalized();
  // Orient the axis so that it runs toward +u in the image (angle in (-pi/2, pi/2]).
  const Eigen::Isometry3d X_CB = g.camera.X_BC.inverse();
  auto project = [&](const Eigen::Vector2d& xy) {
    const auto uv =
        ProjectToPixel(g.camera.intrinsics, X_CB * Eigen::Vector3d(xy.x(), xy.y(), mean.z()));
    return uv.value_or(Eigen::Vector2d::Zero());
  };
  Eigen::Vector2d duv = project(mean.head<2>() + 0.01 * a) - project(mean.head<2>() - 0.01 * a);
  if (!(duv.x() > 1e-12 || (std::abs(duv.x()) <= 1e-12 && duv.y() > 0))) {
    a = -a;
    duv = -duv;
  }
  o.principal_angle_rad = std::atan2(duv.y(), duv.x());
  if (o.principal_angle_rad <= -M_PI / 2) o.principal_angle_rad += M_PI;
  if (o.principal_angle_rad > M_PI / 2) o.principal_angle_rad -= M_PI;
  const Eigen::Vector2d b(-a.y(), a.x());

  // Extents along and across the axis, and the width profile at evenly spaced stations.
  double s_min = 1e9, s_max = -1e9, t_min = 1e9, t_max = -1e9;
  std::vector<Eigen::Vector2d> st(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    const Eigen::Vector2d d = pts[i].head<2>() - mean.head<2>();
    st[i] = Eigen::Vector2d(d.dot(a), d.dot(b));
    s_min = std::min(s_min, st[i].x());
    s_max = std::max(s_max, st[i].x());
    t_min = std::min(t_min, st[i].y());
    t_max = std::max(t_max, st[i].y());
  }
  o.length_m = s_max - s_min + pixel_m;
  o.width_m = t_max - t_min + pixel_m;
  const int stations = std::max(1, options.profile_stations);
  std::vector<double> lo(stations, 1e9), hi(stations, -1e9);
  const double span = std::max(s_max - s_min, 1e-9);
  for (const auto& p : st) {
    const int k = std::clamp(static_cast<int>((p.x() - s_min) / span * stations), 0, stations - 1);
    lo[k] = std::min(lo[k], p.y());
    hi[k] = std::max(hi[k], p.y());
  }
  // Stations between pixel columns (more stations than pixels) take the nearest filled one.
  o.width_profile_m.assign(stations, 0.0);
  for (int k = 0; k < stations; ++k) {
    int src = -1;
    for (int d = 0; d < stations && src < 0; ++d) {
      if (k - d >= 0 && hi[k - d] >= lo[k - d])
        src = k - d;
      else if (k + d < stations && hi[k + d] >= lo[k + d])
        src = k + d;
    }
    if (src >= 0) o.width_profile_m[k] = hi[src] - lo[src] + pixel_m;
  }

  // Dominant colours: the most populated 8-level RGB bins, as the mean of their pixels.
  std::map<int, cv::Vec4d> bins;  // bin -> (sum r, g, b, count)
  for (int v = roi.y; v < roi.y + roi.height; ++v) {
    const std::uint8_t* mk = o.mask.ptr<std::uint8_t>(v);
    const cv::Vec3b* c = rgb.ptr<cv::Vec3b>(v);
    for (int u = roi.x; u < roi.x + roi.width; ++u) {
      if (!mk[u]) continue;
      const int bin = (c[u][0] >> 5) << 6 | (c[u][1] >> 5) << 3 | (c[u][2] >> 5);
      bins[bin] += cv::Vec4d(c[u][0], c[u][1], c[u][2], 1.0);
    }
  }
  std::vector<cv::Vec4d> sorted;
  for (const auto& [bin, s] : bins) sorted.push_back(s);
  std::sort(sorted.begin(), sorted.end(),
            [](const cv::Vec4d& x, const cv::Vec4d& y) { return x[3] > y[3]; });
  for (const auto& s : sorted) {
    if (static_cast<int>(o.dominant_colours_rgb.size()) >= options.max_dominant_colours) break;
    if (!o.dominant_colours_rgb.empty() && s[3] < 0.08 * o.area_px) break;
    o.dominant_colours_rgb.push_back(cv::Vec3b(cv::saturate_cast<uchar>(s[0] / s[3]),
                                               cv::saturate_cast<uchar>(s[1] / s[3]),
                                               cv::saturate_cast<uchar>(s[2] / s[3])));
  }
  return o;
}

}  // namespace clasp::perception
