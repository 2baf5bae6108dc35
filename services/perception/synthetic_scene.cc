#include "services/perception/synthetic_scene.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace clasp::perception::synthetic {
namespace {

using Poly = std::vector<Eigen::Vector2d>;

cv::Vec3b Jitter(const cv::Vec3b& c, std::mt19937_64& rng, int amount = 14) {
  std::uniform_int_distribution<int> d(-amount, amount);
  return {cv::saturate_cast<uchar>(c[0] + d(rng)), cv::saturate_cast<uchar>(c[1] + d(rng)),
          cv::saturate_cast<uchar>(c[2] + d(rng))};
}

cv::Vec3b Shade(const cv::Vec3b& c, double f) {
  return {cv::saturate_cast<uchar>(c[0] * f), cv::saturate_cast<uchar>(c[1] * f),
          cv::saturate_cast<uchar>(c[2] * f)};
}

Poly Scale(const Poly& p, double sx, double sy) {
  Poly out;
  for (const auto& q : p) out.emplace_back(q.x() * sx, q.y() * sy);
  return out;
}

// Arc band (banana): centre line on a circle of radius r over `span_rad`, thickness
// tapering to 40% at the ends, scaled by `scale`.
Poly ArcBand(double r, double span_rad, double thickness, double scale) {
  Poly outer, inner;
  const int n = 24;
  for (int i = 0; i <= n; ++i) {
    const double f = static_cast<double>(i) / n;
    const double th = -span_rad / 2 + f * span_rad;
    const double t = scale * thickness * (0.4 + 0.6 * std::sin(M_PI * f)) / 2;
    const Eigen::Vector2d dir(std::sin(th), -std::cos(th));
    const Eigen::Vector2d c = Eigen::Vector2d(0, r) + r * dir;
    outer.push_back(c + t * dir);
    inner.push_back(c - t * dir);
  }
  Poly band = outer;
  for (int i = n; i >= 0; --i) band.push_back(inner[i]);
  return band;
}

const cv::Vec3b kPalette[] = {{200, 40, 40},  {40, 80, 200},  {40, 160, 60},
                              {230, 200, 40}, {150, 100, 60}, {230, 120, 30}};

cv::Vec3b PaletteColour(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> d(0, 5);
  return Jitter(kPalette[d(rng)], rng);
}

}  // namespace

Poly RectPolygon(double length_m, double width_m, double cx, double cy, double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  Poly p;
  for (const auto& [x, y] : {std::pair{-0.5, -0.5}, {0.5, -0.5}, {0.5, 0.5}, {-0.5, 0.5}}) {
    const double lx = x * length_m, ly = y * width_m;
    p.emplace_back(cx + c * lx - s * ly, cy + s * lx + c * ly);
  }
  return p;
}

Poly EllipsePolygon(double a, double b, double cx, double cy, int segments) {
  Poly p;
  for (int i = 0; i < segments; ++i) {
    const double t = 2 * M_PI * i / segments;
    p.emplace_back(cx + a * std::cos(t), cy + b * std::sin(t));
  }
  return p;
}

CameraModel TopDownCamera(int size_px, double height_m, double fov_rad, double tilt_rad,
                          double target_x_m) {
  CameraModel cam;
  cam.intrinsics = IntrinsicsFromFov(size_px, size_px, fov_rad);
  const Eigen::Vector3d target(target_x_m, 0, 0);
  const Eigen::Vector3d eye(target_x_m - height_m * std::sin(tilt_rad), 0,
                            height_m * std::cos(tilt_rad));
  cam.X_BC = LookAt(eye, target, Eigen::Vector3d(0, -1, 0));
  return cam;
}

