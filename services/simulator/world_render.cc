// World::Render lives apart so that the core builds before the renderer exists.
#include "services/simulator/world.h"

#if CLASP_HAVE_RENDER
#include "services/simulator/render/renderer.h"
#endif

namespace clasp::sim {

absl::StatusOr<render::RenderedFrame> World::Render(const CameraModel& camera) const {
#if CLASP_HAVE_RENDER
  const render::Renderer renderer;
  return renderer.Render(RenderShapes(), camera);
#else
  (void)camera;
  return absl::UnimplementedError("render: clasp_render is not built");
#endif
}

}  // namespace clasp::sim
