# Command-line programs: the health probe, the all-in-one stack, the client CLI.
clasp_binary(clasp-health-probe SOURCES health_probe.cc
  LIBS clasp_probe_proto clasp_grpc_tls absl::flags absl::flags_parse absl::flags_usage
       absl::time)

# Every service on one server in one process (clasp-stack, the soak benchmark).
clasp_library(clasp_in_process_stack SOURCES in_process_stack.cc
  LIBS clasp_simulator_grpc clasp_controller_grpc clasp_perception_grpc clasp_reasoner_grpc
       clasp_judger_grpc clasp_coordinator_grpc)

clasp_binary(clasp-stack SOURCES stack_main.cc
  LIBS clasp_in_process_stack clasp_data_files)
target_compile_definitions(clasp-stack PRIVATE
  CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")

clasp_binary(clasp SOURCES clasp_cli.cc
  LIBS clasp_proto clasp_grpc_tls absl::flags absl::flags_parse absl::flags_usage absl::strings absl::time
       absl::str_format_internal)

# The data engine: clasp-data (tools/data/, docs/DATA.md).
add_subdirectory(data)

# Trains the classifier from a clasp-data dataset or the same samples rendered in memory
# through the engine (docs/DATA.md "Training the classifier").
clasp_binary(clasp-train-perception SOURCES train_perception_sim.cc
  LIBS clasp_data_training clasp_perception absl::flags absl::flags_parse absl::flags_usage)

# clasp-calibrate: a real camera's intrinsics and camera-to-base transform (docs/REAL_ROBOT.md).
add_subdirectory(calibrate)

# clasp-eval: the paper's experiments scored by ground truth (docs/EVALUATION.md).
add_subdirectory(eval)