SyntheticObject MakeObject(ObjectClass cls, const Eigen::Vector2d& p_BO, double yaw,
                           std::mt19937_64& rng) {
  std::uniform_real_distribution<double> jit(0.9, 1.1);
  const double s = jit(rng);
  SyntheticObject o;
  o.object_class = cls;
  o.p_BO = p_BO;
  o.yaw_rad = yaw;
  auto add = [&](const Poly& p, double top, const cv::Vec3b& c) {
    o.parts.push_back({Scale(p, s, s), top * s, c, false});
  };
  // Terraces of a round cross-section: widths cos(theta), heights sin(theta).
  auto terraces = [&](auto footprint_at, double base, double radius, const cv::Vec3b& c) {
    for (double th : {0.25, 0.6, 0.95, 1.3}) {
      add(footprint_at(std::cos(th)), base + radius * std::sin(th),
          Shade(c, 0.7 + 0.3 * std::sin(th)));
    }
  };
  switch (cls) {
    case ObjectClass::kBanana: {
      const cv::Vec3b c = Jitter({230, 200, 40}, rng);
      int k = 0;
      for (double f : {1.0, 0.7, 0.4}) {
        add(ArcBand(0.09, 1.8, 0.036 * f, 1.0), 0.014 + 0.01 * k, Shade(c, 0.8 + 0.1 * k));
        ++k;
      }
      break;
    }
    case ObjectClass::kDuck: {
      const cv::Vec3b c = Jitter({235, 205, 35}, rng);
      terraces([](double f) { return EllipsePolygon(0.045 * f, 0.032 * f, -0.01, 0); }, 0.0, 0.055,
               c);
      terraces([](double f) { return EllipsePolygon(0.024 * f, 0.024 * f, 0.03, 0); }, 0.06, 0.025,
               c);
      add(RectPolygon(0.022, 0.012, 0.058, 0), 0.07, Jitter({240, 120, 20}, rng));
      break;
    }
    case ObjectClass::kLego: {
      const cv::Vec3b c = PaletteColour(rng);
      add(RectPolygon(0.064, 0.032), 0.019, c);
      for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 2; ++j) {
          add(EllipsePolygon(0.0048, 0.0048, -0.024 + 0.016 * i, -0.008 + 0.016 * j, 12), 0.0207,
              Shade(c, 1.0));
        }
      }
      break;
    }
    case ObjectClass::kPear: {
      const cv::Vec3b c = Jitter({170, 200, 60}, rng);
      terraces([](double f) { return EllipsePolygon(0.035 * f, 0.035 * f, -0.015, 0); }, 0.0, 0.06,
               c);
      terraces([](double f) { return EllipsePolygon(0.025 * f, 0.025 * f, 0.028, 0); }, 0.0, 0.068,
               c);
      add(RectPolygon(0.014, 0.004, 0.058, 0), 0.07, Jitter({110, 70, 30}, rng));
      break;
    }
    case ObjectClass::kTeddy: {
      const cv::Vec3b c = Jitter({150, 100, 60}, rng);
      terraces([](double f) { return EllipsePolygon(0.042 * f, 0.036 * f, -0.022, 0); }, 0.0, 0.06,
               c);
      terraces([](double f) { return EllipsePolygon(0.03 * f, 0.03 * f, 0.045, 0); }, 0.02, 0.05,
               c);
      add(EllipsePolygon(0.012, 0.012, 0.065, 0.03, 16), 0.07, c);
      add(EllipsePolygon(0.012, 0.012, 0.065, -0.03, 16), 0.07, c);
      add(EllipsePolygon(0.02, 0.012, -0.01, 0.045, 16), 0.035, c);
      add(EllipsePolygon(0.02, 0.012, -0.01, -0.045, 16), 0.035, c);
      break;
    }
    case ObjectClass::kCuboid: {
      std::uniform_real_distribution<double> l(0.04, 0.07), w(0.03, 0.05), h(0.03, 0.06);
      add(RectPolygon(l(rng), w(rng)), h(rng), PaletteColour(rng));
      break;
    }
    case ObjectClass::kCylinder: {
      std::uniform_real_distribution<double> r(0.02, 0.03), h(0.05, 0.08);
      const double rr = r(rng);
      add(EllipsePolygon(rr, rr), h(rng), PaletteColour(rng));
      break;
    }
    case ObjectClass::kSemiCylinder: {
      const cv::Vec3b c = PaletteColour(rng);
      terraces([](double f) { return RectPolygon(0.07, 0.045 * f); }, 0.0, 0.0225, c);
      break;
    }
    case ObjectClass::kBall: {
      std::uniform_real_distribution<double> r(0.025, 0.035);
      const double rr = r(rng);
      const cv::Vec3b c = PaletteColour(rng);
      terraces([rr](double f) { return EllipsePolygon(rr * f, rr * f); }, rr, rr, c);
      break;
    }
    case ObjectClass::kTriangular: {
      const cv::Vec3b c = PaletteColour(rng);
      for (int k = 0; k < 5; ++k) {
        add(RectPolygon(0.07, 0.05 * (1.0 - k / 5.0)), 0.04 * (k + 1) / 5.0,
            Shade(c, 0.75 + 0.05 * k));
      }
      break;
    }
    case ObjectClass::kHammer: {
      add(RectPolygon(0.2, 0.024, -0.02, 0), 0.024, Jitter({160, 110, 60}, rng));
      add(RectPolygon(0.03, 0.1, 0.095, 0), 0.032, Jitter({120, 120, 130}, rng));
      break;
    }
    case ObjectClass::kScissors: {
      const cv::Vec3b grey = Jitter({150, 150, 160}, rng);
      const cv::Vec3b handle = PaletteColour(rng);
      add({{-0.01, 0.016}, {0.11, 0.002}, {0.11, -0.002}, {-0.01, -0.006}}, 0.008, grey);
      add({{-0.01, -0.016}, {0.11, -0.002}, {0.11, 0.002}, {-0.01, 0.006}}, 0.008, grey);
      add(EllipsePolygon(0.022, 0.017, -0.018, 0.02, 24), 0.01, handle);
      add(EllipsePolygon(0.022, 0.017, -0.018, -0.02, 24), 0.01, handle);
      o.parts.push_back(
          {Scale(EllipsePolygon(0.012, 0.008, -0.02, 0.021, 16), s, s), 0.0, handle, true});
      o.parts.push_back(
          {Scale(EllipsePolygon(0.012, 0.008, -0.02, -0.021, 16), s, s), 0.0, handle, true});
      break;
    }
    case ObjectClass::kScrewdriver: {
      const cv::Vec3b c = PaletteColour(rng);
      terraces([](double f) { return RectPolygon(0.1, 0.03 * f, -0.05, 0); }, 0.015, 0.015, c);
      add(RectPolygon(0.1, 0.007, 0.05, 0), 0.01, Jitter({160, 160, 170}, rng));
      break;
    }
    case ObjectClass::kSpatula: {
      add(RectPolygon(0.09, 0.07, 0.085, 0), 0.006, Jitter({40, 40, 45}, rng, 8));
      add(RectPolygon(0.17, 0.022, -0.045, 0), 0.016, PaletteColour(rng));
      break;
    }
    case ObjectClass::kPliers: {
      const cv::Vec3b c = PaletteColour(rng);
      add(EllipsePolygon(0.03, 0.014, 0.055, 0, 24), 0.014, Jitter({130, 130, 140}, rng));
      add({{-0.09, 0.012}, {0.035, 0.0}, {0.035, 0.008}, {-0.09, 0.027}}, 0.012, c);
      add({{-0.09, -0.012}, {0.035, 0.0}, {0.035, -0.008}, {-0.09, -0.027}}, 0.012, c);
      break;
    }
    case ObjectClass::kUnknown:
      add(RectPolygon(0.05, 0.05), 0.03, PaletteColour(rng));
      break;
  }
  return o;
}

