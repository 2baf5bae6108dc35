# Dynamixel backend tests: packet layer (pure), bus over an in-memory emulator, and end to end
# over a pseudo-terminal against the servo emulator (in-process and the built binary).
clasp_test(dxl_packet_test SOURCES dxl_packet_test.cc LIBS clasp_dynamixel TIMEOUT 60)
clasp_test(dxl_bus_test SOURCES dxl_bus_test.cc LIBS clasp_dxl_emulator_core TIMEOUT 60)
clasp_test(dynamixel_arm_test SOURCES dynamixel_arm_test.cc LIBS clasp_dxl_emulator_core TIMEOUT 120)
# Issue 15: emulator strictness (pure), and the driver against real-servo behaviour over a pty
# (EEPROM config + shadow calibration, rejected goals, faults and recovery, current sensing,
# release policies, adapter latency).
clasp_test(dxl_emulator_strict_test SOURCES dxl_emulator_strict_test.cc LIBS clasp_dxl_emulator_core
  TIMEOUT 30)
clasp_test(dynamixel_recovery_test SOURCES dynamixel_recovery_test.cc LIBS clasp_dxl_emulator_core
  TIMEOUT 120)
# Runs the built emulator binary as a process: e2e.
clasp_test(dxl_emulator_binary_test SOURCES dxl_emulator_binary_test.cc
  LIBS clasp_dynamixel LABELS e2e TIMEOUT 60)
add_dependencies(dxl_emulator_binary_test clasp-dxl-emulator)
# Issue 16: the bus's Prometheus counters (clasp_metrics) follow its BusStats.
clasp_test(dxl_bus_metrics_test SOURCES bus_metrics_test.cc LIBS clasp_dynamixel TIMEOUT 30)
# Issue 15: the real driver behind clasp.v1.ControllerService — a hardware error mid-motion,
# GetArmFaults, RebootServo and ReconnectArm over gRPC without restarting the process.
clasp_test(dynamixel_controller_service_test SOURCES dynamixel_controller_service_test.cc
  LIBS clasp_controller_grpc clasp_dxl_emulator_core TIMEOUT 120)
# Issue 15's digital twin: the emulator coupled to a simulator session (DxlTwin over SimArm),
# the real driver behind ControllerService: the simulated arm follows a MoveTo; a pick-and-place
# succeeds by ground truth; a hardware error / a silent bus mid-task stop the arm with a clear
# status, and RebootServo / ReconnectArm recover it in the same process (e2e, ~30 s real time).
clasp_test(dxl_twin_test SOURCES dxl_twin_test.cc
  LIBS clasp_dxl_twin clasp_controller_grpc clasp_simulator_grpc LABELS e2e TIMEOUT 180)
add_dependencies(dxl_twin_test clasp-dxl-emulator)
