# gRPC adapter and main of the simulator.
add_library(clasp_simulator_grpc INTERFACE)
target_link_libraries(clasp_simulator_grpc INTERFACE clasp_grpc_common)
clasp_binary(clasp-simulator SOURCES main.cc LIBS clasp_simulator_grpc)
