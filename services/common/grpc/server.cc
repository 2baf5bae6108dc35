#include "services/common/grpc/server.h"

#include <malloc.h>
#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <cstdlib>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "spdlog/spdlog.h"

ABSL_FLAG(std::string, host, "127.0.0.1", "Address to listen on");
ABSL_FLAG(std::string, log_level, "",
          "Log level: trace, debug, info, warn, error, critical, off (default: $SPDLOG_LEVEL "
          "or info)");
ABSL_FLAG(bool, log_json, false, "Log one JSON object per line instead of plain text");
ABSL_FLAG(absl::Duration, drain_timeout, absl::Seconds(5),
          "On SIGTERM: how long in-flight calls may run before they are cancelled");

namespace clasp {
namespace {

void SetUpLogging(const std::string& service_name) {
  std::string level = absl::GetFlag(FLAGS_log_level);
  if (level.empty()) {
    const char* env = std::getenv("SPDLOG_LEVEL");
    level = env != nullptr ? env : "info";
  }
  const spdlog::level::level_enum parsed = spdlog::level::from_str(level);
  if (parsed == spdlog::level::off && level != "off") {
    std::fprintf(stderr, "error: --log_level: unknown level '%s'\n", level.c_str());
    std::exit(1);
  }
  spdlog::set_level(parsed);
  if (absl::GetFlag(FLAGS_log_json)) {
    spdlog::set_pattern(absl::StrCat(R"({"time":"%Y-%m-%dT%H:%M:%S.%fZ","level":"%l","service":")",
                                     service_name, R"(","thread":%t,"msg":"%v"})"),
                        spdlog::pattern_time_type::utc);
  } else {
    spdlog::set_pattern(absl::StrCat("%Y-%m-%dT%H:%M:%S.%e %^%l%$ [", service_name, "] %v"));
  }
}

}  // namespace

std::vector<char*> InitBinary(int argc, char** argv, const std::string& service_name,
                              const std::string& usage) {
  // Two malloc arenas, not glibc's 8 per core: freed frame buffers otherwise stay held in
  // per-thread arenas. The coordinator soak (bench/coordinator/soak, 10 min, 4 robots): RSS
  // 321 -> 445 MB with the default, flat 236 -> 253 MB with 2 arenas, and no slower.
  // MALLOC_ARENA_MAX in the environment still wins.
  if (std::getenv("MALLOC_ARENA_MAX") == nullptr) mallopt(M_ARENA_MAX, 2);
  absl::SetProgramUsageMessage(usage);
  std::vector<char*> positional = absl::ParseCommandLine(argc, argv);
  SetUpLogging(service_name);
  return positional;
}

ServerOptions ServerOptionsFromFlags(int port) {
  ServerOptions options;
  options.host = absl::GetFlag(FLAGS_host);
  options.port = port;
  options.drain_timeout = absl::GetFlag(FLAGS_drain_timeout);
  return options;
}

void BlockTerminationSignals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
}

int WaitForTerminationSignal() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  int sig = 0;
  while (sigwait(&set, &sig) != 0) {
  }
  return sig;
}

GrpcServer::GrpcServer(ServerOptions options) : options_(std::move(options)) {}

GrpcServer::~GrpcServer() { Shutdown(); }

void GrpcServer::AddService(grpc::Service* service, std::string full_name) {
  services_.emplace_back(service, std::move(full_name));
}

std::string GrpcServer::address() const { return absl::StrCat(options_.host, ":", bound_port_); }

absl::Status GrpcServer::Start() {
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Without this, gRPC sets SO_REUSEPORT and a second server silently shares the port.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.SetMaxReceiveMessageSize(kMaxGrpcMessageBytes);
  builder.SetMaxSendMessageSize(kMaxGrpcMessageBytes);
  const std::string requested = absl::StrCat(options_.host, ":", options_.port);
  builder.AddListeningPort(requested, grpc::InsecureServerCredentials(), &bound_port_);
  for (auto& [service, name] : services_) builder.RegisterService(service);
  server_ = builder.BuildAndStart();
  if (server_ == nullptr || bound_port_ == 0) {
    server_.reset();
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", requested, " (address in use or not available)"));
  }
  grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService();
  health->SetServingStatus(true);
  for (auto& [service, name] : services_) health->SetServingStatus(name, true);
  return absl::OkStatus();
}

std::shared_ptr<grpc::Channel> GrpcServer::InProcessChannel() {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(kMaxGrpcMessageBytes);
  args.SetMaxSendMessageSize(kMaxGrpcMessageBytes);
  return server_->InProcessChannel(args);
}

void GrpcServer::Shutdown() {
  if (server_ == nullptr || shut_down_) return;
  shut_down_ = true;
  grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService();
  for (auto& [service, name] : services_) health->SetServingStatus(name, false);
  health->SetServingStatus(false);
  server_->Shutdown(std::chrono::system_clock::now() +
                    absl::ToChronoMilliseconds(options_.drain_timeout));
  server_->Wait();
}

int ServeUntilSignal(GrpcServer& server, const std::string& service_name) {
  spdlog::info("{} listening on {}", service_name, server.address());
  const int sig = WaitForTerminationSignal();
  spdlog::info("received {}, draining", sig == SIGINT ? "SIGINT" : "SIGTERM");
  server.Shutdown();
  spdlog::info("{} stopped", service_name);
  return 0;
}

int RunServer(int port, grpc::Service* service, const std::string& full_name,
              const std::string& binary_name, const std::function<void()>& on_serving) {
  GrpcServer server(ServerOptionsFromFlags(port));
  server.AddService(service, full_name);
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  if (on_serving) on_serving();
  return ServeUntilSignal(server, binary_name);
}

std::shared_ptr<grpc::Channel> MakeChannel(const std::string& address) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(kMaxGrpcMessageBytes);
  args.SetMaxSendMessageSize(kMaxGrpcMessageBytes);
  // gRPC's default reconnect backoff grows from 1 s to 120 s: a peer that restarts would stay
  // unreachable for far longer than it is down. Services on one host or cluster come back
  // within a second, so probe again within at most 1 s.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

}  // namespace clasp
