#include "services/simulator/render/renderer.h"

#include "services/simulator/render/pooled_mat_allocator.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <set>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"

namespace clasp::render {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;
constexpr int kTableId = 1;

Shape Box(const Eigen::Vector3d& size_m, const Eigen::Vector3d& p_BS, int id,
          cv::Vec3b rgb = {200, 200, 200}) {
  Shape s;
  s.kind = ShapeKind::kBox;
  s.box_size_m = size_m;
  s.X_BS.translation() = p_BS;
  s.instance_id = id;
  s.rgb = rgb;
  return s;
}

// The table: a 2 m × 2 m × 0.1 m box whose top is the plane z = 0.
Shape Table(double side_m = 2.0) {
  return Box({side_m, side_m, 0.1}, {0.0, 0.0, -0.05}, kTableId, {120, 100, 80});
}

// A camera at p_BEye looking straight down (image right = -y of the base).
CameraModel OverheadCamera(int width, int height, const Eigen::Vector3d& p_BEye,
                           double fov_rad = 60.0 * kPi / 180.0) {
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(width, height, fov_rad);
  camera.X_BC = LookAt(p_BEye, p_BEye - Eigen::Vector3d::UnitZ(), -Eigen::Vector3d::UnitY());
  return camera;
}

Eigen::Vector2d PixelCentre(int col, int row) { return {col + 0.5, row + 0.5}; }

// Camera-frame z of the point where pixel (col, row)'s ray meets the base plane z = h.
std::optional<double> ExpectedPlaneDepth(const CameraModel& camera, int col, int row, double h) {
  const auto p_B = PixelRayToBasePlane(camera, PixelCentre(col, row), h);
  if (!p_B) return std::nullopt;
  return (camera.X_BC.inverse() * *p_B).z();
}

RenderedFrame MustRender(const std::vector<Shape>& shapes, const CameraModel& camera,
                         const RenderOptions& options = {}) {
  absl::StatusOr<RenderedFrame> frame = Renderer().Render(shapes, camera, options);
  EXPECT_TRUE(frame.ok()) << frame.status();
  return frame.ok() ? *std::move(frame) : RenderedFrame{};
}

TEST(RendererTest, OutputsHaveCameraSizeAndTypes) {
  for (auto [w, h] :
       std::vector<std::pair<int, int>>{{1, 1}, {128, 128}, {640, 480}, {512, 512}, {4096, 3}}) {
    const CameraModel camera = OverheadCamera(w, h, {0.0, 0.0, 0.8});
    const RenderedFrame f = MustRender({Table()}, camera);
    ASSERT_EQ(f.rgb.rows, h);
    ASSERT_EQ(f.rgb.cols, w);
    EXPECT_EQ(f.rgb.type(), CV_8UC3);
    EXPECT_EQ(f.depth.type(), CV_32FC1);
    EXPECT_EQ(f.instance.type(), CV_32SC1);
    EXPECT_EQ(f.depth.size(), f.rgb.size());
    EXPECT_EQ(f.instance.size(), f.rgb.size());
    // The table fills the view: every pixel (including the single one at 1×1) sees it at 0.8 m.
    for (int r = 0; r < h; r += std::max(1, h / 16)) {
      for (int c = 0; c < w; c += std::max(1, w / 16)) {
        EXPECT_EQ(f.instance.at<int>(r, c), kTableId);
        EXPECT_NEAR(f.depth.at<float>(r, c), 0.8, 1e-4) << w << "x" << h << " " << r << "," << c;
      }
    }
  }
}

TEST(RendererTest, BoxTopDepthIsCameraZAtManyPixels) {
  // A 0.2 m cube on the table (top at z = 0.2) seen by a camera 1 m above, looking down.
  const CameraModel camera = OverheadCamera(128, 128, {0.3, 0.05, 1.0});
  const Shape cube = Box({0.2, 0.2, 0.2}, {0.3, 0.0, 0.1}, 7);
  const RenderedFrame f = MustRender({Table(), cube}, camera);
  int top_pixels = 0, table_pixels = 0;
  for (int r = 0; r < 128; ++r) {
    for (int c = 0; c < 128; ++c) {
      const auto p_top = PixelRayToBasePlane(camera, PixelCentre(c, r), 0.2);
      ASSERT_TRUE(p_top);
      const bool on_top = std::abs(p_top->x() - 0.3) < 0.097 && std::abs(p_top->y()) < 0.097;
      if (on_top) {
        ++top_pixels;
        EXPECT_EQ(f.instance.at<int>(r, c), 7);
        EXPECT_NEAR(f.depth.at<float>(r, c), 0.8, 1e-4);
      }
      // Pixels whose ray to the table misses the cube's silhouette by a margin see the table.
      const auto p_table = PixelRayToBasePlane(camera, PixelCentre(c, r), 0.0);
      const auto p_top_plane = p_top;
      const bool clear =
          (std::abs(p_table->x() - 0.3) > 0.103 || std::abs(p_table->y()) > 0.103) &&
          (std::abs(p_top_plane->x() - 0.3) > 0.103 || std::abs(p_top_plane->y()) > 0.103);
      if (clear) {
        ++table_pixels;
        EXPECT_EQ(f.instance.at<int>(r, c), kTableId);
        EXPECT_NEAR(f.depth.at<float>(r, c), 1.0, 1e-4);
      }
    }
  }
  EXPECT_GT(top_pixels, 500);
  EXPECT_GT(table_pixels, 5000);
}

TEST(RendererTest, SphereSilhouetteMatchesPinholeProjection) {
  // Sphere on the optical axis: its image is a circle of radius f r / sqrt(d^2 - r^2) about
  // the principal point.
  const double r = 0.06, d = 0.5;
  const CameraModel camera = OverheadCamera(512, 512, {0.0, 0.0, d + 0.1});
  Shape sphere;
  sphere.kind = ShapeKind::kSphere;
  sphere.radius_m = r;
  sphere.X_BS.translation() = Eigen::Vector3d(0.0, 0.0, 0.1);
  sphere.instance_id = 3;
  const RenderedFrame f = MustRender({Table(), sphere}, camera);
  double area = 0.0, sum_u = 0.0, sum_v = 0.0;
  int min_col = 512, max_col = -1;
  for (int row = 0; row < 512; ++row) {
    for (int col = 0; col < 512; ++col) {
      if (f.instance.at<int>(row, col) != 3) continue;
      area += 1.0;
      sum_u += col + 0.5;
      sum_v += row + 0.5;
      min_col = std::min(min_col, col);
      max_col = std::max(max_col, col);
    }
  }
  const double expected_radius_px = camera.intrinsics.fx_px * r / std::sqrt(d * d - r * r);
  ASSERT_GT(area, 0.0);
  EXPECT_NEAR(std::sqrt(area / kPi), expected_radius_px, 1.0);
  EXPECT_NEAR(0.5 * (max_col + 1 - min_col), expected_radius_px, 1.0);
  EXPECT_NEAR(sum_u / area, camera.intrinsics.cx_px, 1.0);
  EXPECT_NEAR(sum_v / area, camera.intrinsics.cy_px, 1.0);
  // The nearest point is the sphere's top, d - r in front of the camera.
  double min_depth = 1e9;
  for (int row = 0; row < 512; ++row) {
    for (int col = 0; col < 512; ++col) {
      if (f.instance.at<int>(row, col) == 3)
        min_depth = std::min<double>(min_depth, f.depth.at<float>(row, col));
    }
  }
  EXPECT_NEAR(min_depth, d - r, 5e-4);
}

TEST(RendererTest, NearerShapeWinsRegardlessOfOrder) {
  const CameraModel camera = OverheadCamera(128, 128, {0.0, 0.0, 1.0});
  const Shape low = Box({0.3, 0.3, 0.1}, {0.0, 0.0, 0.05}, 10, {255, 0, 0});
  const Shape high = Box({0.1, 0.1, 0.3}, {0.0, 0.0, 0.15}, 20, {0, 0, 255});
  for (const auto& shapes :
       {std::vector<Shape>{Table(), low, high}, std::vector<Shape>{high, low, Table()}}) {
    const RenderedFrame f = MustRender(shapes, camera);
    // Image centre: the tall box's top (z = 0.3) is nearest.
    EXPECT_EQ(f.instance.at<int>(64, 64), 20);
    EXPECT_NEAR(f.depth.at<float>(64, 64), 0.7, 1e-4);
    EXPECT_GT(f.rgb.at<cv::Vec3b>(64, 64)[2], 100);
    EXPECT_EQ(f.rgb.at<cv::Vec3b>(64, 64)[0], 0);
    // Beside it but inside the wide box: the wide box's top (z = 0.1).
    const auto p = PixelRayToBasePlane(camera, PixelCentre(64 + 12, 64), 0.1);
    ASSERT_TRUE(p && std::abs(p->y()) > 0.06 && std::abs(p->y()) < 0.14);
    EXPECT_EQ(f.instance.at<int>(64, 64 + 12), 10);
    EXPECT_NEAR(f.depth.at<float>(64, 64 + 12), 0.9, 1e-4);
  }
}

TEST(RendererTest, WritesInstanceIdsColoursAndBackground) {
  const CameraModel camera = OverheadCamera(128, 128, {0.0, 0.0, 1.0});
  RenderOptions options;
  options.background_rgb = {1, 2, 3};
  // No table: the background shows between the shapes.
  const Shape red = Box({0.1, 0.1, 0.1}, {0.0, 0.15, 0.05}, 4, {255, 0, 0});
  const Shape green = Box({0.1, 0.1, 0.1}, {0.0, -0.15, 0.05}, 5, {0, 255, 0});
  const RenderedFrame f = MustRender({red, green}, camera, options);
  // Base +y is image left (image right = -y).
  const auto red_px =
      ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * Eigen::Vector3d(0, 0.15, 0.1));
  const auto green_px =
      ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * Eigen::Vector3d(0, -0.15, 0.1));
  ASSERT_TRUE(red_px && green_px);
  const int rr = static_cast<int>(red_px->y()), rc = static_cast<int>(red_px->x());
  const int gr = static_cast<int>(green_px->y()), gc = static_cast<int>(green_px->x());
  EXPECT_LT(rc, 64);
  EXPECT_EQ(f.instance.at<int>(rr, rc), 4);
  EXPECT_EQ(f.instance.at<int>(gr, gc), 5);
  // A top face lit by the default light: intensity ambient + (1 - ambient) n·(-l).
  const Eigen::Vector3d l = options.light_direction_B.normalized();
  const double intensity = options.ambient + (1.0 - options.ambient) * (-l.z());
  const int expected = static_cast<int>(std::lround(255.0 * intensity));
  EXPECT_NEAR(f.rgb.at<cv::Vec3b>(rr, rc)[0], expected, 1);
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(rr, rc)[1], 0);
  EXPECT_NEAR(f.rgb.at<cv::Vec3b>(gr, gc)[1], expected, 1);
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(gr, gc)[0], 0);
  // Background: id 0, NaN depth, background colour.
  EXPECT_EQ(f.instance.at<int>(64, 64), 0);
  EXPECT_TRUE(std::isnan(f.depth.at<float>(64, 64)));
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(64, 64), cv::Vec3b(1, 2, 3));
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(1, 2, 3));
}

