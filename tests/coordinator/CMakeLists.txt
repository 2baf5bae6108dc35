# In-process fake stages shared by the coordinator tests and benchmark.
clasp_library(clasp_coordinator_fakes
  SOURCES fake_stages.cc
  LIBS clasp_coordinator_core)

clasp_test(coordinator_closed_loop_test
  SOURCES closed_loop_test.cc
  LIBS clasp_coordinator_core clasp_coordinator_fakes
  TIMEOUT 120)

clasp_test(coordinator_task_manager_test
  SOURCES task_manager_test.cc
  LIBS clasp_coordinator_core clasp_coordinator_fakes
  TIMEOUT 120)

clasp_test(coordinator_resilience_test
  SOURCES resilience_test.cc
  LIBS clasp_coordinator_core
  TIMEOUT 60)

clasp_test(coordinator_artifacts_test
  SOURCES artifacts_test.cc
  LIBS clasp_coordinator_grpc
  TIMEOUT 60)

clasp_test(coordinator_grpc_stages_test
  SOURCES grpc_stages_test.cc
  LIBS clasp_coordinator_grpc clasp_simulator_grpc
  TIMEOUT 60)

clasp_test(coordinator_event_state_test
  SOURCES event_state_test.cc
  LIBS clasp_coordinator_grpc clasp_coordinator_fakes
  TIMEOUT 60)

clasp_test(coordinator_bad_input_test
  SOURCES bad_input_test.cc
  LIBS clasp_coordinator_grpc clasp_coordinator_fakes
  TIMEOUT 60)

clasp_test(coordinator_retention_test
  SOURCES retention_test.cc
  LIBS clasp_coordinator_grpc clasp_coordinator_fakes
  TIMEOUT 60)

clasp_test(coordinator_loop_memory_test
  SOURCES loop_memory_test.cc
  LIBS clasp_coordinator_core clasp_coordinator_fakes
  TIMEOUT 60)

# Issue 11: sort-the-table and clutter tasks on the in-process stack, scored by ground truth.
clasp_library(clasp_sort_evaluation
  SOURCES sort_evaluation.cc
  LIBS clasp_in_process_stack clasp_data_files)
if(TARGET clasp_sort_evaluation)
  target_compile_definitions(clasp_sort_evaluation PRIVATE
    CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
endif()

clasp_test(coordinator_table_model_test
  SOURCES table_model_test.cc
  LIBS clasp_coordinator_core
  TIMEOUT 60)

# Real robots from a robots file (robot_config.h): parsing, the camera stage, RGB-only frames
# through perception.
if(TARGET clasp_coordinator_robots)
  clasp_test(coordinator_robot_config_test
    SOURCES robot_config_test.cc
    LIBS clasp_coordinator_robots clasp_perception
    TIMEOUT 60)
  # Issue 15: the digital twin's robots-file entry (camera source sim:SESSION).
  clasp_test(coordinator_twin_robot_config_test
    SOURCES twin_robot_config_test.cc
    LIBS clasp_coordinator_robots
    TIMEOUT 60)
endif()
if(TARGET clasp_coordinator_robots AND TARGET clasp-coordinator)
  # clasp-coordinator --robots_file with bad files (the process exits before serving).
  clasp_test(coordinator_robots_file_cli_test
    SOURCES robots_file_cli_test.cc
    LABELS e2e
    TIMEOUT 60)
  add_dependencies(coordinator_robots_file_cli_test clasp-coordinator)
endif()

clasp_test(coordinator_sort_table_eval_test
  SOURCES sort_table_eval_test.cc
  LIBS clasp_sort_evaluation
  LABELS eval TIMEOUT 300)

clasp_test(coordinator_clutter_eval_test
  SOURCES clutter_eval_test.cc
  LIBS clasp_sort_evaluation
  LABELS eval TIMEOUT 300)
