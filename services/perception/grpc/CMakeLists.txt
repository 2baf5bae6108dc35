# gRPC adapter and main of the perception.
add_library(clasp_perception_grpc INTERFACE)
target_link_libraries(clasp_perception_grpc INTERFACE clasp_grpc_common)
clasp_binary(clasp-perception SOURCES main.cc LIBS clasp_perception_grpc)
