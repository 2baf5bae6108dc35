# judger service: the pure library lives here; the gRPC adapter and main in grpc/.

clasp_library(clasp_judger
  SOURCES judger.cc vlm_judger.cc
  LIBS clasp_cell clasp_common clasp_vlm nlohmann_json::nlohmann_json absl::status absl::statusor
       absl::strings absl::str_format Eigen3::Eigen ${OpenCV_LIBS})

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
