#pragma once
// Synthetic tabletop scenes for the reasoner and judger tests: a top-down pinhole camera over the
// table plane z = 0 of the base frame, flat-topped prisms (rectangles, ellipses, L and T shapes)
// drawn into instance masks with OpenCV, a depth image and the perception descriptors filled in
// the way the perception service fills them.

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "opencv2/imgproc.hpp"
#include "services/common/camera.h"
#include "services/common/scene.h"

namespace clasp::testing {

// Top-down camera `height_m` above (x0, 0) on the table, image u toward -y_B, v toward -x_B.
inline CameraModel TopDownCamera(int size_px = 256, double height_m = 0.5, double x0_m = 0.3,
                                 double fov_rad = 60.0 * std::numbers::pi / 180.0) {
  CameraModel cam;
  cam.intrinsics = IntrinsicsFromFov(size_px, size_px, fov_rad);
  cam.X_BC = LookAt(Eigen::Vector3d(x0_m, 0.0, height_m), Eigen::Vector3d(x0_m, 0.0, 0.0),
                    Eigen::Vector3d(0.0, -1.0, 0.0));
  return cam;
}

// A polygon footprint on the table (base-frame x, y in metres).
using Footprint = std::vector<Eigen::Vector2d>;

inline Footprint Transform(const Footprint& local, const Eigen::Vector2d& center_B, double yaw) {
  Footprint out;
  const double c = std::cos(yaw), s = std::sin(yaw);
  for (const Eigen::Vector2d& p : local) {
    out.emplace_back(center_B.x() + c * p.x() - s * p.y(), center_B.y() + s * p.x() + c * p.y());
  }
  return out;
}

inline Footprint RectangleFootprint(double length_m, double width_m) {
  const double a = 0.5 * length_m, b = 0.5 * width_m;
  return {{-a, -b}, {a, -b}, {a, b}, {-a, b}};
}

inline Footprint EllipseFootprint(double length_m, double width_m, int n = 72) {
  Footprint out;
  for (int i = 0; i < n; ++i) {
    const double t = 2.0 * std::numbers::pi * i / n;
    out.emplace_back(0.5 * length_m * std::cos(t), 0.5 * width_m * std::sin(t));
  }
  return out;
}

// L: a bar of `length` x `thick` along x plus a leg of `leg` x `thick` along y at its -x end.
inline Footprint LFootprint(double length_m, double leg_m, double thick_m) {
  const double a = 0.5 * length_m;
  return {{-a, 0.0},  {a, 0.0}, {a, thick_m}, {-a + thick_m, thick_m}, {-a + thick_m, leg_m},
          {-a, leg_m}};
}

// Hammer-like T: a handle `handle_len` x `handle_w` along +x from the origin and a head
// `head_len` (across, along y) x `head_w` (along x) at the +x end.
inline Footprint TFootprint(double handle_len_m, double handle_w_m, double head_len_m,
                            double head_w_m) {
  const double hw = 0.5 * handle_w_m, hl = 0.5 * head_len_m;
  const double x1 = handle_len_m, x2 = handle_len_m + head_w_m;
  return {{0.0, -hw}, {x1, -hw}, {x1, -hl}, {x2, -hl}, {x2, hl}, {x1, hl}, {x1, hw}, {0.0, hw}};
}

struct SyntheticObject {
  ObjectClass cls = ObjectClass::kUnknown;
  Footprint footprint_B;
  double height_m = 0.03;
  cv::Vec3b colour_rgb{200, 60, 40};
};

// Builds a Scene (masks, depth, rgb and descriptors) from objects on the table.
class SceneBuilder {
 public:
  explicit SceneBuilder(CameraModel camera = TopDownCamera()) : camera_(camera) {}

  int Add(const SyntheticObject& obj) {
    objects_.push_back(obj);
    return static_cast<int>(objects_.size());
  }
  void AddZone(Category cat, const Eigen::Vector2d& center_B, const Eigen::Vector2d& size_m) {
    Zone z;
    z.category = cat;
    z.name = CategoryName(cat);
    z.center_B = center_B;
    z.size_m = size_m;
    zones_.push_back(z);
  }
  // The footprint of object `id` (1-based) rasterised at the top face.
  cv::Mat Rasterise(const SyntheticObject& obj) const {
    const PinholeIntrinsics& k = camera_.intrinsics;
    cv::Mat mask = cv::Mat::zeros(k.height_px, k.width_px, CV_8UC1);
    std::vector<cv::Point> poly;
    const Eigen::Isometry3d X_CB = camera_.X_BC.inverse();
    for (const Eigen::Vector2d& p : obj.footprint_B) {
      const auto uv = ProjectToPixel(k, X_CB * Eigen::Vector3d(p.x(), p.y(), obj.height_m));
      // fillPoly takes pixel indices; pixel (i) covers [i, i+1), so shift by half a pixel.
      poly.emplace_back(static_cast<int>(std::lround(uv->x() - 0.5)),
                        static_cast<int>(std::lround(uv->y() - 0.5)));
    }
    cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{poly}, cv::Scalar(255));
    return mask;
  }

