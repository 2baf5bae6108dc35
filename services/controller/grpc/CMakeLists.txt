# gRPC adapter and main of the controller.
add_library(clasp_controller_grpc INTERFACE)
target_link_libraries(clasp_controller_grpc INTERFACE clasp_grpc_common)
clasp_binary(clasp-controller SOURCES main.cc LIBS clasp_controller_grpc)
