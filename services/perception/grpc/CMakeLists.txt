# gRPC adapter and main of perception.
clasp_library(clasp_perception_grpc SOURCES perception_service.cc
  LIBS clasp_perception clasp_grpc_common)
clasp_binary(clasp-perception SOURCES main.cc LIBS clasp_perception_grpc)
