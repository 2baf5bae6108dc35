# gRPC adapter and main of the judger.
clasp_library(clasp_judger_grpc SOURCES judger_service.cc LIBS clasp_judger clasp_grpc_common)
clasp_binary(clasp-judger SOURCES main.cc LIBS clasp_judger_grpc)
