#include "services/common/grpc/tls.h"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "absl/flags/flag.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

ABSL_FLAG(std::string, tls_cert_file, "",
          "PEM certificate chain of this binary. Servers: with --tls_key_file, serve TLS. "
          "Clients (also a server's own calls to other services): presented as the client "
          "certificate, for servers that require one");
ABSL_FLAG(std::string, tls_key_file, "", "PEM private key of --tls_cert_file");
ABSL_FLAG(std::string, tls_ca_file, "",
          "PEM CA bundle peers are verified against. Servers: client certificates (with "
          "--tls_require_client_cert). Clients: the server's certificate; setting it turns TLS "
          "on for a client (default: the system's trusted roots when only a certificate is set)");
ABSL_FLAG(bool, tls_require_client_cert, false,
          "Servers: mutual TLS; refuse clients without a certificate signed by --tls_ca_file");
ABSL_FLAG(std::string, tls_server_name, "",
          "Clients: the name the server's certificate must carry, when it differs from the host "
          "in the address (default: that host)");

namespace clasp {
namespace {

// The contents of the file `flag` names. NOT_FOUND / PERMISSION_DENIED naming both when it
// cannot be read; INVALID_ARGUMENT when it holds no PEM block whose label contains `kind`.
absl::StatusOr<std::string> ReadPem(const std::string& path, const char* flag, const char* kind) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    const std::string why =
        absl::StrCat("--", flag, ": cannot read ", path, " (", std::strerror(err), ")");
    return err == EACCES ? absl::PermissionDeniedError(why) : absl::NotFoundError(why);
  }
  std::ostringstream contents;
  contents << in.rdbuf();
  std::string pem = contents.str();
  // "-----BEGIN CERTIFICATE-----", "-----BEGIN PRIVATE KEY-----", "-----BEGIN EC PRIVATE
  // KEY-----": the label must name the kind.
  const size_t begin = pem.find("-----BEGIN ");
  const size_t end = begin == std::string::npos ? begin : pem.find("-----", begin + 11);
  if (end == std::string::npos || !absl::StrContains(pem.substr(begin, end - begin), kind)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--", flag, ": ", path, " holds no PEM ", kind, " block"));
  }
  return pem;
}

absl::Status CheckWhole(const TlsFiles& files, TlsRole role) {
  if (!files.cert_file.empty() && files.key_file.empty()) {
    return absl::InvalidArgumentError("--tls_key_file: required with --tls_cert_file");
  }
  if (files.cert_file.empty() && !files.key_file.empty()) {
    return absl::InvalidArgumentError("--tls_cert_file: required with --tls_key_file");
  }
  if (role == TlsRole::kServer && files.cert_file.empty() &&
      (!files.ca_file.empty() || files.require_client_cert)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--tls_cert_file and --tls_key_file: required with ",
                     files.require_client_cert ? "--tls_require_client_cert" : "--tls_ca_file",
                     " (a server without its own certificate serves plaintext)"));
  }
  if (files.require_client_cert && files.ca_file.empty()) {
    return absl::InvalidArgumentError(
        "--tls_ca_file: required with --tls_require_client_cert (the CA client certificates "
        "are verified against)");
  }
  return absl::OkStatus();
}

TlsConfig& FlagConfig() {
  static TlsConfig config;
  return config;
}

}  // namespace

absl::StatusOr<TlsConfig> LoadTls(const TlsFiles& files, TlsRole role) {
  if (absl::Status s = CheckWhole(files, role); !s.ok()) return s;
  TlsConfig config;
  if (!files.cert_file.empty()) {
    absl::StatusOr<std::string> cert = ReadPem(files.cert_file, "tls_cert_file", "CERTIFICATE");
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadPem(files.key_file, "tls_key_file", "PRIVATE KEY");
    if (!key.ok()) return key.status();
    config.cert_pem = *std::move(cert);
    config.key_pem = *std::move(key);
  }
  if (!files.ca_file.empty()) {
    absl::StatusOr<std::string> ca = ReadPem(files.ca_file, "tls_ca_file", "CERTIFICATE");
    if (!ca.ok()) return ca.status();
    config.ca_pem = *std::move(ca);
  }
  config.require_client_cert = files.require_client_cert;
  config.server_name = files.server_name;
  return config;
}

TlsFiles TlsFilesFromFlags() {
  TlsFiles files;
  files.cert_file = absl::GetFlag(FLAGS_tls_cert_file);
  files.key_file = absl::GetFlag(FLAGS_tls_key_file);
  files.ca_file = absl::GetFlag(FLAGS_tls_ca_file);
  files.require_client_cert = absl::GetFlag(FLAGS_tls_require_client_cert);
  files.server_name = absl::GetFlag(FLAGS_tls_server_name);
  return files;
}

const TlsConfig& FlagTlsConfig() { return FlagConfig(); }

void SetFlagTlsConfig(TlsConfig config) { FlagConfig() = std::move(config); }

std::shared_ptr<grpc::ServerCredentials> MakeServerCredentials(
    const TlsConfig& tls, std::shared_ptr<grpc::AuthMetadataProcessor> processor) {
  if (!tls.server_enabled()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions options(
      tls.require_client_cert ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
                              : GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE);
  options.pem_root_certs = tls.ca_pem;
  options.pem_key_cert_pairs.push_back({tls.key_pem, tls.cert_pem});
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::SslServerCredentials(options);
  if (processor != nullptr) credentials->SetAuthMetadataProcessor(std::move(processor));
  return credentials;
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ChannelSecurity& security) {
  const TlsConfig& tls = security.tls;
  if (!tls.client_enabled()) {
    if (!security.bearer_token.empty()) {
      return absl::FailedPreconditionError(
          "a bearer token needs TLS: set --tls_ca_file (a token in clear text can be read off "
          "the network)");
    }
    return grpc::InsecureChannelCredentials();
  }
  grpc::SslCredentialsOptions options;
  options.pem_root_certs = tls.ca_pem;  // empty: gRPC's default roots
  options.pem_private_key = tls.key_pem;
  options.pem_cert_chain = tls.cert_pem;
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::SslCredentials(options);
  if (security.bearer_token.empty()) return credentials;
  // AccessTokenCredentials adds "authorization: Bearer <token>" to every call.
  return grpc::CompositeChannelCredentials(credentials,
                                           grpc::AccessTokenCredentials(security.bearer_token));
}

absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeSecuredChannel(const std::string& address,
                                                                  const ChannelSecurity& security,
                                                                  grpc::ChannelArguments args) {
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      MakeChannelCredentials(security);
  if (!credentials.ok()) return credentials.status();
  if (security.tls.client_enabled() && !security.tls.server_name.empty()) {
    args.SetSslTargetNameOverride(security.tls.server_name);
  }
  return grpc::CreateCustomChannel(address, *credentials, args);
}

}  // namespace clasp
