#pragma once
// TLS for CLASP's servers and clients: the --tls_* flags, loading and checking the PEM
// files they name, and the gRPC credentials made from them. Without any --tls_* flag every
// server and channel stays plaintext, as before (docs/SECURITY.md).

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/security/auth_metadata_processor.h"

namespace clasp {

// Paths of a binary's TLS files (PEM), as the --tls_* flags give them.
struct TlsFiles {
  // This binary's certificate chain and private key: a server's certificate, presented to
  // peers as its client certificate as well (the test CA's service certificates allow both).
  std::string cert_file;
  std::string key_file;
  // CA bundle peers are verified against: a server verifies client certificates with it, a
  // client the server's certificate (empty on a client: the system's trusted roots).
  std::string ca_file;
  // Server: mutual TLS, refusing clients without a certificate signed by ca_file.
  bool require_client_cert = false;
  // Client: the DNS name the server's certificate must carry when it is not the host in the
  // address (e.g. dialing an IP that the certificate does not list).
  std::string server_name;
};

// The loaded TLS material. Empty (all defaults) = plaintext.
struct TlsConfig {
  std::string cert_pem;
  std::string key_pem;
  std::string ca_pem;
  bool require_client_cert = false;
  std::string server_name;

  // A server listens with TLS when it has a certificate and key.
  bool server_enabled() const { return !cert_pem.empty(); }
  // A client dials with TLS when it has a CA to trust or a certificate to present.
  bool client_enabled() const { return !cert_pem.empty() || !ca_pem.empty(); }
};

enum class TlsRole { kServer, kClient };

// Checks that the files make a whole configuration for `role` and reads them.
// INVALID_ARGUMENT naming the flag when the set is half given (a certificate without its
// key or the reverse; on a server, --tls_ca_file or --tls_require_client_cert without a
// certificate, or --tls_require_client_cert without --tls_ca_file) or a file holds no PEM
// block of the expected kind; NOT_FOUND / PERMISSION_DENIED naming the flag and path when a
// file cannot be read.
absl::StatusOr<TlsConfig> LoadTls(const TlsFiles& files, TlsRole role);

// The --tls_* flags as given on the command line.
TlsFiles TlsFilesFromFlags();

// The configuration InitBinary (server.h) loaded from the flags, or plaintext when it was
// not called (tests). Read-only after InitBinary, so safe to read from any thread.
const TlsConfig& FlagTlsConfig();
// Sets what FlagTlsConfig returns; called once by InitBinary, before any thread starts.
void SetFlagTlsConfig(TlsConfig config);

// Server credentials: TLS (with client verification when require_client_cert) when
// server_enabled, else insecure. `processor` (may be null) checks every call's metadata; gRPC
// runs it on TLS ports only.
std::shared_ptr<grpc::ServerCredentials> MakeServerCredentials(
    const TlsConfig& tls, std::shared_ptr<grpc::AuthMetadataProcessor> processor = nullptr);

// How a client channel is secured: TLS per `tls`, and when `bearer_token` is set, every call
// carries "authorization: Bearer <token>".
struct ChannelSecurity {
  TlsConfig tls;
  std::string bearer_token;
};

// Channel credentials for `security`. FAILED_PRECONDITION when a bearer token is asked for
// without TLS (gRPC would not send it, and it must not cross the network in clear text).
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ChannelSecurity& security);

// A channel to `address` with `args`, secured per `security` (the TLS server name override
// goes into `args`). MakeChannelCredentials's errors.
absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeSecuredChannel(const std::string& address,
                                                                  const ChannelSecurity& security,
                                                                  grpc::ChannelArguments args);

}  // namespace clasp
