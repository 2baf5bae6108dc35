# gRPC adapter and main of perception.
clasp_library(clasp_perception_grpc SOURCES perception_service.cc
  LIBS clasp_perception clasp_grpc_common)
clasp_binary(clasp-perception SOURCES main.cc LIBS clasp_perception_grpc clasp_data_files)
# The committed model, looked up at run time in the data directory (root CMakeLists.txt).
target_compile_definitions(clasp-perception PRIVATE
  CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
