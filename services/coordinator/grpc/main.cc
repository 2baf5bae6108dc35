// clasp-coordinator: accepts grasp tasks in plain language and runs each as the paper's
// closed loop (Algorithm 1) over the simulator, perception, reasoner, judger and controller.

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <thread>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "services/common/auth/bearer_tokens.h"
#include "services/common/grpc/server.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/coordinator/robot_config.h"
#include "spdlog/spdlog.h"

ABSL_FLAG(int, port, 50050, "Port to listen on (0 = any free port)");
ABSL_FLAG(std::string, simulator, "127.0.0.1:50051", "Simulator service address");
ABSL_FLAG(std::string, controller, "127.0.0.1:50052", "Controller service address");
ABSL_FLAG(std::string, perception, "127.0.0.1:50053", "Perception service address");
ABSL_FLAG(std::string, reasoner, "127.0.0.1:50054", "Reasoner service address");
ABSL_FLAG(std::string, judger, "127.0.0.1:50055", "Judger service address");
ABSL_FLAG(std::string, data_dir, "./clasp-data", "Directory of the task store (SQLite, WAL)");
ABSL_FLAG(int, sim_robots, 1, "Simulated robots sim-0 .. sim-N-1 (one simulator session each)");
ABSL_FLAG(std::string, robots_file, "",
          "Real robots (JSON: docs/REAL_ROBOT.md), served beside the simulated ones and chosen by "
          "RobotSpec.name; with it, --sim_robots may be 0 (no simulator)");
ABSL_FLAG(int, camera_px, 512, "Observation size (square) the robots capture at");
ABSL_FLAG(int, workers, 4, "Tasks running at once across robots");
ABSL_FLAG(int, max_queued_per_client, 16, "Queued tasks one client may have");
ABSL_FLAG(int, max_queued_tasks, 1000, "Queued tasks across all clients");
ABSL_FLAG(int, max_finished_tasks_in_memory, 1000,
          "Finished tasks (and their events) kept in memory, the most recent; older ones are "
          "read back from the task store under --data_dir");
ABSL_FLAG(int64_t, max_finished_tasks_stored, 10000,
          "Finished tasks kept in the task store, the newest; older ones and their events are "
          "deleted (0 = keep all; otherwise >= --max_finished_tasks_in_memory)");
ABSL_FLAG(std::string, modelled_vlm_latency_s, "",
          "Benchmarks only: LO,HI seconds every reasoner and judger call waits first, drawn "
          "uniformly (a VLM's latency for the Table IV comparison); empty = none");
ABSL_FLAG(absl::Duration, default_deadline, absl::Minutes(10),
          "Deadline of a task that sets none");
ABSL_FLAG(std::string, auth_tokens_file, "",
          "Bearer tokens clients must present on clasp.v1.CoordinatorService, one per line "
          "(docs/SECURITY.md); needs --tls_cert_file. Empty = no token check");
ABSL_FLAG(std::string, controller_token_file, "",
          "The bearer token this coordinator presents on its calls to the controller (the "
          "file's first token; docs/SECURITY.md); needs TLS (--tls_ca_file)");

