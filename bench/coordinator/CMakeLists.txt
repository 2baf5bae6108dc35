# Table IV of the paper: STREAMING vs ASYNC sort-the-table latency on modelled fake stages.
clasp_bench(coordinator_latency_bench
  SOURCES latency_bench.cc
  LIBS clasp_coordinator_core clasp_coordinator_fakes)

# Table IV against the real services (a running coordinator); see table4_stack.sh.
clasp_bench(coordinator_stack_latency
  SOURCES stack_latency.cc
  LIBS clasp_proto)
