#include "services/simulator/world_render.h"

namespace clasp::sim {

absl::StatusOr<render::RenderedFrame> RenderWorld(const World& world, const CameraModel& camera) {
  const render::Renderer renderer;
  return renderer.Render(world.RenderShapes(), camera);
}

}  // namespace clasp::sim
