// clasp-health-probe: asks a server for its gRPC health status and, optionally, lists its
// services through server reflection. grpc_health_probe and grpcurl are not packaged for
// Debian 12, so the project ships this small equivalent for scripts, tests and Kubernetes
// probes. Exit status: 0 SERVING, 1 not serving, 2 unreachable or bad usage. Against a TLS
// server: --tls_ca_file=ca.crt (and --tls_cert_file/--tls_key_file under mutual TLS); health
// needs no token (docs/SECURITY.md).

#include <cstdio>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpc/reflection/v1alpha/reflection.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "services/common/grpc/tls.h"

ABSL_FLAG(std::string, addr, "127.0.0.1:50050", "Server address host:port");
ABSL_FLAG(std::string, service, "", "Service name to check (empty = the whole server)");
ABSL_FLAG(absl::Duration, timeout, absl::Seconds(2), "Deadline of each call");
ABSL_FLAG(bool, list_services, false, "Also list the services reported by reflection");
ABSL_FLAG(absl::Duration, wait, absl::ZeroDuration(),
          "Keep asking (every 0.2 s) until SERVING or this long has passed: for scripts that "
          "start a server and probe it at once (0 = ask once)");

namespace {

std::chrono::system_clock::time_point Deadline() {
  return std::chrono::system_clock::now() +
         absl::ToChronoMilliseconds(absl::GetFlag(FLAGS_timeout));
}

// Prints the service names reported by reflection, one per line. False on failure.
bool ListServices(const std::shared_ptr<grpc::Channel>& channel) {
  using grpc::reflection::v1alpha::ServerReflection;
  using grpc::reflection::v1alpha::ServerReflectionRequest;
  using grpc::reflection::v1alpha::ServerReflectionResponse;
  auto stub = ServerReflection::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline());
  auto stream = stub->ServerReflectionInfo(&ctx);
  ServerReflectionRequest req;
  req.set_list_services("*");
  if (!stream->Write(req)) return false;
  ServerReflectionResponse resp;
  // One request, one response; then end the stream from this side.
  const bool read = stream->Read(&resp);
  stream->WritesDone();
  ctx.TryCancel();
  stream->Finish();
  if (!read) {
    std::fprintf(stderr, "error: reflection: no answer\n");
    return false;
  }
  for (const auto& s : resp.list_services_response().service()) {
    std::printf("%s\n", s.name().c_str());
  }
  return resp.list_services_response().service_size() > 0;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "clasp-health-probe --addr=HOST:PORT [--service=NAME] [--list_services] [--wait=30s]");
  absl::ParseCommandLine(argc, argv);
  const std::string addr = absl::GetFlag(FLAGS_addr);
  absl::StatusOr<clasp::TlsConfig> tls =
      clasp::LoadTls(clasp::TlsFilesFromFlags(), clasp::TlsRole::kClient);
  if (!tls.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(tls.status().message()).c_str());
    return 2;
  }
  // Without a token MakeSecuredChannel cannot fail.
  const std::shared_ptr<grpc::Channel> channel =
      *clasp::MakeSecuredChannel(addr, clasp::ChannelSecurity{*std::move(tls), ""}, {});
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(absl::GetFlag(FLAGS_service));
  grpc::health::v1::HealthCheckResponse resp;
  grpc::Status status;
  const absl::Time give_up = absl::Now() + absl::GetFlag(FLAGS_wait);
  while (true) {
    grpc::ClientContext ctx;
    ctx.set_deadline(Deadline());
    status = stub->Check(&ctx, req, &resp);
    const bool serving =
        status.ok() && resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
    if (serving || absl::Now() >= give_up) break;
    absl::SleepFor(absl::Milliseconds(200));
  }
  if (!status.ok()) {
    std::fprintf(stderr, "error: %s: health check failed: %s\n", addr.c_str(),
                 status.error_message().c_str());
    return 2;
  }
  const bool serving = resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
  std::printf("%s\n", grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status())
                          .c_str());
  if (absl::GetFlag(FLAGS_list_services) && !ListServices(channel)) return 2;
  return serving ? 0 : 1;
}
