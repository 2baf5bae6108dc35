# Simulator tests. The grasp test runs 150 scripted picks (~30 s of CPU on one core); it and
# the robustness tests (thousands of random scenes and commands) guard published figures: eval.
clasp_test(simulator_grasp_test SOURCES grasp_test.cc LIBS clasp_simulator_core LABELS eval
  TIMEOUT 120)
clasp_test(simulator_world_test SOURCES world_test.cc LIBS clasp_simulator_core TIMEOUT 120)
clasp_test(simulator_session_test SOURCES session_test.cc LIBS clasp_simulator_core TIMEOUT 60)
clasp_test(simulator_render_test SOURCES render_test.cc LIBS clasp_simulator_view TIMEOUT 60)
clasp_test(simulator_service_test SOURCES simulator_service_test.cc LIBS clasp_simulator_grpc
  TIMEOUT 120)
clasp_test(simulator_robustness_test SOURCES robustness_test.cc LIBS clasp_simulator_core
  LABELS eval TIMEOUT 300)
clasp_test(simulator_service_fuzz_test SOURCES service_fuzz_test.cc LIBS clasp_simulator_grpc
  LABELS eval TIMEOUT 300)
