#include "services/simulator/render/renderer.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "services/common/splitmix64.h"
#include "services/simulator/render/pooled_mat_allocator.h"
#include "services/simulator/render/tessellation.h"

namespace clasp::render {
namespace {

using internal::UnitMesh;

// Screen positions are snapped to 1/256 px so that edge functions are exact integers: shared
// edges then rasterise watertight under the top-left rule, and results are bit-reproducible.
constexpr int kSubpixelBits = 8;
constexpr std::int64_t kSubpixel = std::int64_t{1} << kSubpixelBits;
constexpr std::int64_t kHalfSubpixel = kSubpixel / 2;
// Triangles are clipped to the view frustum widened by this margin, which bounds the fixed-point
// coordinates (|x| < 2^21 for a 4096 px image) so that edge products fit in 64 bits.
constexpr double kGuardBandPx = 64.0;
constexpr int kNumClipPlanes = 5;
// Capacity of a clipped polygon (a triangle clipped by 5 planes has at most 8 vertices; the
// margin absorbs rounding on nearly degenerate triangles).
constexpr int kMaxPolygon = 24;
// Per-thread buffers are kept between renders up to this many pixels (about 12 MB).
constexpr size_t kMaxRetainedScratchPixels = size_t{1} << 20;

// A vertex in the camera frame C with its shading intensity.
struct CameraVertex {
  Eigen::Vector3d p_C;
  double intensity;
};

// A projected vertex: fixed-point pixel position, 1/z and intensity/z (both affine in screen
// space, which makes depth and shading interpolation perspective-correct).
struct RasterVertex {
  std::int64_t x;
  std::int64_t y;
  double inv_z;
  double intensity_over_z;
};

// The per-call render target: the z-buffer holds 1/z (0 = empty, larger = nearer).
struct Target {
  int width;
  int height;
  float* inv_z;
  std::int32_t* shape_index;
  float* intensity_over_z;  // intensity/z of the nearest surface (perspective-correct shading)
};

// Everything constant during one render.
struct View {
  PinholeIntrinsics k;
  // Inside iff n·p + d >= 0, with unit n (so the value is a distance in metres).
  std::array<Eigen::Vector4d, kNumClipPlanes> planes;
  Eigen::Vector3d light_C;  // unit direction the light travels, camera frame
  double ambient;
};

// Per-thread scratch buffers, reused between renders.
struct Scratch {
  std::vector<Eigen::Vector3d> p_C;
  std::vector<double> intensity;
  std::vector<std::uint8_t> outside_mask;
  std::vector<RasterVertex> raster;
  std::vector<float> inv_z;
  std::vector<std::int32_t> shape_index;
  std::vector<float> intensity_over_z;
};

Scratch& ThreadScratch() {
  thread_local Scratch scratch;
  return scratch;
}

std::int64_t FloorDiv(std::int64_t a, std::int64_t b) {
  return a >= 0 ? a / b : -((-a + b - 1) / b);
}
std::int64_t CeilDiv(std::int64_t a, std::int64_t b) { return -FloorDiv(-a, b); }

bool AllFinite(const Eigen::Isometry3d& X) { return X.matrix().allFinite(); }

bool IsRigid(const Eigen::Isometry3d& X) {
  const Eigen::Matrix3d R = X.linear();
  return ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-5) &&
         R.determinant() > 0.0;
}

std::string VecStr(const Eigen::Vector3d& v) {
  return absl::StrCat("(", v.x(), ", ", v.y(), ", ", v.z(), ")");
}

bool NonNegativeFinite(double x) { return std::isfinite(x) && x >= 0.0; }

absl::Status ValidateShape(const Shape& s, int i) {
  const std::string name = absl::StrCat("shapes[", i, "]");
  if (!AllFinite(s.X_BS) || !IsRigid(s.X_BS)) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, ".X_BS must be finite with an orthonormal rotation"));
  }
  switch (s.kind) {
    case ShapeKind::kBox:
      if (!s.box_size_m.allFinite() || (s.box_size_m.array() < 0.0).any()) {
        return absl::InvalidArgumentError(absl::StrCat(
            name, ".box_size_m must be finite and non-negative, got ", VecStr(s.box_size_m)));
      }
      return absl::OkStatus();
    case ShapeKind::kCylinder:
    case ShapeKind::kCapsule:
      if (!NonNegativeFinite(s.length_m)) {
        return absl::InvalidArgumentError(
            absl::StrCat(name, ".length_m must be finite and non-negative, got ", s.length_m));
      }
      [[fallthrough]];
    case ShapeKind::kSphere:
      if (!NonNegativeFinite(s.radius_m)) {
        return absl::InvalidArgumentError(
            absl::StrCat(name, ".radius_m must be finite and non-negative, got ", s.radius_m));
      }
      return absl::OkStatus();
    case ShapeKind::kMesh: {
      const int n = static_cast<int>(s.mesh_vertices_m.size());
      for (int v = 0; v < n; ++v) {
        if (!s.mesh_vertices_m[v].allFinite()) {
          return absl::InvalidArgumentError(
              absl::StrCat(name, ".mesh_vertices_m[", v, "] must be finite"));
        }
      }
      for (size_t t = 0; t < s.mesh_triangles.size(); ++t) {
        for (int idx : s.mesh_triangles[t]) {
          if (idx < 0 || idx >= n) {
            return absl::InvalidArgumentError(absl::StrCat(
                name, ".mesh_triangles[", t, "] has vertex index ", idx, " outside [0, ", n, ")"));
          }
        }
      }
      return absl::OkStatus();
    }
  }
  return absl::InvalidArgumentError(
      absl::StrCat(name, ".kind is not a ShapeKind: ", static_cast<int>(s.kind)));
}

