# Headless deterministic CPU rasteriser for the simulator camera (RGB, depth, instance ids).
clasp_library(clasp_render
  SOURCES renderer.cc tessellation.cc pooled_mat_allocator.cc sensor_model.cc
  LIBS clasp_common Eigen3::Eigen ${OpenCV_LIBS} absl::status absl::statusor absl::strings)
# Bit-reproducible output must not depend on whether the target CPU has FMA.
target_compile_options(clasp_render PRIVATE -ffp-contract=off)
