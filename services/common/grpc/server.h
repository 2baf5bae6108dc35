#pragma once
// Server bootstrap shared by every CLASP binary: flags, logging, a gRPC server with the
// health service (per-service status) and reflection, and graceful shutdown on SIGINT /
// SIGTERM with a drain deadline.

#include <functional>
#include <map>
#include <memory>
#include <string>

#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "services/common/grpc/tls.h"
#include "services/common/grpc/token_auth.h"

namespace clasp {

// Largest gRPC message accepted or sent by CLASP servers and clients (raised deliberately
// from gRPC's 4 MiB: scenes with 512x512 depth and masks can exceed it).
inline constexpr int kMaxGrpcMessageBytes = 64 * 1024 * 1024;

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 0;  // 0 = pick a free port
  absl::Duration drain_timeout = absl::Seconds(5);
  TlsConfig tls;  // plaintext unless tls.server_enabled()
};

// Parses the command line (absl flags; --help, --flagfile); unknown flags or an unreadable
// flag file print a one-line error and exit(1). Then sets up logging from --log_level (or
// SPDLOG_LEVEL) and --log_json, and loads the --tls_* flags (tls.h) for FlagTlsConfig(): a
// half-given set or an unreadable file prints "error: --tls_<flag>: ..." and exits 1.
// Returns positional arguments.
std::vector<char*> InitBinary(int argc, char** argv, const std::string& service_name,
                              const std::string& usage);

// ServerOptions from the common flags (--host, --drain_timeout, --tls_*) and the given port.
ServerOptions ServerOptionsFromFlags(int port);

// Blocks SIGINT and SIGTERM in the calling thread and in every thread it creates later, so
// that WaitForTerminationSignal() receives them. Call at the top of main().
void BlockTerminationSignals();

// Waits until SIGINT or SIGTERM arrives (after BlockTerminationSignals); returns it.
int WaitForTerminationSignal();

// A gRPC server hosting one or more services, with health and reflection.
class GrpcServer {
 public:
  explicit GrpcServer(ServerOptions options);
  ~GrpcServer();
  GrpcServer(const GrpcServer&) = delete;
  GrpcServer& operator=(const GrpcServer&) = delete;

  // Registers a service before Start(). `full_name` (e.g. "clasp.v1.SimulatorService") is
  // the name its health status is reported under, and the name its calls' paths carry, which
  // `tokens` (token_auth.h) guards. The service must outlive the server.
  void AddService(grpc::Service* service, std::string full_name, ServiceTokens tokens = {});

  // Binds and starts serving (TLS when options.tls.server_enabled()); every added service
  // reports SERVING. UNAVAILABLE naming the address when it cannot bind (e.g. the port is in
  // use); FAILED_PRECONDITION when a service has tokens but the server no TLS.
  absl::Status Start();

  // The bound port (useful with port 0), and "host:port".
  int port() const { return bound_port_; }
  std::string address() const;

  // An in-process channel to this server (no network hop; no TLS and no token checks: the
  // caller is this process).
  std::shared_ptr<grpc::Channel> InProcessChannel();

  // Marks every service NOT_SERVING, stops accepting calls and waits for in-flight calls
  // up to the drain timeout, then cancels the rest. Idempotent.
  void Shutdown();

 private:
  ServerOptions options_;
  std::vector<std::pair<grpc::Service*, std::string>> services_;
  std::map<std::string, ServiceTokens> tokens_;  // by full service name
  std::unique_ptr<grpc::Server> server_;
  int bound_port_ = 0;
  bool shut_down_ = false;
};

// Serves until SIGINT/SIGTERM, then shuts down with the drain deadline. Returns the exit
// code for main(): 0 after a clean shutdown.
int ServeUntilSignal(GrpcServer& server, const std::string& service_name);

// The epilogue of a one-service main: serves `service` (health-reported as `full_name`, e.g.
// "clasp.v1.JudgerService") on ServerOptionsFromFlags(port); once it listens, calls
// `on_serving` (if set; e.g. to start background setup), then ServeUntilSignal. Returns the
// exit code for main(): 1 after printing "error: <why>" to stderr when the server cannot
// start (on_serving is not called then), else ServeUntilSignal's. `tokens` guards the
// service's calls (token_auth.h; TLS required).
int RunServer(int port, grpc::Service* service, const std::string& full_name,
              const std::string& binary_name, const std::function<void()>& on_serving = {},
              ServiceTokens tokens = {});

// A client channel with CLASP's message-size limits and reconnect backoff, secured as the
// --tls_* flags say (FlagTlsConfig(); plaintext without them).
std::shared_ptr<grpc::Channel> MakeChannel(const std::string& address);
// The same, secured per `security` (e.g. with a bearer token). FAILED_PRECONDITION for a token
// without TLS.
absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeChannel(const std::string& address,
                                                           const ChannelSecurity& security);

}  // namespace clasp
