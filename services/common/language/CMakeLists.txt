# The language front end: instruction → task kind, target spec, destination zone. Read by the
# coordinator and perception alike. Pure string processing: no gRPC, no OpenCV calls.
clasp_library(clasp_language
  SOURCES instruction.cc
  LIBS clasp_common absl::status absl::statusor absl::strings)
