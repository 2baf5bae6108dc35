# The gRPC edge shared by every service: proto conversions, status mapping, server bootstrap.
clasp_library(clasp_grpc_common
  SOURCES status_conversion.cc proto_conversions.cc cell_conversions.cc server.cc
  LIBS clasp_cell clasp_common clasp_proto gRPC::grpc++ gRPC::grpc++_reflection spdlog::spdlog
       absl::flags absl::flags_parse absl::flags_usage absl::strings absl::time ${OpenCV_LIBS})
