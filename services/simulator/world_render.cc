#include "services/simulator/world_render.h"

#include "services/common/status_macros.h"

namespace clasp::sim {

absl::StatusOr<render::RenderedFrame> RenderWorld(const World& world, const CameraModel& camera) {
  const render::Renderer renderer;
  return renderer.Render(world.RenderShapes(), camera);
}

absl::StatusOr<SensedFrame> RenderSensed(World& world, const CameraModel& camera) {
  SensedFrame out;
  ASSIGN_OR_RETURN(out.frame, RenderWorld(world, camera));
  RETURN_IF_ERROR(world.ApplySensing(camera, out.frame));
  out.reported_camera = world.ReportedCamera(camera);
  return out;
}

}  // namespace clasp::sim
