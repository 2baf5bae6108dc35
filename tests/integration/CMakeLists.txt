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
  LIBS clasp_in_process_stack
  LABELS e2e TIMEOUT 60)

# Issue 18: stage responses carry results (the frame only on request) and their compute time.
clasp_test(stage_results_test
  SOURCES stage_results_test.cc
  LIBS clasp_in_process_stack
  TIMEOUT 60)

# Issue 16: `cmake --install` into a temporary prefix, moved, then the demo and the model
# lookup from there (needs every installed binary built: scripts/test builds them all).
add_test(NAME install_e2e_test
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${CMAKE_COMMAND} ${PROJECT_BINARY_DIR}
          ${PROJECT_SOURCE_DIR})
string(REPLACE ";" " " installed_list "${CLASP_INSTALLED_BINARIES}")
set_tests_properties(install_e2e_test PROPERTIES LABELS e2e TIMEOUT 180
  ENVIRONMENT "CLASP_INSTALLED_BINARIES=${installed_list};CLASP_PERCEPTION_MODEL_NAME=${CLASP_PERCEPTION_MODEL_NAME}")

# Issue 19: the README's examples run as written (a free port for the example's 50060).
add_test(NAME readme_examples_e2e_test
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/readme_examples_test.sh ${PROJECT_SOURCE_DIR}
          ${PROJECT_BINARY_DIR})
set_tests_properties(readme_examples_e2e_test PROPERTIES LABELS e2e TIMEOUT 240)

# Issue 16: the coordinator and the controller started before the stages they call.
clasp_test(late_dependency_e2e_test
  SOURCES late_dependency_e2e_test.cc
  LIBS clasp_test_subprocess clasp_proto clasp_probe_proto
  LABELS e2e TIMEOUT 120)
add_dependencies(late_dependency_e2e_test clasp-simulator clasp-controller clasp-perception
  clasp-reasoner clasp-judger clasp-coordinator)

# Issue 16: every service's /metrics (Prometheus text exposition) counts exactly the RPCs made.
clasp_test(metrics_e2e_test
  SOURCES metrics_e2e_test.cc
  LIBS clasp_test_subprocess clasp_proto clasp_probe_proto gRPC::grpc++ absl::strings
  LABELS e2e TIMEOUT 120)
add_dependencies(metrics_e2e_test clasp-simulator clasp-controller clasp-perception
  clasp-reasoner clasp-judger clasp-coordinator)

# Issue 16: TLS, mutual TLS and bearer tokens across the six processes (CA made at run time).
clasp_test(security_e2e_test
  SOURCES security_e2e_test.cc
  LIBS clasp_test_subprocess clasp_grpc_tls clasp_proto clasp_probe_proto
  LABELS e2e TIMEOUT 120)
if(TARGET security_e2e_test)
  target_compile_definitions(security_e2e_test PRIVATE CLASP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(security_e2e_test clasp-simulator clasp-controller clasp-perception
    clasp-reasoner clasp-judger clasp-coordinator)
endif()

# Issue 15: a coordinator task on the digital twin (the simulator session driven by
# clasp-dxl-emulator --sim), through clasp-controller --arm=dynamixel, with a servo fault
# mid-task and recovery over RebootServo/ReconnectArm (docs/REAL_ROBOT.md "The digital twin").
clasp_test(twin_task_e2e_test
  SOURCES twin_task_e2e_test.cc
  LIBS clasp_test_subprocess clasp_proto gRPC::grpc++ absl::strings
  LABELS e2e TIMEOUT 240)
add_dependencies(twin_task_e2e_test clasp-simulator clasp-controller clasp-dxl-emulator
  clasp-perception clasp-reasoner clasp-judger clasp-coordinator)
