# coordinator service: the pure library lives here; the gRPC adapter and main in grpc/.

# Pure core: Algorithm 1 over abstract stages, policies, task manager, SQLite durability,
# episode artifacts (kept frames, annotated images, summaries).
clasp_library(clasp_coordinator_core
  SOURCES cancel.cc worker_pool.cc stages.cc task_event.cc placement.cc table_model.cc closed_loop.cc
          task_store.cc task_manager.cc artifacts.cc artifact_annotation.cc episode_summary.cc
          modelled_latency.cc coordinator_metrics.cc resume.cc
  LIBS clasp_common clasp_cell clasp_robot clasp_language clasp_metrics absl::status absl::statusor absl::strings absl::str_format
       absl::time nlohmann_json::nlohmann_json SQLite::SQLite3 Threads::Threads ${OpenCV_LIBS})

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()

# Real robots from a robots file (robot_config.h, docs/REAL_ROBOT.md): camera sources and the
# gRPC stages of a robot with its own controller; clasp-coordinator's --robots_file.
if(TARGET clasp_coordinator_grpc)
  clasp_library(clasp_coordinator_robots SOURCES robot_config.cc
    LIBS clasp_coordinator_grpc clasp_camera_source clasp_grpc_common nlohmann_json::nlohmann_json)
  if(TARGET clasp-coordinator)
    target_link_libraries(clasp-coordinator PRIVATE clasp_coordinator_robots)
  endif()
endif()
