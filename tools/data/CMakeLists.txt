# The data engine (docs/DATA.md): physics-labelled grasps on the in-process simulator and
# controller (GraspLab), the dataset format (COCO, grasp labels, reasoning templates), the
# shard / merge / validate engine and the clasp-data command.
clasp_library(clasp_data_grasp_lab SOURCES grasp_lab.cc
  LIBS clasp_controller_grpc clasp_simulator_grpc clasp_perception clasp_common)
clasp_library(clasp_data_engine SOURCES coco_rle.cc data_engine.cc
  LIBS clasp_data_grasp_lab clasp_reasoner clasp_judger clasp_perception clasp_data_files)
# The classifier of the geometric prior, found like the services find it (data_files.h).
target_compile_definitions(clasp_data_engine PRIVATE
  CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
clasp_binary(clasp-data SOURCES main.cc
  LIBS clasp_data_engine absl::flags absl::flags_parse absl::flags_usage)
# Frames for clasp-train-perception: a dataset's samples, or the same samples rendered in
# memory through the engine (docs/DATA.md "Training the classifier").
clasp_library(clasp_data_training SOURCES training_frames.cc LIBS clasp_data_engine)
