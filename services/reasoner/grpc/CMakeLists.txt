# gRPC adapter and main of the reasoner.
add_library(clasp_reasoner_grpc INTERFACE)
target_link_libraries(clasp_reasoner_grpc INTERFACE clasp_grpc_common)
clasp_binary(clasp-reasoner SOURCES main.cc LIBS clasp_reasoner_grpc)
