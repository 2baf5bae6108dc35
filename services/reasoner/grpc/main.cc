// clasp-reasoner: structured grasp reasoning with the analytic backend (default) and,
// when --vlm_base_url is set, a VLM behind an OpenAI-compatible chat-completions endpoint.

#include <cstdio>

#include "absl/flags/flag.h"
#include "services/common/grpc/server.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "spdlog/spdlog.h"

ABSL_FLAG(int, port, 50054, "Port to listen on (0 = any free port)");
ABSL_FLAG(std::string, backend, "analytic", "Default backend: analytic or vlm");
ABSL_FLAG(std::string, vlm_base_url, "",
          "OpenAI-compatible endpoint, e.g. http://127.0.0.1:8000/v1 (empty = no VLM backend)");
ABSL_FLAG(std::string, vlm_model, "qwen2-vl-7b-instruct", "Model name sent to the endpoint");
ABSL_FLAG(std::string, vlm_api_key_env, "CLASP_VLM_API_KEY",
          "Environment variable holding the API key (never logged)");
ABSL_FLAG(absl::Duration, vlm_timeout, absl::Seconds(60), "Timeout of one HTTP attempt");
ABSL_FLAG(int, vlm_max_retries, 3, "Retries for HTTP 429, 5xx and timeouts");
ABSL_FLAG(int, vlm_max_reasks, 2, "Re-asks after an invalid reply before the analytic fallback");
ABSL_FLAG(bool, vlm_perception_prior, true, "Send the perception prior P with the image");

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-reasoner",
                    "clasp-reasoner: structured grasp reasoning (analytic or VLM)\n"
                    "Usage: clasp-reasoner [--port=50054] [--backend=analytic|vlm] "
                    "[--vlm_base_url=URL]");
  using clasp::reasoner::Backend;
  using clasp::reasoner::Reasoner;
  using clasp::reasoner::ReasonerConfig;
  const std::string backend_name = absl::GetFlag(FLAGS_backend);
  if (backend_name != "analytic" && backend_name != "vlm") {
    std::fprintf(stderr, "error: --backend must be analytic or vlm, got '%s'\n",
                 backend_name.c_str());
    return 1;
  }
  const Backend default_backend = backend_name == "vlm" ? Backend::kVlm : Backend::kAnalytic;

  ReasonerConfig analytic_config;
  auto analytic = Reasoner::Create(analytic_config);
  if (!analytic.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(analytic.status().message()).c_str());
    return 1;
  }
  std::unique_ptr<Reasoner> vlm;
  if (!absl::GetFlag(FLAGS_vlm_base_url).empty()) {
    ReasonerConfig config;
    config.backend = Backend::kVlm;
    config.vlm.base_url = absl::GetFlag(FLAGS_vlm_base_url);
    config.vlm.model = absl::GetFlag(FLAGS_vlm_model);
    config.vlm.api_key_env = absl::GetFlag(FLAGS_vlm_api_key_env);
    config.vlm.request_timeout = absl::GetFlag(FLAGS_vlm_timeout);
    config.vlm.max_retries = absl::GetFlag(FLAGS_vlm_max_retries);
    config.vlm.max_reasks = absl::GetFlag(FLAGS_vlm_max_reasks);
    config.vlm.include_perception_prior = absl::GetFlag(FLAGS_vlm_perception_prior);
    auto created = Reasoner::Create(config);
    if (!created.ok()) {
      std::fprintf(stderr, "error: %s\n", std::string(created.status().message()).c_str());
      return 1;
    }
    vlm = std::move(created).value();
    spdlog::info("VLM backend: model {} at {}", config.vlm.model, config.vlm.base_url);
  } else if (default_backend == Backend::kVlm) {
    std::fprintf(stderr, "error: --backend=vlm needs --vlm_base_url\n");
    return 1;
  }

  clasp::reasoner::ReasonerServiceImpl service(std::move(analytic).value(), std::move(vlm),
                                               default_backend);
  return clasp::RunServer(absl::GetFlag(FLAGS_port), &service, "clasp.v1.ReasonerService",
                          "clasp-reasoner");
}