absl::Status ValidateOptions(const RenderOptions& o) {
  if (!o.light_direction_B.allFinite() || o.light_direction_B.norm() < 1e-12) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.light_direction_B must be finite and non-zero, got ",
                     VecStr(o.light_direction_B)));
  }
  if (!(o.ambient >= 0.0 && o.ambient <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.ambient must be in [0, 1], got ", o.ambient));
  }
  if (!(std::isfinite(o.near_m) && o.near_m > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.near_m must be positive and finite, got ", o.near_m));
  }
  if (o.curve_segments < 8 || o.curve_segments > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.curve_segments must be in [8, 256], got ", o.curve_segments));
  }
  if (!NonNegativeFinite(o.rgb_noise_stddev)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "options.rgb_noise_stddev must be finite and non-negative, got ", o.rgb_noise_stddev));
  }
  if (!NonNegativeFinite(o.depth_noise_stddev_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("options.depth_noise_stddev_m must be finite and non-negative, got ",
                     o.depth_noise_stddev_m));
  }
  return absl::OkStatus();
}

View MakeView(const CameraModel& camera, const RenderOptions& options) {
  View view;
  view.k = camera.intrinsics;
  const PinholeIntrinsics& k = camera.intrinsics;
  const double g = kGuardBandPx;
  // u = fx x / z + cx >= -g  <=>  fx x + (cx + g) z >= 0, and likewise for the other sides.
  view.planes[0] = Eigen::Vector4d(0.0, 0.0, 1.0, -options.near_m);
  view.planes[1] = Eigen::Vector4d(k.fx_px, 0.0, k.cx_px + g, 0.0);
  view.planes[2] = Eigen::Vector4d(-k.fx_px, 0.0, k.width_px + g - k.cx_px, 0.0);
  view.planes[3] = Eigen::Vector4d(0.0, k.fy_px, k.cy_px + g, 0.0);
  view.planes[4] = Eigen::Vector4d(0.0, -k.fy_px, k.height_px + g - k.cy_px, 0.0);
  for (Eigen::Vector4d& plane : view.planes) plane /= plane.head<3>().norm();
  view.light_C = camera.X_BC.linear().transpose() * options.light_direction_B.normalized();
  view.ambient = options.ambient;
  return view;
}

double PlaneDistance(const Eigen::Vector4d& plane, const Eigen::Vector3d& p) {
  return plane.head<3>().dot(p) + plane[3];
}