  Scene Build() const {
    const PinholeIntrinsics& k = camera_.intrinsics;
    Scene scene;
    scene.camera = camera_;
    scene.zones = zones_;
    scene.rgb = cv::Mat(k.height_px, k.width_px, CV_8UC3, cv::Scalar(180, 170, 160));
    scene.depth = cv::Mat(k.height_px, k.width_px, CV_32FC1);
    const Eigen::Isometry3d X_CB = camera_.X_BC.inverse();
    for (int r = 0; r < k.height_px; ++r) {
      for (int c = 0; c < k.width_px; ++c) scene.depth.at<float>(r, c) = PlaneDepth(c, r, 0.0);
    }
    const double f = 0.5 * (k.fx_px + k.fy_px);
    for (size_t i = 0; i < objects_.size(); ++i) {
      const SyntheticObject& so = objects_[i];
      ObjectInstance o;
      o.id = static_cast<int>(i + 1);
      o.mask = Rasterise(so);
      scene.rgb.setTo(cv::Scalar(so.colour_rgb[0], so.colour_rgb[1], so.colour_rgb[2]), o.mask);
      std::vector<cv::Point> inside;
      cv::findNonZero(o.mask, inside);
      for (const cv::Point& p : inside) {
        scene.depth.at<float>(p.y, p.x) = PlaneDepth(p.x, p.y, so.height_m);
      }
      const cv::Rect box = cv::boundingRect(o.mask);
      o.box = {box.x, box.y, box.width, box.height};
      const cv::Moments m = cv::moments(o.mask, true);
      o.area_px = m.m00;
      o.centroid_px = Eigen::Vector2d(m.m10 / m.m00 + 0.5, m.m01 / m.m00 + 0.5);
      Eigen::Vector2d c_B = Eigen::Vector2d::Zero();
      for (const auto& p : so.footprint_B) c_B += p;
      c_B /= static_cast<double>(so.footprint_B.size());
      o.p_BCentroid = Eigen::Vector3d(c_B.x(), c_B.y(), so.height_m);
      double a = 0.5 * std::atan2(2.0 * m.mu11, m.mu20 - m.mu02);
      o.principal_angle_rad = a;
      std::vector<cv::Point> pts;
      cv::findNonZero(o.mask, pts);
      o.min_area_rect = cv::minAreaRect(pts);
      cv::convexHull(pts, o.convex_hull_px);
      const double mpp = (X_CB * o.p_BCentroid).z() / f;
      o.length_m = std::max(o.min_area_rect.size.width, o.min_area_rect.size.height) * mpp;
      o.width_m = std::min(o.min_area_rect.size.width, o.min_area_rect.size.height) * mpp;
      o.height_m = so.height_m;
      o.dominant_colours_rgb = {so.colour_rgb};
      o.best_class = so.cls;
      o.best_score = so.cls == ObjectClass::kUnknown ? 0.0 : 0.9;
      if (so.cls != ObjectClass::kUnknown) o.class_scores[static_cast<int>(so.cls) - 1] = 0.9;
      scene.objects.push_back(std::move(o));
    }
    return scene;
  }

  const CameraModel& camera() const { return camera_; }

 private:
  // Optical-axis depth of the plane z = h (base frame) seen through pixel (c, r); NaN if the
  // ray misses it.
  float PlaneDepth(int c, int r, double h) const {
    const PinholeIntrinsics& k = camera_.intrinsics;
    const Eigen::Vector3d ray_C((c + 0.5 - k.cx_px) / k.fx_px, (r + 0.5 - k.cy_px) / k.fy_px, 1.0);
    const double dz = camera_.X_BC.linear().row(2).dot(ray_C);
    const double t = (h - camera_.X_BC.translation().z()) / dz;
    return t > 0.0 ? static_cast<float>(t) : NAN;
  }

  CameraModel camera_;
  std::vector<SyntheticObject> objects_;
  std::vector<Zone> zones_;
};

}  // namespace clasp::testing
