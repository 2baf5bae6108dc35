#include "services/simulator/render/tessellation.h"

#include <map>
#include <utility>

#include "gtest/gtest.h"

namespace clasp::render::internal {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Positions of a unit mesh instantiated with the given scale and cylinder length.
std::vector<Eigen::Vector3d> Instantiate(const UnitMesh& mesh, const Eigen::Vector3d& scale,
                                         double length_m) {
  std::vector<Eigen::Vector3d> p;
  for (size_t i = 0; i < mesh.dir.size(); ++i) {
    p.push_back(mesh.dir[i].cwiseProduct(scale) +
                mesh.z_sign[i] * 0.5 * length_m * Eigen::Vector3d::UnitZ());
  }
  return p;
}

// Signed volume by the divergence theorem: positive iff triangles face outward.
double SignedVolume(const UnitMesh& mesh, const std::vector<Eigen::Vector3d>& p) {
  double v = 0.0;
  for (const auto& t : mesh.triangles) v += p[t[0]].dot(p[t[1]].cross(p[t[2]])) / 6.0;
  return v;
}

// Every triangle of a convex shape centred at the origin faces away from the origin.
void ExpectOutwardFacing(const UnitMesh& mesh, const std::vector<Eigen::Vector3d>& p) {
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d n = (p[t[1]] - p[t[0]]).cross(p[t[2]] - p[t[0]]);
    const Eigen::Vector3d centroid = (p[t[0]] + p[t[1]] + p[t[2]]) / 3.0;
    EXPECT_GT(n.dot(centroid), 0.0);
  }
}

// Closed surface: positions welded, every directed edge has exactly one reverse partner.
void ExpectClosed(const UnitMesh& mesh, const std::vector<Eigen::Vector3d>& p) {
  std::map<std::array<double, 3>, int> weld;
  std::vector<int> id(p.size());
  for (size_t i = 0; i < p.size(); ++i) {
    const std::array<double, 3> key = {std::round(p[i].x() * 1e9), std::round(p[i].y() * 1e9),
                                       std::round(p[i].z() * 1e9)};
    id[i] = weld.emplace(key, static_cast<int>(weld.size())).first->second;
  }
  std::map<std::pair<int, int>, int> edges;
  for (const auto& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) ++edges[{id[t[k]], id[t[(k + 1) % 3]]}];
  }
  for (const auto& [edge, count] : edges) {
    EXPECT_EQ(count, 1);
    const auto reverse = edges.find({edge.second, edge.first});
    ASSERT_NE(reverse, edges.end());
    EXPECT_EQ(reverse->second, 1);
  }
}

TEST(TessellationTest, BoxIsClosedOutwardAndHasExactVolume) {
  const UnitMeshes m = BuildUnitMeshes(24);
  EXPECT_EQ(m.box.triangles.size(), 12u);
  const auto p = Instantiate(m.box, Eigen::Vector3d(0.2, 0.3, 0.5), 0.0);
  ExpectClosed(m.box, p);
  ExpectOutwardFacing(m.box, p);
  EXPECT_NEAR(SignedVolume(m.box, p), 0.2 * 0.3 * 0.5, 1e-12);
}

TEST(TessellationTest, SphereApproachesBallVolume) {
  for (int segments : {8, 24, 64}) {
    const UnitMeshes m = BuildUnitMeshes(segments);
    const auto p = Instantiate(m.sphere, Eigen::Vector3d::Constant(0.1), 0.0);
    ExpectClosed(m.sphere, p);
    ExpectOutwardFacing(m.sphere, p);
    const double exact = 4.0 / 3.0 * kPi * 1e-3;
    const double v = SignedVolume(m.sphere, p);
    EXPECT_LT(v, exact);  // inscribed polyhedron
    EXPECT_GT(v, exact * (segments >= 24 ? 0.97 : 0.7)) << segments;
  }
}

TEST(TessellationTest, CylinderAndCapsuleAreClosedWithExpectedVolume) {
  const UnitMeshes m = BuildUnitMeshes(48);
  const double r = 0.05, length = 0.2;
  const auto pc = Instantiate(m.cylinder, Eigen::Vector3d::Constant(r), length);
  ExpectClosed(m.cylinder, pc);
  ExpectOutwardFacing(m.cylinder, pc);
  EXPECT_NEAR(SignedVolume(m.cylinder, pc), kPi * r * r * length, 0.01 * kPi * r * r * length);

  const auto pk = Instantiate(m.capsule, Eigen::Vector3d::Constant(r), length);
  ExpectClosed(m.capsule, pk);
  ExpectOutwardFacing(m.capsule, pk);
  const double capsule = kPi * r * r * length + 4.0 / 3.0 * kPi * r * r * r;
  EXPECT_NEAR(SignedVolume(m.capsule, pk), capsule, 0.015 * capsule);
  // Extremes along z: the hemisphere poles at ±(length/2 + r).
  double z_max = -1.0;
  for (const auto& q : pk) z_max = std::max(z_max, q.z());
  EXPECT_DOUBLE_EQ(z_max, 0.5 * length + r);
}

TEST(TessellationTest, CacheReturnsSameObjectPerLevel) {
  const UnitMeshes* a = &GetUnitMeshes(24);
  const UnitMeshes* b = &GetUnitMeshes(24);
  const UnitMeshes* c = &GetUnitMeshes(32);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  EXPECT_EQ(a->sphere.triangles.size(), BuildUnitMeshes(24).sphere.triangles.size());
}

}  // namespace
}  // namespace clasp::render::internal
