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
