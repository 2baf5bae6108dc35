# The data engine (tools/data/, docs/DATA.md).
clasp_test(data_coco_rle_test SOURCES coco_rle_test.cc LIBS clasp_data_engine TIMEOUT 60)
clasp_test(data_config_test SOURCES data_config_test.cc LIBS clasp_data_engine TIMEOUT 60)
# A small run in the simulator: COCO + schema validation, disjoint shards, kill and resume
# (runs clasp-data), positive labels replayed (eval: ~20 s).
clasp_test(data_engine_test SOURCES data_engine_test.cc
  LIBS clasp_data_engine LABELS eval TIMEOUT 180)
add_dependencies(data_engine_test clasp-data)
target_compile_definitions(data_engine_test PRIVATE CLASP_BIN_DIR_DEFAULT="${PROJECT_BINARY_DIR}/bin")
# One training path: clasp-train-perception trains from a tiny clasp-data dataset and its model
# classifies the dataset's held-out frames; the in-memory path renders the same frames (eval).
clasp_test(data_train_from_dataset_test SOURCES train_from_dataset_test.cc
  LIBS clasp_data_training clasp_perception LABELS eval TIMEOUT 120)
add_dependencies(data_train_from_dataset_test clasp-train-perception)
target_compile_definitions(data_train_from_dataset_test PRIVATE
  CLASP_BIN_DIR_DEFAULT="${PROJECT_BINARY_DIR}/bin")
