// clasp-perception: dual-pathway perception from RGB-D (or RGB only) and calibration.

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/common/data_files.h"
#include "services/common/grpc/server.h"
#include "services/perception/grpc/perception_service.h"
#include "spdlog/spdlog.h"

ABSL_FLAG(int, port, 50053, "Port to listen on (0 = any free port)");
ABSL_FLAG(std::string, backend, "geometric",
          "Default backend: geometric (RGB-D + calibration only) or oracle (simulator ground "
          "truth, for ablations)");
ABSL_FLAG(std::string, model, "",
          "Object classifier model file (trained by clasp-train-perception); empty = the "
          "installed one (" CLASP_PERCEPTION_MODEL_NAME
          " in $CLASP_DATA_DIR, else in "
          "<binary>/../share/clasp); none = no model (every object is then 'unknown')");
ABSL_FLAG(int, max_image_side_px, 2048, "Larger images are rejected with INVALID_ARGUMENT");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-perception",
                    "clasp-perception: dual-pathway perception from RGB-D\n"
                    "Usage: clasp-perception [--port=50053] [--backend=geometric|oracle] "
                    "[--model=FILE]");
  using clasp::perception::PerceptionBackend;
  const std::string backend_name = absl::GetFlag(FLAGS_backend);
  if (backend_name != "geometric" && backend_name != "oracle") {
    std::fprintf(stderr, "error: --backend must be geometric or oracle, got '%s'\n",
                 backend_name.c_str());
    return 1;
  }
  clasp::perception::Perceiver perceiver;
  absl::StatusOr<std::string> model = clasp::ResolveDataFileFlag(
      absl::GetFlag(FLAGS_model), "--model", CLASP_PERCEPTION_MODEL_NAME);
  if (!model.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(model.status().message()).c_str());
    return 1;
  }
  if (!model->empty()) {
    auto loaded = clasp::perception::Perceiver::FromModelFile(*model);
    if (!loaded.ok()) {
      std::fprintf(stderr, "error: --model: %s\n", std::string(loaded.status().message()).c_str());
      return 1;
    }
    perceiver = std::move(loaded).value();
    spdlog::info("classifier model {}", *model);
  }
  clasp::perception::PerceiveOptions options;
  options.max_image_side_px = absl::GetFlag(FLAGS_max_image_side_px);
  clasp::perception::PerceptionServiceImpl service(
      std::move(perceiver),
      backend_name == "oracle" ? PerceptionBackend::kOracle : PerceptionBackend::kGeometric,
      options);
  return clasp::RunServer(absl::GetFlag(FLAGS_port), &service, "clasp.v1.PerceptionService",
                          "clasp-perception");
}