std::uint8_t OutsideMask(const View& view, const Eigen::Vector3d& p_C) {
  std::uint8_t mask = 0;
  for (int i = 0; i < kNumClipPlanes; ++i) {
    if (PlaneDistance(view.planes[i], p_C) < 0.0) mask |= static_cast<std::uint8_t>(1u << i);
  }
  return mask;
}

RasterVertex Project(const PinholeIntrinsics& k, const Eigen::Vector3d& p_C, double intensity) {
  RasterVertex r;
  r.inv_z = 1.0 / p_C.z();
  const double u = k.fx_px * p_C.x() * r.inv_z + k.cx_px;
  const double v = k.fy_px * p_C.y() * r.inv_z + k.cy_px;
  r.x = std::llround(u * kSubpixel);
  r.y = std::llround(v * kSubpixel);
  r.intensity_over_z = intensity * r.inv_z;
  return r;
}

// An edge p→q of a triangle whose interior has positive edge values. The top-left rule: pixels
// exactly on a top edge (horizontal, interior below) or a left edge (going up in the image,
// which has v down) belong to the triangle; on other edges they do not (bias -1).
struct Edge {
  std::int64_t step_x;  // change per pixel to the right
  std::int64_t step_y;  // change per pixel down
  std::int64_t bias;
  std::int64_t start;  // value at the first pixel centre of the bounding box, biased
};

Edge MakeEdge(const RasterVertex& p, const RasterVertex& q, std::int64_t x0, std::int64_t y0) {
  const std::int64_t dx = q.x - p.x;
  const std::int64_t dy = q.y - p.y;
  Edge e;
  e.step_x = -dy * kSubpixel;
  e.step_y = dx * kSubpixel;
  const bool top_left = (dy == 0 && dx > 0) || dy < 0;
  e.bias = top_left ? 0 : -1;
  e.start = dx * (y0 - p.y) - dy * (x0 - p.x) + e.bias;
  return e;
}

