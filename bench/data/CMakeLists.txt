# The data engine's throughput: samples (images + COCO + grasp labels + templates) per second
# and per core.
clasp_bench(data_engine_bench SOURCES data_engine_bench.cc LIBS clasp_data_engine)
