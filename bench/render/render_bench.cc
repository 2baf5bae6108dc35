// Renderer throughput on one core for a tabletop scene like the simulator's: a table box,
// 3 flat zone boxes, 8 objects of 5-6 primitives and 12 arm links (60 primitives).
// Prints milliseconds per frame at 128×128 (observation camera) and 512×512 (render camera).

#include <cmath>
#include <string>
#include <vector>

#include "benchmark/benchmark.h"
#include "services/simulator/render/renderer.h"

namespace clasp::render {
namespace {

constexpr double kPi = 3.14159265358979323846;

Shape MakeShape(ShapeKind kind, const Eigen::Isometry3d& X_BS, int id, cv::Vec3b rgb) {
  Shape s;
  s.kind = kind;
  s.X_BS = X_BS;
  s.instance_id = id;
  s.rgb = rgb;
  return s;
}

std::vector<Shape> TabletopScene() {
  std::vector<Shape> shapes;
  // Table (top at z = 0) and three thin zone boxes on it.
  Shape table = MakeShape(ShapeKind::kBox, Eigen::Isometry3d(Eigen::Translation3d(0.3, 0, -0.025)),
                          1, {150, 120, 90});
  table.box_size_m = {1.2, 1.0, 0.05};
  shapes.push_back(table);
  for (int z = 0; z < 3; ++z) {
    Shape zone = MakeShape(ShapeKind::kBox,
                           Eigen::Isometry3d(Eigen::Translation3d(0.15 + 0.15 * z, 0.3, 0.001)),
                           2 + z, {static_cast<unsigned char>(60 + 60 * z), 160, 200});
    zone.box_size_m = {0.14, 0.14, 0.002};
    shapes.push_back(zone);
  }
  // Eight objects, each a cluster of 5-6 primitives of mixed kinds.
  for (int o = 0; o < 8; ++o) {
    const Eigen::Vector3d centre(0.2 + 0.06 * (o % 4), -0.15 + 0.12 * (o / 4), 0.03);
    const int parts = o < 4 ? 6 : 5;
    for (int p = 0; p < parts; ++p) {
      const auto kind = static_cast<ShapeKind>((o + p) % 4);
      Eigen::Isometry3d X_BS =
          Eigen::Translation3d(
              centre + Eigen::Vector3d(0.012 * std::cos(p), 0.012 * std::sin(p), 0.004 * p)) *
          Eigen::AngleAxisd(0.5 * p + o, Eigen::Vector3d(0.3, 0.4, 1).normalized());
      Shape s = MakeShape(kind, X_BS, 10 + o, {static_cast<unsigned char>(30 * o), 200, 90});
      s.box_size_m = {0.03, 0.02, 0.025};
      s.radius_m = 0.012;
      s.length_m = 0.025;
      shapes.push_back(s);
    }
  }
  // Arm: 12 links, alternating boxes and cylinders, reaching over the table.
  Eigen::Isometry3d X_BL = Eigen::Isometry3d::Identity();
  X_BL.translation() = Eigen::Vector3d(0.0, 0.0, 0.05);
  for (int l = 0; l < 12; ++l) {
    const ShapeKind kind = l % 2 == 0 ? ShapeKind::kBox : ShapeKind::kCylinder;
    Shape s = MakeShape(kind, X_BL, 100 + l, {40, 40, 40});
    s.box_size_m = {0.04, 0.04, 0.06};
    s.radius_m = 0.02;
    s.length_m = 0.06;
    shapes.push_back(s);
    X_BL = X_BL * Eigen::Translation3d(0, 0, 0.05) *
           Eigen::AngleAxisd(l < 6 ? 0.25 : 0.1, Eigen::Vector3d::UnitY());
  }
  return shapes;
}

CameraModel SceneCamera(int size_px) {
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(size_px, size_px, 60.0 * kPi / 180.0);
  camera.X_BC = LookAt({0.35, 0.0, 0.75}, {0.3, 0.0, 0.0}, -Eigen::Vector3d::UnitY());
  return camera;
}

void BM_RenderTabletop(benchmark::State& state) {
  const int size_px = static_cast<int>(state.range(0));
  const std::vector<Shape> shapes = TabletopScene();
  const CameraModel camera = SceneCamera(size_px);
  const Renderer renderer;
  for (auto _ : state) {
    absl::StatusOr<RenderedFrame> frame = renderer.Render(shapes, camera);
    if (!frame.ok()) {
      state.SkipWithError(std::string(frame.status().message()).c_str());
      break;
    }
    benchmark::DoNotOptimize(frame->rgb.data);
  }
  state.counters["primitives"] = static_cast<double>(shapes.size());
}
BENCHMARK(BM_RenderTabletop)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

// The same with the output images reused between frames (a simulator streaming frames).
void BM_RenderIntoTabletop(benchmark::State& state) {
  const int size_px = static_cast<int>(state.range(0));
  const std::vector<Shape> shapes = TabletopScene();
  const CameraModel camera = SceneCamera(size_px);
  const Renderer renderer;
  RenderedFrame frame;
  for (auto _ : state) {
    absl::Status status = renderer.RenderInto(shapes, camera, RenderOptions{}, frame);
    if (!status.ok()) {
      state.SkipWithError(std::string(status.message()).c_str());
      break;
    }
    benchmark::DoNotOptimize(frame.rgb.data);
  }
  state.counters["primitives"] = static_cast<double>(shapes.size());
}
BENCHMARK(BM_RenderIntoTabletop)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace clasp::render

BENCHMARK_MAIN();