// Z-buffers one projected triangle into the target (either winding).
void RasterizeTriangle(const Target& t, RasterVertex a, RasterVertex b, RasterVertex c,
                       std::int32_t shape_index) {
  std::int64_t area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
  if (area == 0) return;
  if (area < 0) {
    std::swap(b, c);
    area = -area;
  }
  // Pixels whose centres (col + 0.5, row + 0.5) lie in the bounding box, clamped to the image.
  const std::int64_t min_x = std::min({a.x, b.x, c.x});
  const std::int64_t max_x = std::max({a.x, b.x, c.x});
  const std::int64_t min_y = std::min({a.y, b.y, c.y});
  const std::int64_t max_y = std::max({a.y, b.y, c.y});
  const std::int64_t col0 = std::max<std::int64_t>(0, CeilDiv(min_x - kHalfSubpixel, kSubpixel));
  const std::int64_t col1 =
      std::min<std::int64_t>(t.width - 1, FloorDiv(max_x - kHalfSubpixel, kSubpixel));
  const std::int64_t row0 = std::max<std::int64_t>(0, CeilDiv(min_y - kHalfSubpixel, kSubpixel));
  const std::int64_t row1 =
      std::min<std::int64_t>(t.height - 1, FloorDiv(max_y - kHalfSubpixel, kSubpixel));
  if (col0 > col1 || row0 > row1) return;

  // Edge k is opposite vertex k; its unbiased value is area × (barycentric weight of k).
  const std::int64_t x0 = col0 * kSubpixel + kHalfSubpixel;
  const std::int64_t y0 = row0 * kSubpixel + kHalfSubpixel;
  const Edge e0 = MakeEdge(b, c, x0, y0);
  const Edge e1 = MakeEdge(c, a, x0, y0);
  const Edge e2 = MakeEdge(a, b, x0, y0);
  const double inv_area = 1.0 / static_cast<double>(area);
  const double iz_a = a.inv_z;
  const double diz_b = (b.inv_z - a.inv_z) * inv_area;
  const double diz_c = (c.inv_z - a.inv_z) * inv_area;
  const double ioz_a = a.intensity_over_z;
  const double dioz_b = (b.intensity_over_z - a.intensity_over_z) * inv_area;
  const double dioz_c = (c.intensity_over_z - a.intensity_over_z) * inv_area;

  std::int64_t r0 = e0.start, r1 = e1.start, r2 = e2.start;
  const std::int64_t last = col1 - col0;
  for (std::int64_t row = row0; row <= row1; ++row) {
    // The span of columns (offsets from col0) where all three edge values are >= 0, solved
    // exactly in integers, so the inner loop visits covered pixels only.
    std::int64_t lo = 0, hi = last;
    auto restrict_span = [&lo, &hi](std::int64_t w, std::int64_t step) {
      if (step > 0) {
        lo = std::max(lo, CeilDiv(-w, step));
      } else if (step < 0) {
        hi = std::min(hi, FloorDiv(w, -step));
      } else if (w < 0) {
        hi = -1;
      }
    };
    restrict_span(r0, e0.step_x);
    restrict_span(r1, e1.step_x);
    restrict_span(r2, e2.step_x);
    if (lo <= hi) {
      float* z_row = t.inv_z + row * t.width + col0;
      std::int32_t* id_row = t.shape_index + row * t.width + col0;
      float* i_row = t.intensity_over_z + row * t.width + col0;
      std::int64_t w1 = r1 + lo * e1.step_x - e1.bias;
      std::int64_t w2 = r2 + lo * e2.step_x - e2.bias;
      for (std::int64_t col = lo; col <= hi; ++col) {
        const double l1 = static_cast<double>(w1);
        const double l2 = static_cast<double>(w2);
        const float inv_z = static_cast<float>(iz_a + l1 * diz_b + l2 * diz_c);
        if (inv_z > z_row[col]) {
          z_row[col] = inv_z;
          id_row[col] = shape_index;
          i_row[col] = static_cast<float>(ioz_a + l1 * dioz_b + l2 * dioz_c);
        }
        w1 += e1.step_x;
        w2 += e2.step_x;
      }
    }
    r0 += e0.step_y;
    r1 += e1.step_y;
    r2 += e2.step_y;
  }
}

// Clips a convex polygon (in place, capacity kMaxPolygon) against the planes in `mask`
// (Sutherland–Hodgman); returns the new vertex count (< 3 when nothing is left).
int ClipPolygon(const View& view, std::uint8_t mask, CameraVertex* poly, int n) {
  CameraVertex buffer[kMaxPolygon];
  for (int plane = 0; plane < kNumClipPlanes && n >= 3; ++plane) {
    if ((mask & (1u << plane)) == 0) continue;
    int out = 0;
    for (int i = 0; i < n && out <= kMaxPolygon - 2; ++i) {
      const CameraVertex& cur = poly[i];
      const CameraVertex& next = poly[(i + 1) % n];
      const double d_cur = PlaneDistance(view.planes[plane], cur.p_C);
      const double d_next = PlaneDistance(view.planes[plane], next.p_C);
      if (d_cur >= 0.0) buffer[out++] = cur;
      if ((d_cur >= 0.0) != (d_next >= 0.0)) {
        const double s = d_cur / (d_cur - d_next);
        buffer[out++] = {cur.p_C + s * (next.p_C - cur.p_C),
                         cur.intensity + s * (next.intensity - cur.intensity)};
      }
    }
    std::copy(buffer, buffer + out, poly);
    n = out;
  }
  return n;
}

double Shade(const View& view, double n_dot_minus_light) {
  return view.ambient + (1.0 - view.ambient) * std::max(0.0, n_dot_minus_light);
}

// Radius of a sphere about the shape frame's origin that contains the shape.
double BoundingRadius(const Shape& s) {
  switch (s.kind) {
    case ShapeKind::kBox:
      return 0.5 * s.box_size_m.norm();
    case ShapeKind::kSphere:
      return s.radius_m;
    case ShapeKind::kCylinder:
      return std::hypot(s.radius_m, 0.5 * s.length_m);
    case ShapeKind::kCapsule:
      return s.radius_m + 0.5 * s.length_m;
    case ShapeKind::kMesh: {
      double r = 0.0;
      for (const Eigen::Vector3d& v : s.mesh_vertices_m) r = std::max(r, v.norm());
      return r;
    }
  }
  return 0.0;
}

