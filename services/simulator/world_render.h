#pragma once
// Camera rendering of a simulated world (RGB with the arm visible and occluding, metric
// depth, instance ids; see world.h for the instance-id scheme). Separate target
// clasp_simulator_view so that the physics core does not depend on the renderer.

#include "absl/status/statusor.h"
#include "services/common/camera.h"
#include "services/simulator/render/renderer.h"
#include "services/simulator/world.h"

namespace clasp::sim {

// Renders `world` as seen by `camera` (any size up to 4096 px a side). INVALID_ARGUMENT
// naming the field for bad intrinsics or a non-finite camera pose (see render::Renderer).
// The ideal image: no sensing conditions (see RenderSensed).
absl::StatusOr<render::RenderedFrame> RenderWorld(const World& world, const CameraModel& camera);

// A frame as the episode's sensor delivers it: rendered by the true `camera`, then the
// episode's camera conditions applied (World::ApplySensing), with the camera pose that
// calibration reports (World::ReportedCamera) — what perception is handed. The instance image
// stays exact (ground truth). Under the ideal profile: RenderWorld's frame and `camera`.
struct SensedFrame {
  render::RenderedFrame frame;
  CameraModel reported_camera;
};
absl::StatusOr<SensedFrame> RenderSensed(World& world, const CameraModel& camera);

}  // namespace clasp::sim