TEST(RendererTest, TableCrossingNearPlaneRendersWithoutHoles) {
  // Camera 0.3 m above a 4 m table, pitched 45° down: much of the table lies behind the
  // camera, so its top triangles cross the near plane and must be clipped, not dropped.
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(256, 256, 60.0 * kPi / 180.0);
  const Eigen::Vector3d eye(0.0, 0.0, 0.3);
  camera.X_BC = LookAt(eye, eye + Eigen::Vector3d(1.0, 0.0, -1.0), -Eigen::Vector3d::UnitY());
  const RenderedFrame f = MustRender({Table(4.0)}, camera);
  double max_error = 0.0;
  for (int r = 0; r < 256; ++r) {
    for (int c = 0; c < 256; ++c) {
      ASSERT_EQ(f.instance.at<int>(r, c), kTableId) << r << "," << c;
      const auto z = ExpectedPlaneDepth(camera, c, r, 0.0);
      ASSERT_TRUE(z);
      max_error = std::max(max_error, std::abs(f.depth.at<float>(r, c) - *z));
    }
  }
  EXPECT_LT(max_error, 1e-4);
}

TEST(RendererTest, TiltedCameraAgreesWithProjectToPixelAtBoxCorners) {
  // Overhead camera tilted by 10° about its x axis.
  CameraModel camera = OverheadCamera(640, 480, {0.25, 0.0, 0.7});
  camera.X_BC.linear() =
      camera.X_BC.linear() *
      Eigen::AngleAxisd(10.0 * kPi / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix();
  Shape box = Box({0.12, 0.08, 0.06}, {0.4, 0.1, 0.03}, 9, {50, 200, 50});
  box.X_BS.linear() = Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const RenderedFrame f = MustRender({Table(), box}, camera);

  // Bounding box of the projected corners (a convex body's image hull has them as vertices).
  double u_min = 1e9, u_max = -1e9, v_min = 1e9, v_max = -1e9;
  for (int i = 0; i < 8; ++i) {
    const Eigen::Vector3d p_S(((i & 1) ? 0.5 : -0.5) * 0.12, ((i & 2) ? 0.5 : -0.5) * 0.08,
                              ((i & 4) ? 0.5 : -0.5) * 0.06);
    const auto uv = ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * (box.X_BS * p_S));
    ASSERT_TRUE(uv);
    u_min = std::min(u_min, uv->x());
    u_max = std::max(u_max, uv->x());
    v_min = std::min(v_min, uv->y());
    v_max = std::max(v_max, uv->y());
  }
  int c_min = 10000, c_max = -1, r_min = 10000, r_max = -1;
  std::set<std::array<int, 3>> colours;
  for (int r = 0; r < 480; ++r) {
    for (int c = 0; c < 640; ++c) {
      if (f.instance.at<int>(r, c) != 9) continue;
      c_min = std::min(c_min, c);
      c_max = std::max(c_max, c);
      r_min = std::min(r_min, r);
      r_max = std::max(r_max, r);
      const cv::Vec3b px = f.rgb.at<cv::Vec3b>(r, c);
      colours.insert({px[0], px[1], px[2]});
    }
  }
  ASSERT_GE(c_max, 0);
  EXPECT_NEAR(c_min + 0.5, u_min, 1.0);
  EXPECT_NEAR(c_max + 0.5, u_max, 1.0);
  EXPECT_NEAR(r_min + 0.5, v_min, 1.0);
  EXPECT_NEAR(r_max + 0.5, v_max, 1.0);
  // The tilt shows a side face too, shaded differently from the top (Lambertian).
  EXPECT_GE(colours.size(), 2u);
}

