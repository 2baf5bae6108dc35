#include "services/common/grpc/token_auth.h"

#include <iterator>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace clasp {
namespace {

constexpr char kAuthorization[] = "authorization";

absl::string_view View(const grpc::string_ref& s) { return absl::string_view(s.data(), s.size()); }

grpc::Status Unauthenticated(const char* why) {
  return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, why);
}

}  // namespace

absl::StatusOr<ServiceTokens> ServiceTokensFromFile(const std::string& path,
                                                    const std::string& flag_name,
                                                    std::vector<std::string> open_methods) {
  ServiceTokens tokens;
  if (path.empty()) return tokens;
  absl::StatusOr<std::vector<std::string>> accepted = auth::ReadTokenFile(path);
  if (!accepted.ok()) {
    return absl::Status(accepted.status().code(),
                        absl::StrCat(flag_name, ": ", accepted.status().message()));
  }
  tokens.accepted = *std::move(accepted);
  tokens.open_methods = std::move(open_methods);
  return tokens;
}

TokenAuthProcessor::TokenAuthProcessor(const std::map<std::string, ServiceTokens>& services) {
  for (const auto& [name, tokens] : services) {
    if (tokens.accepted.empty()) continue;
    guards_.emplace(
        name, Guard{auth::TokenSet(tokens.accepted),
                    std::set<std::string>(tokens.open_methods.begin(), tokens.open_methods.end())});
  }
}

grpc::Status TokenAuthProcessor::Process(const InputMetadata& auth_metadata,
                                         grpc::AuthContext* /*context*/,
                                         OutputMetadata* consumed_auth_metadata,
                                         OutputMetadata* /*response_metadata*/) {
  // The path is "/<package>.<Service>/<Method>"; a call without one is refused.
  const auto path_it = auth_metadata.find(":path");
  if (path_it == auth_metadata.end()) return Unauthenticated("the call has no method path");
  absl::string_view path = View(path_it->second);
  const size_t slash = path.find('/', 1);
  if (path.empty() || path.front() != '/' || slash == absl::string_view::npos) {
    return Unauthenticated("the call's method path is malformed");
  }
  const auto guard = guards_.find(path.substr(1, slash - 1));
  if (guard == guards_.end()) return grpc::Status::OK;
  if (guard->second.open_methods.count(std::string(path.substr(slash + 1))) > 0) {
    return grpc::Status::OK;
  }

  // Exactly one header, "Bearer <token>", with an accepted token.
  const auto [first, last] = auth_metadata.equal_range(kAuthorization);
  if (first == last) {
    return Unauthenticated("missing bearer token (metadata 'authorization: Bearer <token>')");
  }
  if (std::next(first) != last) return Unauthenticated("more than one authorization header");
  absl::StatusOr<absl::string_view> token = auth::ParseBearerHeader(View(first->second));
  if (!token.ok()) {
    return Unauthenticated("malformed authorization header (expected 'Bearer <token>')");
  }
  if (!guard->second.tokens.Contains(*token)) return Unauthenticated("invalid bearer token");
  consumed_auth_metadata->emplace(kAuthorization, std::string(View(first->second)));
  return grpc::Status::OK;
}

}  // namespace clasp
