# gRPC adapter and main of the judger.
add_library(clasp_judger_grpc INTERFACE)
target_link_libraries(clasp_judger_grpc INTERFACE clasp_grpc_common)
clasp_binary(clasp-judger SOURCES main.cc LIBS clasp_judger_grpc)
