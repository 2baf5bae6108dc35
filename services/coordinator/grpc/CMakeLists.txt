# gRPC adapter and main of the coordinator.
add_library(clasp_coordinator_grpc INTERFACE)
target_link_libraries(clasp_coordinator_grpc INTERFACE clasp_grpc_common)
clasp_binary(clasp-coordinator SOURCES main.cc LIBS clasp_coordinator_grpc)