std::vector<SyntheticZone> DefaultZones() {
  std::vector<SyntheticZone> zones(3);
  zones[0] = {Category::kToys, {0.56, 0.2}, {0.16, 0.12}, 0.0, 0.002, {220, 90, 90}};
  zones[1] = {Category::kBlocks, {0.56, 0.0}, {0.16, 0.12}, 0.0, 0.002, {90, 200, 110}};
  zones[2] = {Category::kTools, {0.56, -0.2}, {0.16, 0.12}, 0.0, 0.002, {100, 120, 220}};
  return zones;
}

std::vector<Zone> ToZones(const std::vector<SyntheticZone>& zones) {
  std::vector<Zone> out;
  for (const auto& z : zones) {
    Zone zone;
    zone.category = z.category;
    zone.name = CategoryName(z.category);
    zone.center_B = z.center_B;
    zone.size_m = z.size_m;
    zone.yaw_rad = z.yaw_rad;
    out.push_back(zone);
  }
  return out;
}

absl::StatusOr<SyntheticScene> RandomScene(int num_objects, std::uint64_t seed,
                                           const CameraModel& camera, bool with_zones) {
  if (num_objects < 0 || num_objects > 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_objects must be in [0, 10], got ", num_objects));
  }
  std::mt19937_64 rng(seed);
  SyntheticScene scene;
  scene.camera = camera;
  if (with_zones) scene.zones = DefaultZones();
  std::uniform_int_distribution<int> cls(1, kNumObjectClasses);
  std::uniform_real_distribution<double> x(0.12, 0.46), y(-0.24, 0.24), yaw(-M_PI, M_PI);
  std::vector<std::pair<Eigen::Vector2d, double>> placed;  // centre, radius
  for (int i = 0; i < num_objects; ++i) {
    const auto c = static_cast<ObjectClass>(cls(rng));
    for (int attempt = 0; attempt < 200; ++attempt) {
      SyntheticObject o = MakeObject(c, {x(rng), y(rng)}, yaw(rng), rng);
      double r = 0;
      for (const auto& p : o.parts) {
        for (const auto& q : p.footprint_O) r = std::max(r, q.norm());
      }
      bool free = true;
      for (const auto& [pc, pr] : placed) free &= (pc - o.p_BO).norm() > pr + r + 0.015;
      if (!free) continue;
      placed.emplace_back(o.p_BO, r);
      scene.objects.push_back(std::move(o));
      break;
    }
  }
  return scene;
}

