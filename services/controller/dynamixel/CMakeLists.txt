# Dynamixel Protocol 2.0 backend of the controller (the real WidowX 250S) and its emulator.
clasp_library(clasp_dynamixel
  SOURCES dxl_packet.cc serial_port.cc dxl_bus.cc wx250s_servo_map.cc dynamixel_arm.cc
  LIBS clasp_metrics Eigen3::Eigen absl::status absl::statusor absl::strings absl::str_format
       absl::time spdlog::spdlog)

clasp_library(clasp_dxl_emulator_core
  SOURCES dxl_emulator.cc
  LIBS clasp_dynamixel Threads::Threads absl::status absl::statusor absl::strings absl::time)

clasp_binary(clasp-dxl-emulator
  SOURCES dxl_emulator_main.cc
  LIBS clasp_dxl_twin clasp_controller_grpc absl::flags absl::flags_parse absl::flags_usage)

# The digital twin: the emulator coupled to another arm backend (SimArm) for CI.
clasp_library(clasp_dxl_twin
  SOURCES dxl_twin.cc
  LIBS clasp_dxl_emulator_core absl::status absl::time)