namespace {

using clasp::coordinator::ServiceChannels;

// How the coordinator reaches a controller (--controller's, and every real robot's from the
// robots file): the --tls_* flags and --controller_token_file's token. The error names the flag.
absl::StatusOr<clasp::ChannelSecurity> ControllerSecurityFromFlags() {
  clasp::ChannelSecurity controller{clasp::FlagTlsConfig(), ""};
  if (const std::string path = absl::GetFlag(FLAGS_controller_token_file); !path.empty()) {
    absl::StatusOr<std::vector<std::string>> tokens = clasp::auth::ReadTokenFile(path);
    if (!tokens.ok()) {
      return absl::Status(tokens.status().code(),
                          absl::StrCat("--controller_token_file: ", tokens.status().message()));
    }
    controller.bearer_token = tokens->front();
  }
  return controller;
}

// The stage channels from the address flags, secured by the --tls_* flags; the controller's
// also carries --controller_token_file's token. The error names the flag.
absl::StatusOr<ServiceChannels> ChannelsFromFlags(const clasp::ChannelSecurity& controller) {
  absl::StatusOr<std::shared_ptr<grpc::Channel>> controller_channel =
      clasp::MakeChannel(absl::GetFlag(FLAGS_controller), controller);
  if (!controller_channel.ok()) {
    return absl::Status(
        controller_channel.status().code(),
        absl::StrCat("--controller_token_file: ", controller_channel.status().message()));
  }
  return ServiceChannels{clasp::MakeChannel(absl::GetFlag(FLAGS_simulator)),
                         *std::move(controller_channel),
                         clasp::MakeChannel(absl::GetFlag(FLAGS_perception)),
                         clasp::MakeChannel(absl::GetFlag(FLAGS_reasoner)),
                         clasp::MakeChannel(absl::GetFlag(FLAGS_judger))};
}

// The client API's token check from --auth_tokens_file (none when it is empty). Every method
// is guarded; health and reflection are other services and stay open for probes.
absl::StatusOr<clasp::ServiceTokens> ClientTokensFromFlags() {
  return clasp::ServiceTokensFromFile(absl::GetFlag(FLAGS_auth_tokens_file), "--auth_tokens_file");
}

// The robots and the task manager's options from the flags: a bad --modelled_vlm_latency_s, a
// bad robots file or a camera that does not open stops the start-up (the error names the flag).
absl::StatusOr<clasp::coordinator::CoordinatorSetup> SetupFromFlags(
    const ServiceChannels& channels, const clasp::ChannelSecurity& controller_security) {
  using clasp::coordinator::CoordinatorSetup;
  using clasp::coordinator::ModelledLatency;
  CoordinatorSetup setup;
  setup.sim_robots = absl::GetFlag(FLAGS_sim_robots);
  setup.camera_px = absl::GetFlag(FLAGS_camera_px);
  setup.manager.data_dir = absl::GetFlag(FLAGS_data_dir);
  setup.manager.worker_threads = absl::GetFlag(FLAGS_workers);
  setup.manager.max_queued_per_client = absl::GetFlag(FLAGS_max_queued_per_client);
  setup.manager.max_queued_tasks = absl::GetFlag(FLAGS_max_queued_tasks);
  setup.manager.max_finished_tasks_in_memory = absl::GetFlag(FLAGS_max_finished_tasks_in_memory);
  setup.manager.max_finished_tasks_stored = absl::GetFlag(FLAGS_max_finished_tasks_stored);
  absl::StatusOr<std::optional<ModelledLatency>> latency = clasp::coordinator::ParseModelledLatency(
      absl::GetFlag(FLAGS_modelled_vlm_latency_s), "--modelled_vlm_latency_s");
  if (!latency.ok()) return latency.status();
  setup.modelled_latency = *latency;
  if (const std::string path = absl::GetFlag(FLAGS_robots_file); !path.empty()) {
    if (absl::Status s =
            clasp::coordinator::AddConfiguredRobots(path, channels, controller_security, &setup);
        !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("--robots_file: ", s.message()));
    }
  }
  return setup;
}

}  // namespace

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-coordinator",
                    "clasp-coordinator: runs grasp tasks as the closed loop over the other "
                    "services\nUsage: clasp-coordinator [--port=50050] [--simulator=ADDR] "
                    "[--controller=ADDR] [--perception=ADDR] [--reasoner=ADDR] [--judger=ADDR] "
                    "[--data_dir=DIR]");
  using namespace clasp::coordinator;  // NOLINT
  absl::StatusOr<clasp::ChannelSecurity> controller_security = ControllerSecurityFromFlags();
  absl::StatusOr<ServiceChannels> made_channels =
      controller_security.ok() ? ChannelsFromFlags(*controller_security)
                               : absl::StatusOr<ServiceChannels>(controller_security.status());
  absl::StatusOr<clasp::ServiceTokens> client_tokens = ClientTokensFromFlags();
  for (const absl::Status& s : {made_channels.status(), client_tokens.status()}) {
    if (!s.ok()) {
      std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
      return 1;
    }
  }
  const ServiceChannels channels = *std::move(made_channels);
  absl::StatusOr<CoordinatorSetup> made_setup = SetupFromFlags(channels, *controller_security);
  if (!made_setup.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(made_setup.status().message()).c_str());
    return 1;
  }
  CoordinatorSetup setup = *std::move(made_setup);

  CoordinatorServiceImpl service(absl::GetFlag(FLAGS_default_deadline));
  // Attempt frames for GetTaskArtifacts; the store outlives the task manager below.
  absl::StatusOr<std::unique_ptr<ArtifactStore>> store =
      ArtifactStore::Open(setup.manager.data_dir + "/artifacts");
  if (!store.ok()) {
    std::fprintf(stderr, "error: --data_dir: %s\n", std::string(store.status().message()).c_str());
    return 1;
  }
  std::shared_ptr<ArtifactStore> artifacts = std::move(store).value();
  service.SetArtifacts(artifacts.get());
  setup.manager.artifacts = artifacts;
  // The robots (simulator sessions) are set up in the background once the server listens,
  // so that health, SIGTERM and "starting" answers work while the simulator is still coming
  // up.
  std::atomic<bool> stopping{false};
  std::atomic<bool> failed{false};
  std::unique_ptr<TaskManager> manager;
  std::thread builder;
  const int code = clasp::RunServer(
      absl::GetFlag(FLAGS_port), &service, "clasp.v1.CoordinatorService", "clasp-coordinator",
      [&] {
        builder = std::thread([&] {
          absl::StatusOr<std::unique_ptr<TaskManager>> built =
              BuildSimTaskManager(channels, setup, &stopping);
          if (built.ok()) {
            manager = std::move(built).value();
            service.SetManager(manager.get());
            spdlog::info("{} simulated robot(s) ready", setup.sim_robots);
            if (!setup.configured_robots.empty()) {
              spdlog::info("{} real robot(s) ready", setup.configured_robots.size());
            }
          } else if (!stopping.load()) {
            spdlog::error("cannot set up the robots: {}", built.status().ToString());
            failed.store(true);
            kill(getpid(), SIGTERM);
          }
        });
      },
      *std::move(client_tokens));
  if (!builder.joinable()) return code;  // the server did not start
  stopping.store(true);
  builder.join();
  if (manager != nullptr) manager->Shutdown();
  return failed.load() ? 1 : code;
}
