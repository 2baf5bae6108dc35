# clasp-eval: the paper's tables from seeded simulator trials, scored by ground truth
# (docs/EVALUATION.md). The library is shared with tests/evaluation.
clasp_library(clasp_eval
  SOURCES eval_stages.cc eval_harness.cc eval_report.cc eval_experiments.cc
  LIBS clasp_in_process_stack clasp_coordinator_fakes clasp_reasoner_grpc
       nlohmann_json::nlohmann_json ${OpenCV_LIBS} absl::strings absl::str_format absl::time)

clasp_binary(clasp-eval SOURCES eval_main.cc
  LIBS clasp_eval clasp_data_files absl::flags absl::flags_parse absl::flags_usage)
target_compile_definitions(clasp-eval PRIVATE
  CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
