clasp_test(common_test
  SOURCES camera_test.cc status_conversion_test.cc proto_conversions_test.cc
  LIBS clasp_grpc_common)
clasp_test(common_language_test SOURCES language_test.cc LIBS clasp_language TIMEOUT 60)
