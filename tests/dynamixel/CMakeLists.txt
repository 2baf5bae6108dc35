# Dynamixel backend tests: packet layer (pure), bus over an in-memory emulator, and end to end
# over a pseudo-terminal against the servo emulator (in-process and the built binary).
clasp_test(dxl_packet_test SOURCES dxl_packet_test.cc LIBS clasp_dynamixel TIMEOUT 60)
clasp_test(dxl_bus_test SOURCES dxl_bus_test.cc LIBS clasp_dxl_emulator_core TIMEOUT 60)
clasp_test(dynamixel_arm_test SOURCES dynamixel_arm_test.cc LIBS clasp_dxl_emulator_core TIMEOUT 120)
# Runs the built emulator binary as a process: e2e.
clasp_test(dxl_emulator_binary_test SOURCES dxl_emulator_binary_test.cc
  LIBS clasp_dynamixel LABELS e2e TIMEOUT 60)
add_dependencies(dxl_emulator_binary_test clasp-dxl-emulator)
# Issue 16: the bus's Prometheus counters (clasp_metrics) follow its BusStats.
clasp_test(dxl_bus_metrics_test SOURCES bus_metrics_test.cc LIBS clasp_dynamixel TIMEOUT 30)
