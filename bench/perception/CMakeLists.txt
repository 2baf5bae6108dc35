# Per-frame latency of the perception pathways at 128x128 and 512x512 on one core.
clasp_bench(perception_bench SOURCES perception_bench.cc LIBS clasp_perception)
