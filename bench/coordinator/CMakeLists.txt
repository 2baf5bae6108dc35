# Table IV of the paper: STREAMING vs ASYNC sort-the-table latency on modelled fake stages.
clasp_bench(coordinator_latency_bench
  SOURCES latency_bench.cc
  LIBS clasp_coordinator_core clasp_coordinator_fakes)

# Table IV against the real services (a running coordinator); see table4_stack.sh.
clasp_bench(coordinator_stack_latency
  SOURCES stack_latency.cc
  LIBS clasp_proto)

# Soak: the whole stack in one process under continuous tasks (RSS, threads, files, outcomes).
clasp_bench(coordinator_soak
  SOURCES soak.cc
  LIBS clasp_in_process_stack clasp_data_files)
if(TARGET coordinator_soak)
  target_compile_definitions(coordinator_soak PRIVATE
    CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
endif()

# Issue 11: sort-the-table on seeded scenes by the simulator's ground truth (in-process stack).
clasp_bench(coordinator_sort_table_bench
  SOURCES sort_table_bench.cc
  LIBS clasp_sort_evaluation)
