clasp_test(render_tessellation_test SOURCES tessellation_test.cc LIBS clasp_render TIMEOUT 60)
clasp_test(render_renderer_test SOURCES renderer_test.cc LIBS clasp_render Threads::Threads
  TIMEOUT 60)
# Sensing conditions of the simulated camera and world (services/simulator/sensing.h).
clasp_test(render_sensing_test SOURCES sensing_test.cc LIBS clasp_simulator_view TIMEOUT 60)
clasp_test(render_sensing_service_test SOURCES sensing_service_test.cc LIBS clasp_simulator_grpc
  TIMEOUT 60)
# Scripted picks under the realistic profile's friction and mass spread (prints the figures).
clasp_test(render_sensing_grasp_test SOURCES sensing_grasp_test.cc LIBS clasp_simulator_core
  LABELS eval TIMEOUT 120)
