# Integration tests: service binaries as real processes on free localhost ports, or every
# stage service in one process (stage_bad_input_test); all labelled e2e.
add_library(clasp_test_subprocess STATIC subprocess.cc stack_processes.cc)
target_include_directories(clasp_test_subprocess PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(clasp_test_subprocess PUBLIC absl::time clasp_proto clasp_probe_proto)
clasp_warnings(clasp_test_subprocess)

clasp_test(service_binaries_test
  SOURCES service_binaries_test.cc
  LIBS clasp_test_subprocess clasp_proto clasp_probe_proto
  LABELS e2e)
target_compile_options(service_binaries_test PRIVATE -Wno-error)
add_dependencies(service_binaries_test clasp-simulator clasp-controller clasp-perception
  clasp-reasoner clasp-judger clasp-coordinator clasp-stack clasp-health-probe)

clasp_test(closed_loop_e2e_test
  SOURCES closed_loop_e2e_test.cc
  LIBS clasp_test_subprocess clasp_proto clasp_probe_proto
  LABELS e2e TIMEOUT 600)
add_dependencies(closed_loop_e2e_test clasp-simulator clasp-controller clasp-perception
  clasp-reasoner clasp-judger clasp-coordinator)

clasp_test(coordinator_resilience_e2e_test
  SOURCES coordinator_resilience_e2e_test.cc
  LIBS clasp_test_subprocess clasp_proto clasp_probe_proto clasp_robot
  LABELS e2e TIMEOUT 600)
add_dependencies(coordinator_resilience_e2e_test clasp-simulator clasp-controller
  clasp-perception clasp-reasoner clasp-judger clasp-coordinator)

# Issue 19: malformed requests at every stage service's edge (in-process, localhost gRPC).
clasp_test(stage_bad_input_test
  SOURCES stage_bad_input_test.cc
  LIBS clasp_simulator_grpc clasp_controller_grpc clasp_perception_grpc clasp_reasoner_grpc
       clasp_judger_grpc
  LABELS e2e TIMEOUT 60)
