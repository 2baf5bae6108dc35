# Per-frame latency of the perception pathways at 128x128 and 512x512 on one core, on synthetic
# scenes and on simulator renders (committed classifier).
clasp_bench(perception_bench SOURCES perception_bench.cc LIBS clasp_perception clasp_perception_grpc clasp_simulator_view)
if(TARGET perception_bench)
  target_compile_definitions(perception_bench PRIVATE
    CLASP_PERCEPTION_MODEL="${PROJECT_SOURCE_DIR}/services/perception/model/classifier.yml.gz")
endif()
