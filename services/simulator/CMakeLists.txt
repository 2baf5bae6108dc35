# simulator service: the pure library lives here; the renderer in render/, the gRPC adapter
# and main in grpc/.
add_subdirectory(render)

# The pure simulator library: ODE world, object catalogue, scenes, ground truth, scoring,
# sessions. World::Render uses clasp_render when that target exists.
clasp_library(clasp_simulator_core
  SOURCES object_catalog.cc servo_model.cc world.cc world_render.cc session_manager.cc
  LIBS clasp_robot clasp_common PkgConfig::ODE Eigen3::Eigen absl::status absl::statusor
       absl::strings absl::time absl::synchronization ${OpenCV_LIBS} Threads::Threads)
if(TARGET clasp_render)
  target_link_libraries(clasp_simulator_core PUBLIC clasp_render)
  target_compile_definitions(clasp_simulator_core PRIVATE CLASP_HAVE_RENDER=1)
else()
  target_compile_definitions(clasp_simulator_core PRIVATE CLASP_HAVE_RENDER=0)
endif()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
