# simulator service: the pure library lives here; the renderer in render/, the gRPC adapter
# and main in grpc/.
add_subdirectory(render)

# The pure simulator library: ODE world, object catalogue, scenes, ground truth, scoring,
# sessions. Its code uses only the renderer's Shape types; clasp_render is linked so that
# users rendering RenderShapes() (the gRPC adapter) get it too.
clasp_library(clasp_simulator_core
  SOURCES object_catalog.cc sensing.cc servo_model.cc world.cc scene_layout.cc placement_scoring.cc
          session_manager.cc
  LIBS clasp_robot clasp_cell clasp_common clasp_render PkgConfig::ODE Eigen3::Eigen spdlog::spdlog absl::status
       absl::statusor absl::strings absl::time absl::synchronization ${OpenCV_LIBS}
       Threads::Threads)

# Camera rendering of a world (RenderWorld) on top of clasp_render.
clasp_library(clasp_simulator_view
  SOURCES world_render.cc
  LIBS clasp_simulator_core clasp_render)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
