#pragma once
// Bearer-token checks on a gRPC server, as a grpc::AuthMetadataProcessor: it sees every
// call's path and metadata before the handler runs (before the request is even read), so a
// service's methods are guarded in one place and a method added later is guarded by default.
// gRPC runs processors on TLS ports only; GrpcServer (server.h) therefore refuses to start
// a server with tokens but without TLS, which also keeps tokens off plaintext links.

#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "grpcpp/security/auth_metadata_processor.h"
#include "services/common/auth/bearer_tokens.h"

namespace clasp {

// Who may call one gRPC service.
struct ServiceTokens {
  // Tokens accepted in "authorization: Bearer <token>"; empty = the service is open.
  std::vector<std::string> accepted;
  // Methods (e.g. "GetJointState") callable without a token.
  std::vector<std::string> open_methods;
};

// The tokens of the token file `path` (auth::ReadTokenFile's format) guarding every method
// but `open_methods`; no tokens (an open service) when `path` is empty. Errors name
// `flag_name` (e.g. "--auth_tokens_file").
absl::StatusOr<ServiceTokens> ServiceTokensFromFile(const std::string& path,
                                                    const std::string& flag_name,
                                                    std::vector<std::string> open_methods = {});

// Checks calls against per-service tokens, keyed by full service name
// ("clasp.v1.CoordinatorService"). Calls to services not in the map (health, reflection) and
// to open methods pass; a guarded call passes only with exactly one well-formed
// authorization header naming an accepted token, else UNAUTHENTICATED. The header is consumed
// (the handler never sees it) and neither logged nor echoed in the error.
class TokenAuthProcessor final : public grpc::AuthMetadataProcessor {
 public:
  explicit TokenAuthProcessor(const std::map<std::string, ServiceTokens>& services);

  // The check is a few comparisons: run it inline on gRPC's thread.
  bool IsBlocking() const override { return false; }

  grpc::Status Process(const InputMetadata& auth_metadata, grpc::AuthContext* context,
                       OutputMetadata* consumed_auth_metadata,
                       OutputMetadata* response_metadata) override;

 private:
  struct Guard {
    auth::TokenSet tokens;
    std::set<std::string> open_methods;
  };
  std::map<std::string, Guard, std::less<>> guards_;
};

}  // namespace clasp