TEST(RendererTest, CylinderCapAndCapsuleTopDepths) {
  const CameraModel camera = OverheadCamera(256, 256, {0.0, 0.0, 1.0});
  Shape cylinder;
  cylinder.kind = ShapeKind::kCylinder;
  cylinder.radius_m = 0.05;
  cylinder.length_m = 0.2;
  cylinder.X_BS.translation() = Eigen::Vector3d(0.0, 0.0, 0.1);  // top cap at z = 0.2
  cylinder.instance_id = 11;
  RenderedFrame f = MustRender({Table(), cylinder}, camera);
  EXPECT_EQ(f.instance.at<int>(128, 128), 11);
  EXPECT_NEAR(f.depth.at<float>(128, 128), 0.8, 1e-4);
  // Cap silhouette radius f r / (camera distance to the cap).
  int count = 0;
  for (int c = 0; c < 256; ++c) count += f.instance.at<int>(128, c) == 11;
  EXPECT_NEAR(0.5 * count, camera.intrinsics.fx_px * 0.05 / 0.8, 1.0);

  Shape capsule = cylinder;
  capsule.kind = ShapeKind::kCapsule;
  capsule.instance_id = 12;  // top of the hemisphere at z = 0.25
  // Finer tessellation: near the pole the flat facets sit below the sphere by about
  // offset * tan(band / 2), with the pixel centres up to 0.7 px (2.4 mm) off the pole.
  RenderOptions fine;
  fine.curve_segments = 64;
  f = MustRender({Table(), capsule}, camera, fine);
  double min_depth = 1e9;
  for (int r = 0; r < 256; ++r) {
    for (int c = 0; c < 256; ++c) {
      if (f.instance.at<int>(r, c) == 12)
        min_depth = std::min<double>(min_depth, f.depth.at<float>(r, c));
    }
  }
  EXPECT_NEAR(min_depth, 0.75, 2e-4);
}

