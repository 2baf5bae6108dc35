# gRPC adapter and main of the simulator.
clasp_library(clasp_simulator_grpc SOURCES simulator_service.cc
  LIBS clasp_simulator_core clasp_grpc_common)
clasp_binary(clasp-simulator SOURCES main.cc LIBS clasp_simulator_grpc)
