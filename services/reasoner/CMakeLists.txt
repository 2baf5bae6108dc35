# reasoner service: the pure library lives here; the gRPC adapter and main in grpc/.

clasp_library(clasp_reasoner
  SOURCES
    reasoner_config.cc
    decision_json.cc
    target_view.cc
    constraint_predicates.cc
    feedback_memory.cc
    analytic_planner.cc
    reasoner.cc
  LIBS clasp_cell clasp_common clasp_vlm absl::status absl::statusor absl::strings absl::str_format
       absl::time Eigen3::Eigen ${OpenCV_LIBS} nlohmann_json::nlohmann_json Threads::Threads)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