TEST(RendererTest, MeshBoxMatchesPrimitiveBox) {
  const CameraModel camera = OverheadCamera(128, 128, {0.0, 0.0, 0.8});
  Shape mesh;
  mesh.kind = ShapeKind::kMesh;
  for (int i = 0; i < 8; ++i) {
    mesh.mesh_vertices_m.emplace_back((i & 1) ? 0.05 : -0.05, (i & 2) ? 0.05 : -0.05,
                                      (i & 4) ? 0.05 : -0.05);
  }
  // Counter-clockwise seen from outside.
  mesh.mesh_triangles = {{0, 2, 3}, {0, 3, 1}, {4, 5, 7}, {4, 7, 6}, {0, 1, 5}, {0, 5, 4},
                         {2, 6, 7}, {2, 7, 3}, {0, 4, 6}, {0, 6, 2}, {1, 3, 7}, {1, 7, 5}};
  mesh.X_BS = Eigen::Translation3d(0.05, 0.0, 0.05) *
              Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 1, 0).normalized());
  mesh.instance_id = 6;
  Shape box = Box({0.1, 0.1, 0.1}, Eigen::Vector3d::Zero(), 6);
  box.X_BS = mesh.X_BS;
  const RenderedFrame fm = MustRender({Table(), mesh}, camera);
  const RenderedFrame fb = MustRender({Table(), box}, camera);
  int covered = 0, differing = 0;
  for (int r = 0; r < 128; ++r) {
    for (int c = 0; c < 128; ++c) {
      const bool in_mesh = fm.instance.at<int>(r, c) == 6;
      covered += in_mesh;
      differing += in_mesh != (fb.instance.at<int>(r, c) == 6);
      if (in_mesh && fb.instance.at<int>(r, c) == 6) {
        EXPECT_NEAR(fm.depth.at<float>(r, c), fb.depth.at<float>(r, c), 1e-5);
        for (int ch = 0; ch < 3; ++ch)
          EXPECT_NEAR(fm.rgb.at<cv::Vec3b>(r, c)[ch], fb.rgb.at<cv::Vec3b>(r, c)[ch], 1);
      }
    }
  }
  EXPECT_GT(covered, 300);
  EXPECT_EQ(differing, 0);
}

