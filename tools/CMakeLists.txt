# Command-line programs: the health probe, the all-in-one stack, the client CLI.
clasp_binary(clasp-health-probe SOURCES health_probe.cc
  LIBS clasp_probe_proto absl::flags absl::flags_parse absl::flags_usage absl::time)

clasp_binary(clasp-stack SOURCES stack_main.cc
  LIBS clasp_simulator_grpc clasp_controller_grpc clasp_perception_grpc clasp_reasoner_grpc
       clasp_judger_grpc clasp_coordinator_grpc)
target_compile_definitions(clasp-stack PRIVATE
  CLASP_DEFAULT_PERCEPTION_MODEL="${PROJECT_SOURCE_DIR}/services/perception/model/classifier.yml.gz")

clasp_binary(clasp SOURCES clasp_cli.cc
  LIBS clasp_proto absl::flags absl::flags_parse absl::flags_usage absl::strings absl::time
       absl::str_format_internal)

clasp_binary(clasp-train-perception SOURCES train_perception_sim.cc
  LIBS clasp_perception clasp_simulator_view absl::flags absl::flags_parse absl::flags_usage)
