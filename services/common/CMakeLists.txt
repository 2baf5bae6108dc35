# Pure common library: status macros, camera model, scene types. No gRPC here.
clasp_library(clasp_common
  SOURCES camera.cc scene.cc grasp.cc
  LIBS absl::status absl::statusor absl::strings Eigen3::Eigen ${OpenCV_LIBS})
# Run-time data lookup ($CLASP_DATA_DIR, else <binary>/../share/clasp): docs/DEPLOY.md.
clasp_library(clasp_data_files SOURCES data_files.cc LIBS absl::status absl::statusor absl::strings)

add_subdirectory(auth)
add_subdirectory(metrics)
add_subdirectory(robot)
add_subdirectory(vlm)
add_subdirectory(language)
add_subdirectory(cell)
add_subdirectory(grpc)