TEST(RendererTest, BackFacesAreCulled) {
  // A single triangle seen from behind (clockwise from the camera) is not drawn.
  const CameraModel camera = OverheadCamera(64, 64, {0.0, 0.0, 1.0});
  Shape tri;
  tri.kind = ShapeKind::kMesh;
  tri.mesh_vertices_m = {{-0.2, -0.2, 0.0}, {0.2, -0.2, 0.0}, {0.0, 0.2, 0.0}};
  tri.mesh_triangles = {{0, 1, 2}};  // normal +z: faces the camera above
  tri.instance_id = 2;
  EXPECT_EQ(MustRender({tri}, camera).instance.at<int>(32, 32), 2);
  tri.mesh_triangles = {{0, 2, 1}};  // normal -z: back face
  EXPECT_EQ(MustRender({tri}, camera).instance.at<int>(32, 32), 0);
}

TEST(RendererTest, SharedEdgesAreWatertightAndNotDoubleCounted) {
  // A fan of thin triangles around a centre covers the disc without holes.
  const CameraModel camera = OverheadCamera(97, 97, {0.013, -0.007, 1.0});
  Shape fan;
  fan.kind = ShapeKind::kMesh;
  fan.mesh_vertices_m.push_back(Eigen::Vector3d::Zero());
  const int n = 37;
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * kPi * i / n;
    fan.mesh_vertices_m.emplace_back(0.3 * std::cos(a), 0.3 * std::sin(a), 0.0);
  }
  for (int i = 0; i < n; ++i) fan.mesh_triangles.push_back({0, 1 + i, 1 + (i + 1) % n});
  fan.instance_id = 5;
  const RenderedFrame f = MustRender({fan}, camera);
  for (int r = 20; r < 77; ++r) {
    for (int c = 20; c < 77; ++c) {
      const auto p = PixelRayToBasePlane(camera, PixelCentre(c, r), 0.0);
      if (p->head<2>().norm() < 0.28) {
        EXPECT_EQ(f.instance.at<int>(r, c), 5) << r << "," << c;
      }
    }
  }
}

// Analytic reference: depth (camera z) and shape index of the nearest box entered by the ray
// through (u, v), by the slab method in each box's frame; index -1 when none.
std::pair<double, int> RayCastBoxes(const std::vector<Shape>& boxes, const CameraModel& camera,
                                    const Eigen::Vector2d& uv) {
  // With ray direction d_C = (x/z, y/z, 1), the ray parameter equals the camera-frame depth.
  const Eigen::Vector3d d_C = PixelToCamera(camera.intrinsics, uv, 1.0);
  double best = std::numeric_limits<double>::infinity();
  int best_index = -1;
  for (size_t i = 0; i < boxes.size(); ++i) {
    const Eigen::Isometry3d X_SC = boxes[i].X_BS.inverse() * camera.X_BC;
    const Eigen::Vector3d o = X_SC.translation();
    const Eigen::Vector3d d = X_SC.linear() * d_C;
    double t_in = -std::numeric_limits<double>::infinity();
    double t_out = std::numeric_limits<double>::infinity();
    for (int a = 0; a < 3; ++a) {
      const double h = 0.5 * boxes[i].box_size_m[a];
      if (std::abs(d[a]) < 1e-15) {
        if (std::abs(o[a]) > h) t_in = std::numeric_limits<double>::infinity();
        continue;
      }
      double t0 = (-h - o[a]) / d[a], t1 = (h - o[a]) / d[a];
      if (t0 > t1) std::swap(t0, t1);
      t_in = std::max(t_in, t0);
      t_out = std::min(t_out, t1);
    }
    if (t_in <= t_out && t_in > 0.0 && t_in < best) {
      best = t_in;
      best_index = static_cast<int>(i);
    }
  }
  return {best, best_index};
}

