#include "services/common/grpc/server.h"

#include <malloc.h>
#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "services/common/grpc/allocator.h"
#include "services/common/grpc/metrics_interceptor.h"
#include "services/common/metrics/metrics_flags.h"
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

// Loads the --tls_* flags for FlagTlsConfig(); a bad set is a startup error.
void LoadTlsFlagsOrExit() {
  absl::StatusOr<TlsConfig> tls = LoadTls(TlsFilesFromFlags(), TlsRole::kServer);
  if (!tls.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(tls.status().message()).c_str());
    std::exit(1);
  }
  SetFlagTlsConfig(*std::move(tls));
}

// TLS credentials with the token checks of `tokens` when any service has tokens.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentialsFor(
    const TlsConfig& tls, const std::map<std::string, ServiceTokens>& tokens) {
  const bool any_tokens = std::any_of(tokens.begin(), tokens.end(), [](const auto& entry) {
    return !entry.second.accepted.empty();
  });
  if (!any_tokens) return MakeServerCredentials(tls);
  // gRPC runs metadata processors on TLS ports only; a token in clear text is no secret.
  if (!tls.server_enabled()) {
    return absl::FailedPreconditionError(
        "bearer tokens need TLS: set --tls_cert_file and --tls_key_file (a token in clear text "
        "can be read off the network)");
  }
  return MakeServerCredentials(tls, std::make_shared<TokenAuthProcessor>(tokens));
}

}  // namespace

std::vector<char*> InitBinary(int argc, char** argv, const std::string& service_name,
                              const std::string& usage) {
  // Frame-sized buffers reused, not re-faulted; bounded arenas (services/common/grpc/allocator.h).
  ConfigureAllocator();
  absl::SetProgramUsageMessage(usage);
  std::vector<char*> positional = absl::ParseCommandLine(argc, argv);
  SetUpLogging(service_name);
  LoadTlsFlagsOrExit();
  metrics::StartExposerFromFlags(absl::GetFlag(FLAGS_host));
  return positional;
}

ServerOptions ServerOptionsFromFlags(int port) {
  ServerOptions options;
  options.host = absl::GetFlag(FLAGS_host);
  options.port = port;
  options.drain_timeout = absl::GetFlag(FLAGS_drain_timeout);
  options.tls = FlagTlsConfig();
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

void GrpcServer::AddService(grpc::Service* service, std::string full_name, ServiceTokens tokens) {
  tokens_[full_name] = std::move(tokens);
  services_.emplace_back(service, std::move(full_name));
}

std::string GrpcServer::address() const { return absl::StrCat(options_.host, ":", bound_port_); }

absl::Status GrpcServer::Start() {
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      ServerCredentialsFor(options_.tls, tokens_);
  if (!credentials.ok()) return credentials.status();
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Without this, gRPC sets SO_REUSEPORT and a second server silently shares the port.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.SetMaxReceiveMessageSize(kMaxGrpcMessageBytes);
  builder.SetMaxSendMessageSize(kMaxGrpcMessageBytes);
  InstallMetricsInterceptor(builder);
  const std::string requested = absl::StrCat(options_.host, ":", options_.port);
  builder.AddListeningPort(requested, *credentials, &bound_port_);
  for (auto& [service, name] : services_) builder.RegisterService(service);
  server_ = builder.BuildAndStart();
  if (server_ == nullptr || bound_port_ == 0) {
    server_.reset();
    return absl::UnavailableError(absl::StrCat(
        "cannot listen on ", requested, " (address in use or not available",
        options_.tls.server_enabled() ? ", or the TLS certificate and key rejected" : "", ")"));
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
              const std::string& binary_name, const std::function<void()>& on_serving,
              ServiceTokens tokens) {
  GrpcServer server(ServerOptionsFromFlags(port));
  server.AddService(service, full_name, std::move(tokens));
  if (absl::Status s = server.Start(); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  if (on_serving) on_serving();
  return ServeUntilSignal(server, binary_name);
}

std::shared_ptr<grpc::Channel> MakeChannel(const std::string& address) {
  // Cannot fail: MakeSecuredChannel fails only for a bearer token, and there is none here.
  return *MakeChannel(address, ChannelSecurity{FlagTlsConfig(), ""});
}

absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeChannel(const std::string& address,
                                                           const ChannelSecurity& security) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(kMaxGrpcMessageBytes);
  args.SetMaxSendMessageSize(kMaxGrpcMessageBytes);
  // gRPC's default reconnect backoff grows from 1 s to 120 s: a peer that restarts would stay
  // unreachable for far longer than it is down. Services on one host or cluster come back
  // within a second, so probe again within at most 1 s.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  return MakeSecuredChannel(address, security, std::move(args));
}

}  // namespace clasp
