#pragma once
// Headless, deterministic CPU rasteriser for the simulator's camera: no GPU, no display, no
// OpenGL. Shapes (boxes, spheres, cylinders, capsules, triangle meshes) given in the base
// frame B are tessellated into triangles, moved into the camera optical frame C, clipped
// against the near plane, perspective-projected and z-buffered. The output is an RGB image
// with Lambertian shading, a depth image (camera-frame z in metres) and an instance-id image.
//
// Conventions (services/common/camera.h): optical frame z out of the lens, x right, y down;
// pixel (u, v) has its origin at the top-left corner of the top-left pixel, so the centre of
// pixel (col, row) is (col + 0.5, row + 0.5), consistent with clasp::ProjectToPixel.

#include <array>
#include <cstdint>
#include <vector>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"

namespace clasp::render {

enum class ShapeKind { kBox, kSphere, kCylinder, kCapsule, kMesh };

// One renderable shape. Sizes in metres, in the shape's local frame S, whose pose in the base
// (world) frame B is X_BS. Cylinders and capsules are centred on S with their axis along S's
// z (ODE convention: length_m is the length of the cylindrical part; a capsule adds a
// hemisphere of radius_m at each end).
struct Shape {
  ShapeKind kind = ShapeKind::kBox;
  Eigen::Vector3d box_size_m = Eigen::Vector3d::Zero();  // kBox: full extents along local x, y, z
  double radius_m = 0.0;                                 // kSphere, kCylinder, kCapsule
  double length_m = 0.0;  // kCylinder, kCapsule: length of the cylindrical part along local z
  std::vector<Eigen::Vector3d> mesh_vertices_m;    // kMesh: local-frame vertices
  std::vector<std::array<int, 3>> mesh_triangles;  // kMesh: counter-clockwise seen from outside
  Eigen::Isometry3d X_BS = Eigen::Isometry3d::Identity();  // shape pose in the base frame B
  cv::Vec3b rgb{200, 200, 200};                            // base colour, RGB order
  int instance_id = 0;  // written to the instance image; 0 = background
};

// Images of one render, all of the camera's size (height_px rows × width_px columns).
struct RenderedFrame {
  cv::Mat rgb;       // CV_8UC3, RGB order
  cv::Mat depth;     // CV_32FC1, metres along the optical axis (camera z); NaN where no surface
  cv::Mat instance;  // CV_32SC1, instance_id of the nearest surface; 0 where none
};

// Optional render settings. The defaults give a plain, noise-free, deterministic image.
struct RenderOptions {
  // Direction the light travels, in the base frame B (need not be unit length; must be
  // finite and non-zero). Default: from above, slightly from +x/+y, so box sides are shaded
  // differently from their tops.
  Eigen::Vector3d light_direction_B{-0.3, -0.2, -1.0};
  // Ambient share of the shading in [0, 1]: colour = rgb * (ambient + (1 - ambient) * max(0,
  // n·l)).
  double ambient = 0.35;
  // Colour of pixels that see no surface, RGB order.
  cv::Vec3b background_rgb{0, 0, 0};
  // Near clipping plane, camera z in metres (> 0). Surfaces nearer than this are cut away.
  double near_m = 0.01;
  // Tessellation level of curved shapes: segments around a circle (>= 8, <= 256). Spheres
  // use segments/2 rings.
  int curve_segments = 24;
  // Standard deviation of zero-mean Gaussian noise added to the RGB channels (0 = off).
  // Seeded by noise_seed, so renders remain reproducible.
  double rgb_noise_stddev = 0.0;
  // Standard deviation of zero-mean Gaussian noise added to valid depth pixels, metres
  // (0 = off).
  double depth_noise_stddev_m = 0.0;
  std::uint64_t noise_seed = 0;
};

class Renderer {
 public:
  Renderer() = default;

  // Renders `shapes` seen by `camera` with default RenderOptions. Shapes are drawn in order;
  // where two surfaces have the same depth the earlier shape wins. Back faces are culled, so
  // a camera inside a closed shape sees through it. Returns INVALID_ARGUMENT naming the field
  // for bad intrinsics (clasp::ValidateIntrinsics: size 0 or > 4096, focal <= 0,
  // non-finite), a camera pose that is non-finite or not a rotation, or malformed shapes
  // (negative or NaN sizes, non-finite or non-rigid X_BS, non-finite mesh vertices, mesh
  // index out of range, unknown kind). Deterministic bit for bit for a given build;
  // thread-safe (const; per-thread scratch buffers). Output images come from a recycling
  // allocator, so releasing a frame makes its memory available to the next render.
  absl::StatusOr<RenderedFrame> Render(const std::vector<Shape>& shapes,
                                       const CameraModel& camera) const;

  // As above with explicit options; additionally INVALID_ARGUMENT naming the options field
  // when an option is out of its documented range.
  absl::StatusOr<RenderedFrame> Render(const std::vector<Shape>& shapes, const CameraModel& camera,
                                       const RenderOptions& options) const;

  // As Render with options, but writes into `frame`, reusing its images' memory when their
  // size and type already match (cv::Mat::create semantics: other Mat headers sharing that
  // memory see the new image): a caller streaming frames can keep one frame and avoid any
  // allocation. On error `frame` is left unchanged.
  absl::Status RenderInto(const std::vector<Shape>& shapes, const CameraModel& camera,
                          const RenderOptions& options, RenderedFrame& frame) const;
};

}  // namespace clasp::render