TEST(RendererTest, RandomBoxScenesMatchAnalyticRayCasting) {
  std::mt19937 rng(1234);
  auto uniform = [&rng](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  int compared = 0;
  for (int scene = 0; scene < 12; ++scene) {
    // A table and five randomly posed boxes around the origin.
    std::vector<Shape> boxes = {Table()};
    for (int b = 0; b < 5; ++b) {
      Shape box = Box({uniform(0.03, 0.15), uniform(0.03, 0.15), uniform(0.03, 0.15)},
                      {uniform(-0.15, 0.15), uniform(-0.15, 0.15), uniform(0.0, 0.12)}, 10 + b);
      box.X_BS.linear() =
          Eigen::Quaterniond(uniform(-1, 1), uniform(-1, 1), uniform(-1, 1), uniform(-1, 1))
              .normalized()
              .toRotationMatrix();
      boxes.push_back(box);
    }
    // A camera 0.6-1.0 m away, above the table, looking near the origin.
    const double azimuth = uniform(-kPi, kPi), elevation = uniform(0.3, 1.5);
    const double range = uniform(0.6, 1.0);
    const Eigen::Vector3d eye =
        range * Eigen::Vector3d(std::cos(elevation) * std::cos(azimuth),
                                std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
    CameraModel camera;
    camera.intrinsics = IntrinsicsFromFov(160, 120, uniform(0.8, 1.3));
    const Eigen::Vector3d target(uniform(-0.05, 0.05), uniform(-0.05, 0.05), 0.0);
    camera.X_BC = LookAt(eye, target, Eigen::Vector3d(-std::sin(azimuth), std::cos(azimuth), 0));
    const RenderedFrame f = MustRender(boxes, camera);

    for (int r = 0; r < 120; ++r) {
      for (int c = 0; c < 160; ++c) {
        const Eigen::Vector2d uv = PixelCentre(c, r);
        const auto [z, index] = RayCastBoxes(boxes, camera, uv);
        // Compare away from silhouettes: the same surface 0.75 px around, and a depth slope
        // that bounds the effect of snapping vertices to 1/256 px.
        bool interior = index >= 0;
        double slope = 0.0;
        for (int k = 0; k < 4 && interior; ++k) {
          const Eigen::Vector2d offset(k < 2 ? (k == 0 ? 0.75 : -0.75) : 0.0,
                                       k >= 2 ? (k == 2 ? 0.75 : -0.75) : 0.0);
          const auto [zn, in] = RayCastBoxes(boxes, camera, uv + offset);
          interior = in == index;
          slope = std::max(slope, std::abs(zn - z) / 0.75);
        }
        if (!interior) continue;
        ++compared;
        ASSERT_EQ(f.instance.at<int>(r, c), boxes[index].instance_id)
            << scene << ": " << r << "," << c;
        ASSERT_NEAR(f.depth.at<float>(r, c), z, 1e-4 + 0.01 * slope)
            << scene << ": " << r << "," << c;
      }
    }
  }
  EXPECT_GT(compared, 12 * 160 * 120 / 2);
}

TEST(RendererTest, RejectsBadIntrinsicsNamingTheField) {
  const Renderer renderer;
  CameraModel camera = OverheadCamera(64, 64, {0, 0, 1});
  camera.intrinsics.width_px = 0;
  EXPECT_THAT(renderer.Render({Table()}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width_px")));
  camera.intrinsics.width_px = 4097;
  EXPECT_THAT(renderer.Render({Table()}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width_px")));
  camera.intrinsics.width_px = 64;
  camera.intrinsics.height_px = -1;
  EXPECT_THAT(renderer.Render({Table()}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("height_px")));
  camera.intrinsics.height_px = 64;
  camera.intrinsics.fx_px = 0.0;
  EXPECT_THAT(renderer.Render({Table()}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fx_px")));
  camera = OverheadCamera(64, 64, {0, 0, 1});
  camera.X_BC.translation().x() = std::nan("");
  EXPECT_THAT(renderer.Render({Table()}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("X_BC")));
}

TEST(RendererTest, RejectsMalformedShapesNamingTheField) {
  const Renderer renderer;
  const CameraModel camera = OverheadCamera(64, 64, {0, 0, 1});
  Shape nan_pose = Table();
  nan_pose.X_BS.linear()(0, 0) = std::nan("");
  EXPECT_THAT(renderer.Render({Table(), nan_pose}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[1].X_BS")));
  Shape scaled = Table();
  scaled.X_BS.linear() *= 2.0;
  EXPECT_THAT(renderer.Render({scaled}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[0].X_BS")));
  Shape unknown = Table();
  unknown.kind = static_cast<ShapeKind>(42);
  EXPECT_THAT(renderer.Render({unknown}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[0].kind")));
  Shape bad_vertex;
  bad_vertex.kind = ShapeKind::kMesh;
  bad_vertex.mesh_vertices_m = {{0, 0, std::nan("")}};
  EXPECT_THAT(
      renderer.Render({bad_vertex}, camera),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[0].mesh_vertices_m[0]")));
  Shape negative = Table();
  negative.box_size_m.y() = -0.1;
  EXPECT_THAT(renderer.Render({negative}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[0].box_size_m")));
  Shape sphere;
  sphere.kind = ShapeKind::kSphere;
  sphere.radius_m = std::nan("");
  EXPECT_THAT(renderer.Render({sphere}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[0].radius_m")));
  Shape capsule;
  capsule.kind = ShapeKind::kCapsule;
  capsule.radius_m = 0.1;
  capsule.length_m = -1.0;
  EXPECT_THAT(renderer.Render({capsule}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("shapes[0].length_m")));
  Shape mesh;
  mesh.kind = ShapeKind::kMesh;
  mesh.mesh_vertices_m = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  mesh.mesh_triangles = {{0, 1, 2}, {0, 2, 3}};
  EXPECT_THAT(renderer.Render({mesh}, camera), StatusIs(absl::StatusCode::kInvalidArgument,
                                                        HasSubstr("shapes[0].mesh_triangles[1]")));
  mesh.mesh_triangles = {{0, -1, 2}};
  EXPECT_THAT(renderer.Render({mesh}, camera),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("mesh_triangles[0]")));
}

TEST(RendererTest, RejectsBadOptionsNamingTheField) {
  const Renderer renderer;
  const CameraModel camera = OverheadCamera(64, 64, {0, 0, 1});
  RenderOptions o;
  o.near_m = 0.0;
  EXPECT_THAT(renderer.Render({Table()}, camera, o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("near_m")));
  o = {};
  o.curve_segments = 4;
  EXPECT_THAT(renderer.Render({Table()}, camera, o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("curve_segments")));
  o = {};
  o.ambient = 1.5;
  EXPECT_THAT(renderer.Render({Table()}, camera, o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("ambient")));
  o = {};
  o.light_direction_B = Eigen::Vector3d::Zero();
  EXPECT_THAT(renderer.Render({Table()}, camera, o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("light_direction_B")));
}

// A cluttered scene of every primitive kind.
std::vector<Shape> ClutterScene() {
  std::vector<Shape> shapes = {Table()};
  for (int i = 0; i < 6; ++i) {
    Shape s;
    s.kind = static_cast<ShapeKind>(i % 4);
    s.box_size_m = {0.05, 0.03, 0.04};
    s.radius_m = 0.02;
    s.length_m = 0.05;
    s.X_BS = Eigen::Translation3d(0.2 + 0.04 * i, -0.1 + 0.045 * i, 0.03) *
             Eigen::AngleAxisd(0.7 * i, Eigen::Vector3d(1, 0.5, 0.2).normalized());
    s.rgb = {static_cast<unsigned char>(40 * i), 128, static_cast<unsigned char>(250 - 30 * i)};
    s.instance_id = 100 + i;
    shapes.push_back(s);
  }
  return shapes;
}

bool BytesEqual(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && a.isContinuous() && b.isContinuous() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

TEST(RendererTest, RendersAreBitForBitDeterministicAcrossCallsAndThreads) {
  CameraModel camera = OverheadCamera(160, 120, {0.3, 0.0, 0.6});
  camera.X_BC.linear() =
      camera.X_BC.linear() * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const std::vector<Shape> shapes = ClutterScene();
  RenderOptions noisy;
  noisy.rgb_noise_stddev = 3.0;
  noisy.depth_noise_stddev_m = 0.001;
  noisy.noise_seed = 42;
  for (const RenderOptions& options : {RenderOptions{}, noisy}) {
    const RenderedFrame a = MustRender(shapes, camera, options);
    RenderedFrame b, c;
    std::thread t1([&] { b = MustRender(shapes, camera, options); });
    std::thread t2([&] { c = MustRender(shapes, camera, options); });
    t1.join();
    t2.join();
    for (const RenderedFrame* other : {&b, &c}) {
      EXPECT_TRUE(BytesEqual(a.rgb, other->rgb));
      EXPECT_TRUE(BytesEqual(a.depth, other->depth));
      EXPECT_TRUE(BytesEqual(a.instance, other->instance));
    }
    std::set<int> ids;
    for (int r = 0; r < 120; ++r) {
      for (int col = 0; col < 160; ++col) ids.insert(a.instance.at<int>(r, col));
    }
    EXPECT_EQ(ids.size(), 7u);  // table and all six objects visible
  }
}

TEST(RendererTest, RenderIntoReusesMatchingImagesAndEqualsRender) {
  const CameraModel camera = OverheadCamera(96, 64, {0.3, 0.0, 0.6});
  const std::vector<Shape> shapes = ClutterScene();
  const RenderedFrame expected = MustRender(shapes, camera);
  RenderedFrame frame;
  ASSERT_TRUE(Renderer().RenderInto(shapes, camera, {}, frame).ok());
  const std::uint8_t* rgb_data = frame.rgb.data;
  const std::uint8_t* depth_data = frame.depth.data;
  // A second render into the same frame (after scribbling on it) reuses the memory.
  frame.depth.setTo(-1.0f);
  frame.instance.setTo(77);
  ASSERT_TRUE(Renderer().RenderInto(shapes, camera, {}, frame).ok());
  EXPECT_EQ(frame.rgb.data, rgb_data);
  EXPECT_EQ(frame.depth.data, depth_data);
  EXPECT_TRUE(BytesEqual(frame.rgb, expected.rgb));
  EXPECT_TRUE(BytesEqual(frame.depth, expected.depth));
  EXPECT_TRUE(BytesEqual(frame.instance, expected.instance));
  // Errors leave the frame untouched.
  CameraModel bad = camera;
  bad.intrinsics.fy_px = -1.0;
  EXPECT_THAT(Renderer().RenderInto(shapes, bad, {}, frame),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fy_px")));
  EXPECT_TRUE(BytesEqual(frame.depth, expected.depth));
}

TEST(RendererTest, ReleasedFrameBuffersAreRecycled) {
  const CameraModel camera = OverheadCamera(200, 100, {0.0, 0.0, 1.0});
  const std::uint8_t* first_rgb = nullptr;
  {
    const RenderedFrame f = MustRender({Table()}, camera);
    first_rgb = f.rgb.data;
    // Copies of a frame keep their data alive independently of the pool.
    cv::Mat copy = f.depth;
    EXPECT_EQ(copy.data, f.depth.data);
  }
  const size_t pooled = internal::PooledMatAllocator::Get()->pooled_bytes();
  EXPECT_GE(pooled, 200u * 100u * (3 + 4 + 4));
  const RenderedFrame again = MustRender({Table()}, camera);
  EXPECT_EQ(again.rgb.data, first_rgb);
  EXPECT_EQ(internal::PooledMatAllocator::Get()->pooled_bytes(), pooled - 200u * 100u * 11);
  EXPECT_NEAR(again.depth.at<float>(50, 100), 1.0, 1e-6);
  // A frame kept alive while another is rendered gets distinct memory.
  const RenderedFrame other = MustRender({Table()}, camera);
  EXPECT_NE(other.rgb.data, again.rgb.data);
  EXPECT_NE(other.depth.data, again.depth.data);
  EXPECT_NE(other.instance.data, again.instance.data);
  EXPECT_NE(other.depth.data, other.instance.data);
}

TEST(RendererTest, NoiseIsOffByDefaultAndSeededWhenOn) {
  const CameraModel camera = OverheadCamera(64, 64, {0.0, 0.0, 1.0});
  const RenderedFrame clean = MustRender({Table()}, camera);
  RenderOptions noisy;
  noisy.rgb_noise_stddev = 5.0;
  noisy.depth_noise_stddev_m = 0.002;
  noisy.noise_seed = 1;
  const RenderedFrame n1 = MustRender({Table()}, camera, noisy);
  noisy.noise_seed = 2;
  const RenderedFrame n2 = MustRender({Table()}, camera, noisy);
  EXPECT_FALSE(BytesEqual(clean.rgb, n1.rgb));
  EXPECT_FALSE(BytesEqual(n1.depth, n2.depth));
  // Noise has roughly the requested spread around the clean depth.
  double sum_sq = 0.0;
  for (int r = 0; r < 64; ++r) {
    for (int c = 0; c < 64; ++c) {
      EXPECT_FLOAT_EQ(clean.depth.at<float>(r, c), clean.depth.at<float>(0, 0));
      const double e = n1.depth.at<float>(r, c) - clean.depth.at<float>(r, c);
      sum_sq += e * e;
    }
  }
  EXPECT_NEAR(std::sqrt(sum_sq / (64 * 64)), 0.002, 0.0003);
}

}  // namespace
}  // namespace clasp::render
