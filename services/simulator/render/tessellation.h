#pragma once
// Unit tessellations of the renderer's primitive shapes, built once per tessellation level and
// shared read-only between threads. Internal to clasp_render (used by renderer.cc and tests).
//
// A unit mesh is instantiated for one shape by mapping each vertex i to the shape frame S as
//   p_S = dir[i] .* scale + z_sign[i] * (length_m / 2) * e_z,
// where scale = box_size_m for boxes and (radius_m, radius_m, radius_m) for round shapes, so
// one cached mesh serves every size (a capsule's hemispheres slide apart along z; a cylinder's
// rings move to ±length/2). normal[i] is the outward unit shading normal in S, valid for any
// positive scale (box normals are axis-aligned; round normals are radial in x, y).

#include <array>
#include <vector>

#include "Eigen/Geometry"

namespace clasp::render::internal {

struct UnitMesh {
  std::vector<Eigen::Vector3d> dir;
  std::vector<double> z_sign;  // -1, 0 or +1 per vertex
  std::vector<Eigen::Vector3d> normal;
  // Counter-clockwise seen from outside (outward geometric normal), no degenerate triangles.
  std::vector<std::array<int, 3>> triangles;
};

struct UnitMeshes {
  UnitMesh box;       // 24 vertices (4 per face, flat normals), 12 triangles
  UnitMesh sphere;    // segments around, segments/2 latitude bands
  UnitMesh cylinder;  // side of `segments` quads plus two capped fans
  UnitMesh capsule;   // two hemispheres of segments/4 bands each plus the cylindrical side
};

// The unit meshes for `segments` segments around a circle (8 <= segments <= 256; the caller
// validates). Cached: the first call for a level builds it (under a mutex), later calls return
// the same immutable object. Never null.
const UnitMeshes& GetUnitMeshes(int segments);

// Builds the meshes without caching (exposed for tests).
UnitMeshes BuildUnitMeshes(int segments);

}  // namespace clasp::render::internal
