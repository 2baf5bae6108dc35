# gRPC adapter and main of perception.
clasp_library(clasp_perception_grpc SOURCES perception_service.cc
  LIBS clasp_perception clasp_grpc_common)
clasp_binary(clasp-perception SOURCES main.cc LIBS clasp_perception_grpc)
# The committed model (services/perception/model/), found from the build tree by default.
target_compile_definitions(clasp-perception PRIVATE
  CLASP_DEFAULT_PERCEPTION_MODEL="${PROJECT_SOURCE_DIR}/services/perception/model/classifier.yml.gz")
