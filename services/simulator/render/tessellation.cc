#include "services/simulator/render/tessellation.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <utility>

namespace clasp::render::internal {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Appends a triangle, flipped if needed so that its geometric normal (for a representative
// instance: unit scale, length 1) points the same way as its vertices' shading normals.
// Degenerate triangles (e.g. at a pole) are dropped.
void AddTriangle(UnitMesh& mesh, int a, int b, int c) {
  auto rep = [&](int i) {
    return Eigen::Vector3d(mesh.dir[i] + mesh.z_sign[i] * 0.5 * Eigen::Vector3d::UnitZ());
  };
  const Eigen::Vector3d n_geo = (rep(b) - rep(a)).cross(rep(c) - rep(a));
  if (n_geo.norm() < 1e-12) return;
  const Eigen::Vector3d n_ref = mesh.normal[a] + mesh.normal[b] + mesh.normal[c];
  if (n_geo.dot(n_ref) < 0.0) std::swap(b, c);
  mesh.triangles.push_back({a, b, c});
}

int AddVertex(UnitMesh& mesh, const Eigen::Vector3d& dir, double z_sign,
              const Eigen::Vector3d& normal) {
  mesh.dir.push_back(dir);
  mesh.z_sign.push_back(z_sign);
  mesh.normal.push_back(normal);
  return static_cast<int>(mesh.dir.size()) - 1;
}

// A latitude ring at polar angle theta_rad (0 = +z pole) with `segments` vertices whose normal
// is the radial unit vector; a ring at a pole collapses to one vertex.
std::vector<int> AddLatitudeRing(UnitMesh& mesh, int segments, double theta_rad, double z_sign) {
  const double s = std::sin(theta_rad);
  const double c = std::cos(theta_rad);
  if (std::abs(s) < 1e-12) {
    const Eigen::Vector3d pole(0.0, 0.0, c > 0.0 ? 1.0 : -1.0);
    return {AddVertex(mesh, pole, z_sign, pole)};
  }
  std::vector<int> ring;
  ring.reserve(segments);
  for (int j = 0; j < segments; ++j) {
    const double phi = 2.0 * kPi * j / segments;
    const Eigen::Vector3d d(s * std::cos(phi), s * std::sin(phi), c);
    ring.push_back(AddVertex(mesh, d, z_sign, d));
  }
  return ring;
}

// Joins two consecutive rings (either may be a single pole vertex) with triangles.
void JoinRings(UnitMesh& mesh, const std::vector<int>& a, const std::vector<int>& b, int segments) {
  for (int j = 0; j < segments; ++j) {
    const int k = (j + 1) % segments;
    if (a.size() == 1) {
      AddTriangle(mesh, a[0], b[j], b[k]);
    } else if (b.size() == 1) {
      AddTriangle(mesh, a[j], a[k], b[0]);
    } else {
      AddTriangle(mesh, a[j], a[k], b[k]);
      AddTriangle(mesh, a[j], b[k], b[j]);
    }
  }
}

// A stack of latitude rings (polar angle, z sign) joined in order.
UnitMesh BuildRingStack(int segments, const std::vector<std::pair<double, double>>& rings) {
  UnitMesh mesh;
  std::vector<int> previous;
  for (const auto& [theta, z_sign] : rings) {
    std::vector<int> ring = AddLatitudeRing(mesh, segments, theta, z_sign);
    if (!previous.empty()) JoinRings(mesh, previous, ring, segments);
    previous = std::move(ring);
  }
  return mesh;
}

UnitMesh BuildBox() {
  UnitMesh mesh;
  for (int axis = 0; axis < 3; ++axis) {
    const int u = (axis + 1) % 3;
    const int v = (axis + 2) % 3;
    for (double side : {-1.0, 1.0}) {
      Eigen::Vector3d normal = Eigen::Vector3d::Zero();
      normal[axis] = side;
      int corner[4];
      const double su[4] = {-0.5, 0.5, 0.5, -0.5};
      const double sv[4] = {-0.5, -0.5, 0.5, 0.5};
      for (int i = 0; i < 4; ++i) {
        Eigen::Vector3d d = 0.5 * normal;
        d[u] = su[i];
        d[v] = sv[i];
        corner[i] = AddVertex(mesh, d, 0.0, normal);
      }
      AddTriangle(mesh, corner[0], corner[1], corner[2]);
      AddTriangle(mesh, corner[0], corner[2], corner[3]);
    }
  }
  return mesh;
}

UnitMesh BuildCylinder(int segments) {
  // Side: two radial rings at z = ±length/2.
  UnitMesh mesh = BuildRingStack(segments, {{kPi / 2, 1.0}, {kPi / 2, -1.0}});
  // Caps: a centre vertex and a ring with the cap's axial normal.
  for (double side : {-1.0, 1.0}) {
    const Eigen::Vector3d normal(0.0, 0.0, side);
    const int centre = AddVertex(mesh, Eigen::Vector3d::Zero(), side, normal);
    std::vector<int> ring;
    for (int j = 0; j < segments; ++j) {
      const double phi = 2.0 * kPi * j / segments;
      ring.push_back(
          AddVertex(mesh, Eigen::Vector3d(std::cos(phi), std::sin(phi), 0.0), side, normal));
    }
    for (int j = 0; j < segments; ++j) {
      AddTriangle(mesh, centre, ring[j], ring[(j + 1) % segments]);
    }
  }
  return mesh;
}

}  // namespace

UnitMeshes BuildUnitMeshes(int segments) {
  UnitMeshes meshes;
  meshes.box = BuildBox();

  const int sphere_bands = segments / 2;
  std::vector<std::pair<double, double>> sphere_rings;
  for (int i = 0; i <= sphere_bands; ++i) sphere_rings.emplace_back(kPi * i / sphere_bands, 0.0);
  meshes.sphere = BuildRingStack(segments, sphere_rings);

  meshes.cylinder = BuildCylinder(segments);

  // Capsule: the top hemisphere moves to +length/2, the bottom one to -length/2; the equator
  // appears in both, and joining the two copies forms the cylindrical side.
  const int cap_bands = std::max(2, segments / 4);
  std::vector<std::pair<double, double>> capsule_rings;
  for (int i = 0; i <= cap_bands; ++i) capsule_rings.emplace_back(0.5 * kPi * i / cap_bands, 1.0);
  for (int i = 0; i <= cap_bands; ++i) {
    capsule_rings.emplace_back(0.5 * kPi + 0.5 * kPi * i / cap_bands, -1.0);
  }
  meshes.capsule = BuildRingStack(segments, capsule_rings);
  return meshes;
}

const UnitMeshes& GetUnitMeshes(int segments) {
  static std::mutex mutex;
  static std::map<int, std::unique_ptr<const UnitMeshes>> cache;
  std::lock_guard<std::mutex> lock(mutex);
  auto& entry = cache[segments];
  if (entry == nullptr) entry = std::make_unique<const UnitMeshes>(BuildUnitMeshes(segments));
  return *entry;
}

}  // namespace clasp::render::internal
