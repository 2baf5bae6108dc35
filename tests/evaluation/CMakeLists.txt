# clasp-eval (tools/eval/): the harness's ground-truth scoring against planted faults, and the
# `--quick` run of the binary.
clasp_test(eval_harness_test SOURCES eval_harness_test.cc
  LIBS clasp_eval clasp_data_files LABELS eval TIMEOUT 120)
target_compile_definitions(eval_harness_test PRIVATE
  CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
clasp_test(eval_quick_test SOURCES eval_quick_test.cc
  LIBS absl::strings LABELS eval TIMEOUT 180)
if(TARGET eval_quick_test)
  add_dependencies(eval_quick_test clasp-eval)
endif()