// Tessellates, transforms, culls, clips and rasterises one shape.
void DrawShape(const View& view, const internal::UnitMeshes& meshes, const Shape& shape,
               const Eigen::Isometry3d& X_CB, std::int32_t shape_index, Scratch& scratch,
               const Target& target) {
  const Eigen::Isometry3d X_CS = X_CB * shape.X_BS;
  const Eigen::Matrix3d R_CS = X_CS.linear();
  const Eigen::Vector3d p_CSo = X_CS.translation();

  // Whole-shape culling by its bounding sphere against the frustum planes.
  const double radius = BoundingRadius(shape);
  for (const Eigen::Vector4d& plane : view.planes) {
    if (PlaneDistance(plane, p_CSo) < -radius) return;
  }

  // Vertices in the camera frame with their Gouraud intensity (flat meshes: per face, below).
  const bool is_mesh = shape.kind == ShapeKind::kMesh;
  const UnitMesh* unit = nullptr;
  Eigen::Vector3d scale = Eigen::Vector3d::Constant(shape.radius_m);
  switch (shape.kind) {
    case ShapeKind::kBox:
      unit = &meshes.box;
      scale = shape.box_size_m;
      break;
    case ShapeKind::kSphere:
      unit = &meshes.sphere;
      break;
    case ShapeKind::kCylinder:
      unit = &meshes.cylinder;
      break;
    case ShapeKind::kCapsule:
      unit = &meshes.capsule;
      break;
    case ShapeKind::kMesh:
      break;
  }
  const size_t num_vertices = is_mesh ? shape.mesh_vertices_m.size() : unit->dir.size();
  scratch.p_C.resize(num_vertices);
  scratch.intensity.resize(num_vertices);
  scratch.outside_mask.resize(num_vertices);
  scratch.raster.resize(num_vertices);
  const Eigen::Vector3d minus_light_S = -(R_CS.transpose() * view.light_C);
  const double half_length = 0.5 * shape.length_m;
  for (size_t i = 0; i < num_vertices; ++i) {
    Eigen::Vector3d p_S;
    double intensity = 1.0;
    if (is_mesh) {
      p_S = shape.mesh_vertices_m[i];
    } else {
      p_S = unit->dir[i].cwiseProduct(scale);
      p_S.z() += unit->z_sign[i] * half_length;
      intensity = Shade(view, unit->normal[i].dot(minus_light_S));
    }
    const Eigen::Vector3d p_C = R_CS * p_S + p_CSo;
    scratch.p_C[i] = p_C;
    scratch.intensity[i] = intensity;
    scratch.outside_mask[i] = OutsideMask(view, p_C);
    if (scratch.outside_mask[i] == 0) scratch.raster[i] = Project(view.k, p_C, intensity);
  }

  const size_t num_triangles = is_mesh ? shape.mesh_triangles.size() : unit->triangles.size();
  for (size_t t = 0; t < num_triangles; ++t) {
    const std::array<int, 3>& tri = is_mesh ? shape.mesh_triangles[t] : unit->triangles[t];
    const int ia = tri[0], ib = tri[1], ic = tri[2];
    const std::uint8_t ma = scratch.outside_mask[ia];
    const std::uint8_t mb = scratch.outside_mask[ib];
    const std::uint8_t mc = scratch.outside_mask[ic];
    // All three vertices outside one plane: invisible.
    if ((ma & mb & mc) != 0) continue;
    // Back-face (and edge-on) culling: the camera sits at the origin of C.
    const Eigen::Vector3d& pa = scratch.p_C[ia];
    const Eigen::Vector3d& pb = scratch.p_C[ib];
    const Eigen::Vector3d& pc = scratch.p_C[ic];
    const Eigen::Vector3d n_C = (pb - pa).cross(pc - pa);
    if (n_C.dot(pa) >= 0.0) continue;

    double ia_i = scratch.intensity[ia], ib_i = scratch.intensity[ib], ic_i = scratch.intensity[ic];
    if (is_mesh) {
      const double face = Shade(view, -n_C.normalized().dot(view.light_C));
      ia_i = ib_i = ic_i = face;
    }
    if ((ma | mb | mc) == 0) {
      RasterVertex ra = scratch.raster[ia], rb = scratch.raster[ib], rc = scratch.raster[ic];
      if (is_mesh) {
        ra.intensity_over_z = ia_i * ra.inv_z;
        rb.intensity_over_z = ib_i * rb.inv_z;
        rc.intensity_over_z = ic_i * rc.inv_z;
      }
      RasterizeTriangle(target, ra, rb, rc, shape_index);
      continue;
    }
    // Crossing a clip plane (e.g. the table passing under the camera): clip, then fan.
    CameraVertex poly[kMaxPolygon] = {{pa, ia_i}, {pb, ib_i}, {pc, ic_i}};
    const int n = ClipPolygon(view, ma | mb | mc, poly, 3);
    if (n < 3) continue;
    const RasterVertex r0 = Project(view.k, poly[0].p_C, poly[0].intensity);
    RasterVertex prev = Project(view.k, poly[1].p_C, poly[1].intensity);
    for (int i = 2; i < n; ++i) {
      const RasterVertex cur = Project(view.k, poly[i].p_C, poly[i].intensity);
      RasterizeTriangle(target, r0, prev, cur, shape_index);
      prev = cur;
    }
  }
}

