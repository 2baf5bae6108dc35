# gRPC adapter and main of the reasoner.
clasp_library(clasp_reasoner_grpc SOURCES reasoner_service.cc LIBS clasp_reasoner clasp_grpc_common)
clasp_binary(clasp-reasoner SOURCES main.cc LIBS clasp_reasoner_grpc)
