# gRPC adapter, the simulated arm backend (SimArm) and main of the controller.
clasp_library(clasp_controller_grpc SOURCES controller_service.cc sim_arm.cc
  LIBS clasp_controller_core clasp_dynamixel clasp_grpc_common)
clasp_binary(clasp-controller SOURCES main.cc LIBS clasp_controller_grpc)
