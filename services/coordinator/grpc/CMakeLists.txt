# gRPC adapter, stage clients and main of the coordinator.
clasp_library(clasp_coordinator_grpc SOURCES coordinator_service.cc grpc_stages.cc
  LIBS clasp_coordinator_core clasp_grpc_common absl::cleanup absl::synchronization)
clasp_binary(clasp-coordinator SOURCES main.cc LIBS clasp_coordinator_grpc)
