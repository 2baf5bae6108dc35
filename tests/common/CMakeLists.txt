clasp_test(common_test
  SOURCES camera_test.cc status_conversion_test.cc proto_conversions_test.cc
  LIBS clasp_grpc_common)
clasp_test(common_language_test SOURCES language_test.cc LIBS clasp_language TIMEOUT 60)
clasp_test(common_data_files_test SOURCES data_files_test.cc LIBS clasp_data_files TIMEOUT 30)
# Bearer tokens (pure) and TLS + tokens on a real server (CA made at run time).
clasp_test(bearer_tokens_test SOURCES bearer_tokens_test.cc LIBS clasp_auth)
clasp_test(grpc_security_test SOURCES grpc_security_test.cc LIBS clasp_grpc_common clasp_probe_proto
  TIMEOUT 60)
if(TARGET grpc_security_test)
  target_compile_definitions(grpc_security_test PRIVATE CLASP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# Issue 16: clasp_metrics, its exposer and the gRPC metrics interceptor, in one process.
clasp_test(metrics_test SOURCES metrics_test.cc LIBS clasp_grpc_common clasp_judger_grpc
  TIMEOUT 30)