SyntheticFrame Render(const SyntheticScene& scene, double depth_noise_m, std::uint64_t seed) {
  const PinholeIntrinsics& k = scene.camera.intrinsics;
  const cv::Size size(k.width_px, k.height_px);
  const Eigen::Isometry3d X_CB = scene.camera.X_BC.inverse();
  cv::Mat height(size, CV_64FC1, cv::Scalar(0.0));
  cv::Mat rgb(size, CV_8UC3,
              cv::Scalar(scene.table_rgb[0], scene.table_rgb[1], scene.table_rgb[2]));
  cv::Mat ids(size, CV_32SC1, cv::Scalar(kTableId));

  // Rasterises a polygon given in B at height z: the pixels whose viewing ray (through the
  // pixel centre) meets the plane z inside the polygon (exact, crossing-number test).
  const Eigen::Matrix3d R_BC = scene.camera.X_BC.linear();
  const Eigen::Vector3d p_BO = scene.camera.X_BC.translation();
  auto raster = [&](const Poly& poly_B, double z, cv::Mat* mask, cv::Rect* box) {
    std::vector<cv::Point2f> pts;
    for (const auto& q : poly_B) {
      const auto uv = ProjectToPixel(k, X_CB * Eigen::Vector3d(q.x(), q.y(), z));
      if (!uv) return false;
      pts.emplace_back(static_cast<float>(uv->x()), static_cast<float>(uv->y()));
    }
    *box = cv::boundingRect(pts);
    *box = cv::Rect(box->x - 1, box->y - 1, box->width + 3, box->height + 3) &
           cv::Rect(0, 0, size.width, size.height);
    if (box->area() == 0) return false;
    *mask = cv::Mat::zeros(box->size(), CV_8UC1);
    for (int v = 0; v < box->height; ++v) {
      for (int u = 0; u < box->width; ++u) {
        const Eigen::Vector3d ray_B =
            R_BC * Eigen::Vector3d((box->x + u + 0.5 - k.cx_px) / k.fx_px,
                                   (box->y + v + 0.5 - k.cy_px) / k.fy_px, 1.0);
        if (std::abs(ray_B.z()) < 1e-12) continue;
        const Eigen::Vector3d hit = p_BO + (z - p_BO.z()) / ray_B.z() * ray_B;
        bool inside = false;
        for (size_t i = 0, j = poly_B.size() - 1; i < poly_B.size(); j = i++) {
          const Eigen::Vector2d& a = poly_B[i];
          const Eigen::Vector2d& b = poly_B[j];
          if ((a.y() > hit.y()) != (b.y() > hit.y()) &&
              hit.x() < (b.x() - a.x()) * (hit.y() - a.y()) / (b.y() - a.y()) + a.x()) {
            inside = !inside;
          }
        }
        if (inside) mask->at<uchar>(v, u) = 255;
      }
    }
    return true;
  };
  auto paint = [&](const Poly& poly_B, double top, const cv::Vec3b& c, int id) {
    cv::Mat mask;
    cv::Rect box;
    if (!raster(poly_B, top, &mask, &box)) return;
    for (int v = 0; v < box.height; ++v) {
      for (int u = 0; u < box.width; ++u) {
        if (!mask.at<uchar>(v, u)) continue;
        double& h = height.at<double>(box.y + v, box.x + u);
        if (top <= h) continue;
        h = top;
        rgb.at<cv::Vec3b>(box.y + v, box.x + u) = c;
        ids.at<int>(box.y + v, box.x + u) = id;
      }
    }
  };
  auto to_base = [](const Poly& p, const Eigen::Vector2d& t, double yaw) {
    const double c = std::cos(yaw), s = std::sin(yaw);
    Poly out;
    for (const auto& q : p)
      out.emplace_back(t.x() + c * q.x() - s * q.y(), t.y() + s * q.x() + c * q.y());
    return out;
  };

  for (size_t i = 0; i < scene.zones.size(); ++i) {
    const auto& z = scene.zones[i];
    paint(to_base(RectPolygon(z.size_m.x(), z.size_m.y()), z.center_B, z.yaw_rad), z.thickness_m,
          z.rgb, kFirstZoneId + static_cast<int>(i));
  }
  // The floor layer (table and zones) restores pixels under holes.
  const cv::Mat floor_rgb = rgb.clone(), floor_h = height.clone(), floor_ids = ids.clone();
  for (size_t i = 0; i < scene.objects.size(); ++i) {
    const auto& o = scene.objects[i];
    const int id = static_cast<int>(i) + 1;
    for (const auto& part : o.parts) {
      const Poly poly = to_base(part.footprint_O, o.p_BO, o.yaw_rad);
      if (!part.hole) {
        paint(poly, part.top_m, part.rgb, id);
        continue;
      }
      cv::Mat mask;
      cv::Rect box;
      if (!raster(poly, 0.0, &mask, &box)) continue;
      for (int v = 0; v < box.height; ++v) {
        for (int u = 0; u < box.width; ++u) {
          const cv::Point p(box.x + u, box.y + v);
          if (!mask.at<uchar>(v, u) || ids.at<int>(p) != id) continue;
          height.at<double>(p) = floor_h.at<double>(p);
          rgb.at<cv::Vec3b>(p) = floor_rgb.at<cv::Vec3b>(p);
          ids.at<int>(p) = floor_ids.at<int>(p);
        }
      }
    }
  }
  if (!scene.arm_footprint_B.empty()) {
    paint(scene.arm_footprint_B, scene.arm_top_m, {60, 60, 60}, kArmId);
  }

  // Depth along the optical axis from the height of what each pixel sees.
  SyntheticFrame frame;
  frame.rgb = rgb;
  frame.instance_ids = ids;
  frame.depth.create(size, CV_32FC1);
  const Eigen::Vector3d n = scene.camera.X_BC.linear().row(2).transpose();
  const double tz = scene.camera.X_BC.translation().z();
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, depth_noise_m > 0 ? depth_noise_m : 1.0);
  for (int v = 0; v < size.height; ++v) {
    for (int u = 0; u < size.width; ++u) {
      const Eigen::Vector3d ray((u + 0.5 - k.cx_px) / k.fx_px, (v + 0.5 - k.cy_px) / k.fy_px, 1);
      double z = (height.at<double>(v, u) - tz) / n.dot(ray);
      if (depth_noise_m > 0) z += noise(rng);
      frame.depth.at<float>(v, u) = static_cast<float>(z);
    }
  }
  return frame;
}

}  // namespace clasp::perception::synthetic
