# Bearer tokens without gRPC: the token file, the header value, constant-time comparison.
clasp_library(clasp_auth SOURCES bearer_tokens.cc LIBS absl::status absl::statusor absl::strings)
