# TLS credentials from the --tls_* flags and bearer-token checks (docs/SECURITY.md); small, so
# that the CLI and the health probe can link it without the rest of the gRPC edge.
clasp_library(clasp_grpc_tls SOURCES tls.cc token_auth.cc
  LIBS clasp_auth gRPC::grpc++ absl::flags absl::status absl::statusor absl::strings)

# The gRPC edge shared by every service: proto conversions, status mapping, server bootstrap.
clasp_library(clasp_grpc_common
  SOURCES status_conversion.cc proto_conversions.cc cell_conversions.cc server.cc
          allocator.cc metrics_interceptor.cc
  LIBS clasp_cell clasp_common clasp_grpc_tls clasp_metrics clasp_proto gRPC::grpc++ gRPC::grpc++_reflection spdlog::spdlog
       absl::flags absl::flags_parse absl::flags_usage absl::strings absl::time ${OpenCV_LIBS})
