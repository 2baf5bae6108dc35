// clasp-stack: all six CLASP services in one process on one port, the embedded default for
// local use. The coordinator and the controller reach the other services through the same
// gRPC interfaces, over an in-process channel to this server.

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <thread>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "services/common/data_files.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/perception/perceiver.h"
#include "spdlog/spdlog.h"
#include "tools/in_process_stack.h"

ABSL_FLAG(int, port, 50060, "Port to listen on (0 = any free port)");
ABSL_FLAG(std::string, data_dir, "./clasp-data", "Directory of the coordinator's task store");
ABSL_FLAG(int, sim_robots, 1, "Simulated robots sim-0 .. sim-N-1");
ABSL_FLAG(int, camera_px, 512, "Observation size (square) the robots capture at");
ABSL_FLAG(std::string, perception_model, "",
          "Object classifier model file for perception; empty = the installed one "
          "(" CLASP_PERCEPTION_MODEL_NAME
          " in $CLASP_DATA_DIR, else in "
          "<binary>/../share/clasp); none = no model");
ABSL_FLAG(std::string, modelled_vlm_latency_s, "",
          "Benchmarks only: LO,HI seconds every reasoner and judger call waits first, drawn "
          "uniformly (a VLM's latency for the Table IV comparison); empty = none");
ABSL_FLAG(bool, sim_real_time, false,
          "Pace the simulated arms in wall time (one 0.2 s step per 0.2 s, like the real arm) "
          "instead of as fast as the simulator steps");
ABSL_FLAG(absl::Duration, default_deadline, absl::Minutes(10), "Deadline of a task that sets none");

namespace {

// Perception's classifier from --perception_model (data_files.h lookup; "none": untrained).
absl::StatusOr<clasp::perception::Perceiver> LoadPerceiver() {
  ASSIGN_OR_RETURN(const std::string model,
                   clasp::ResolveDataFileFlag(absl::GetFlag(FLAGS_perception_model),
                                              "--perception_model", CLASP_PERCEPTION_MODEL_NAME));
  if (model.empty()) return clasp::perception::Perceiver();
  absl::StatusOr<clasp::perception::Perceiver> loaded =
      clasp::perception::Perceiver::FromModelFile(model);
  if (!loaded.ok()) {
    return absl::Status(loaded.status().code(),
                        absl::StrCat("--perception_model: ", loaded.status().message()));
  }
  spdlog::info("classifier model {}", model);
  return loaded;
}

}  // namespace

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-stack",
                    "clasp-stack: every CLASP service in one process\n"
                    "Usage: clasp-stack [--host=127.0.0.1] [--port=50060] [--data_dir=DIR]");
  absl::StatusOr<clasp::perception::Perceiver> perceiver = LoadPerceiver();
  if (!perceiver.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(perceiver.status().message()).c_str());
    return 1;
  }
  clasp::InProcessStackOptions options;
  options.server = clasp::ServerOptionsFromFlags(absl::GetFlag(FLAGS_port));
  options.perceiver = *std::move(perceiver);
  if (absl::GetFlag(FLAGS_sim_real_time)) {
    options.controller.executor.pacing = clasp::controller::ExecutorOptions::Pacing::kRealTime;
  }
  options.default_task_deadline = absl::GetFlag(FLAGS_default_deadline);
  absl::StatusOr<std::unique_ptr<clasp::InProcessStack>> stack =
      clasp::InProcessStack::Start(std::move(options));
  if (!stack.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(stack.status().message()).c_str());
    return 1;
  }
  const std::shared_ptr<grpc::Channel> self = (*stack)->channel();
  clasp::coordinator::CoordinatorServiceImpl& coordinator = (*stack)->coordinator();

  clasp::coordinator::CoordinatorSetup setup;
  setup.sim_robots = absl::GetFlag(FLAGS_sim_robots);
  setup.camera_px = absl::GetFlag(FLAGS_camera_px);
  setup.manager.data_dir = absl::GetFlag(FLAGS_data_dir);
  absl::StatusOr<std::optional<clasp::coordinator::ModelledLatency>> latency =
      clasp::coordinator::ParseModelledLatency(absl::GetFlag(FLAGS_modelled_vlm_latency_s),
                                               "--modelled_vlm_latency_s");
  if (!latency.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(latency.status().message()).c_str());
    return 1;
  }
  setup.modelled_latency = *latency;
  // Attempt frames for GetTaskArtifacts; the store outlives the task manager below.
  absl::StatusOr<std::unique_ptr<clasp::coordinator::ArtifactStore>> store =
      clasp::coordinator::ArtifactStore::Open(setup.manager.data_dir + "/artifacts");
  if (!store.ok()) {
    std::fprintf(stderr, "error: --data_dir: %s\n", std::string(store.status().message()).c_str());
    return 1;
  }
  std::shared_ptr<clasp::coordinator::ArtifactStore> artifacts = std::move(store).value();
  coordinator.SetArtifacts(artifacts.get());
  setup.manager.artifacts = artifacts;
  std::atomic<bool> stopping{false};
  std::atomic<bool> failed{false};
  std::unique_ptr<clasp::coordinator::TaskManager> manager;
  std::thread builder([&] {
    auto built =
        clasp::coordinator::BuildSimTaskManager({self, self, self, self, self}, setup, &stopping);
    if (built.ok()) {
      manager = std::move(built).value();
      coordinator.SetManager(manager.get());
      spdlog::info("{} simulated robot(s) ready", setup.sim_robots);
    } else if (!stopping.load()) {
      spdlog::error("cannot set up the robots: {}", built.status().ToString());
      failed.store(true);
      kill(getpid(), SIGTERM);
    }
  });
  const int code = clasp::ServeUntilSignal((*stack)->server(), "clasp-stack");
  stopping.store(true);
  builder.join();
  if (manager != nullptr) manager->Shutdown();
  return failed.load() ? 1 : code;
}