// splitmix64 draws (services/common/splitmix64.h): noise reproducible on any platform.
struct NoiseSource {
  std::uint64_t state;
  std::uint64_t Next() { return SplitMix64Next(state); }
  // Uniform in (0, 1].
  double Uniform() { return (static_cast<double>(Next() >> 11) + 1.0) * 0x1.0p-53; }
  // Standard normal by the Box–Muller transform.
  double Gaussian() {
    constexpr double kTwoPi = 6.28318530717958647692;
    return std::sqrt(-2.0 * std::log(Uniform())) * std::cos(kTwoPi * Uniform());
  }
};

std::uint8_t ToByte(double value) {
  return static_cast<std::uint8_t>(std::clamp(value + 0.5, 0.0, 255.0));
}

}  // namespace

absl::StatusOr<RenderedFrame> Renderer::Render(const std::vector<Shape>& shapes,
                                               const CameraModel& camera) const {
  return Render(shapes, camera, RenderOptions{});
}

absl::StatusOr<RenderedFrame> Renderer::Render(const std::vector<Shape>& shapes,
                                               const CameraModel& camera,
                                               const RenderOptions& options) const {
  RenderedFrame frame;
  if (absl::Status s = RenderInto(shapes, camera, options, frame); !s.ok()) return s;
  return frame;
}

absl::Status Renderer::RenderInto(const std::vector<Shape>& shapes, const CameraModel& camera,
                                  const RenderOptions& options, RenderedFrame& frame) const {
  // Validate everything before touching any buffer.
  if (absl::Status s = ValidateIntrinsics(camera.intrinsics); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("camera.", s.message()));
  }
  if (!AllFinite(camera.X_BC) || !IsRigid(camera.X_BC)) {
    return absl::InvalidArgumentError("camera.X_BC must be finite with an orthonormal rotation");
  }
  if (absl::Status s = ValidateOptions(options); !s.ok()) return s;
  for (size_t i = 0; i < shapes.size(); ++i) {
    if (absl::Status s = ValidateShape(shapes[i], static_cast<int>(i)); !s.ok()) return s;
  }

  // Per-thread buffers (warm after the first frame): 1/z, shape index, intensity/z.
  const int width = camera.intrinsics.width_px;
  const int height = camera.intrinsics.height_px;
  const size_t num_pixels = static_cast<size_t>(width) * height;
  Scratch& scratch = ThreadScratch();
  scratch.inv_z.assign(num_pixels, 0.0f);
  scratch.shape_index.resize(num_pixels);
  scratch.intensity_over_z.resize(num_pixels);
  const Target target{width, height, scratch.inv_z.data(), scratch.shape_index.data(),
                      scratch.intensity_over_z.data()};

  // Rasterise every shape in order (ties in depth keep the earlier shape).
  const View view = MakeView(camera, options);
  const internal::UnitMeshes& meshes = internal::GetUnitMeshes(options.curve_segments);
  const Eigen::Isometry3d X_CB = camera.X_BC.inverse(Eigen::Isometry);
  for (size_t i = 0; i < shapes.size(); ++i) {
    DrawShape(view, meshes, shapes[i], X_CB, static_cast<std::int32_t>(i), scratch, target);
  }

  // Resolve into the outputs, each written once: 1/z → z (NaN where empty), shape index →
  // instance id, intensity → shaded colour. An empty pixel has 1/z = 0 and a stale index.
  // New images come from the recycling allocator (create() keeps matching ones as they are).
  for (cv::Mat* image : {&frame.rgb, &frame.depth, &frame.instance}) {
    image->allocator = internal::PooledMatAllocator::Get();
  }
  frame.rgb.create(height, width, CV_8UC3);
  frame.depth.create(height, width, CV_32FC1);
  frame.instance.create(height, width, CV_32SC1);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const cv::Vec3b bg = options.background_rgb;
  for (int row = 0; row < height; ++row) {
    float* depth = frame.depth.ptr<float>(row);
    std::int32_t* instance = frame.instance.ptr<std::int32_t>(row);
    std::uint8_t* rgb = frame.rgb.ptr<std::uint8_t>(row);
    const size_t offset = static_cast<size_t>(row) * width;
    const float* inv_z = scratch.inv_z.data() + offset;
    const std::int32_t* index = scratch.shape_index.data() + offset;
    const float* intensity_over_z = scratch.intensity_over_z.data() + offset;
    for (int col = 0; col < width; ++col) {
      if (inv_z[col] == 0.0f) {
        depth[col] = nan;
        instance[col] = 0;
        rgb[3 * col + 0] = bg[0];
        rgb[3 * col + 1] = bg[1];
        rgb[3 * col + 2] = bg[2];
        continue;
      }
      const Shape& shape = shapes[index[col]];
      const float z = static_cast<float>(1.0 / static_cast<double>(inv_z[col]));
      depth[col] = z;
      instance[col] = shape.instance_id;
      const float intensity = intensity_over_z[col] * z;
      for (int ch = 0; ch < 3; ++ch) {
        rgb[3 * col + ch] =
            static_cast<std::uint8_t>(std::min(255.0f, shape.rgb[ch] * intensity + 0.5f));
      }
    }
  }

  // Keep the per-thread buffers warm for camera-sized frames, but do not pin the memory of
  // occasional huge ones (a 4096 × 4096 frame needs 200 MB of scratch).
  if (num_pixels > kMaxRetainedScratchPixels) scratch = Scratch{};

  // Optional sensor noise, seeded so that renders stay reproducible.
  if (options.rgb_noise_stddev > 0.0 || options.depth_noise_stddev_m > 0.0) {
    NoiseSource noise{options.noise_seed};
    for (int row = 0; row < height; ++row) {
      float* depth = frame.depth.ptr<float>(row);
      std::uint8_t* rgb = frame.rgb.ptr<std::uint8_t>(row);
      for (int col = 0; col < width; ++col) {
        if (options.rgb_noise_stddev > 0.0) {
          for (int ch = 0; ch < 3; ++ch) {
            rgb[3 * col + ch] =
                ToByte(rgb[3 * col + ch] + options.rgb_noise_stddev * noise.Gaussian());
          }
        }
        if (options.depth_noise_stddev_m > 0.0 && !std::isnan(depth[col])) {
          depth[col] =
              static_cast<float>(depth[col] + options.depth_noise_stddev_m * noise.Gaussian());
        }
      }
    }
  }
  return absl::OkStatus();
}

}  // namespace clasp::render
