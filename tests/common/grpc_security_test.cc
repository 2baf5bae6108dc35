// TLS and bearer tokens on a real GrpcServer over localhost: the --tls_* file checks, the
// token processor's decisions, and what clients with and without the right credentials get.
// The CA is made at run time by scripts/make-test-ca.

#include <memory>
#include <string>

#include "clasp/v1/controller.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/common/grpc/tls.h"
#include "services/common/grpc/token_auth.h"
#include "tests/common/test_ca.h"

namespace clasp {
namespace {

using ::clasp::testing::FirstToken;
using ::clasp::testing::TestCa;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kToken[] = "a-token-for-the-tests-0123456789";

class GrpcSecurityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ca_ = new TestCa("unit");
    other_ca_ = new TestCa("unit-other");
  }
  static void TearDownTestSuite() {
    delete ca_;
    delete other_ca_;
  }

  static TlsFiles ServerFiles() {
    TlsFiles files;
    files.cert_file = ca_->Path("service.crt");
    files.key_file = ca_->Path("service.key");
    return files;
  }
  static TlsConfig ClientTls(const TestCa& ca) {
    TlsFiles files;
    files.ca_file = ca.Path("ca.crt");
    absl::StatusOr<TlsConfig> tls = LoadTls(files, TlsRole::kClient);
    EXPECT_TRUE(tls.ok()) << tls.status();
    return tls.ok() ? *tls : TlsConfig{};
  }

  // A TLS server with the controller's service (every method UNIMPLEMENTED: a call that gets
  // that far passed the token check), guarded like the controller's but for GetJointState.
  std::unique_ptr<GrpcServer> StartServer(const TlsFiles& files) {
    absl::StatusOr<TlsConfig> tls = LoadTls(files, TlsRole::kServer);
    EXPECT_TRUE(tls.ok()) << tls.status();
    ServerOptions options;
    options.tls = tls.ok() ? *tls : TlsConfig{};
    auto server = std::make_unique<GrpcServer>(options);
    server->AddService(&service_, "clasp.v1.ControllerService",
                       ServiceTokens{{kToken}, {"GetJointState"}});
    const absl::Status started = server->Start();
    EXPECT_TRUE(started.ok()) << started;
    return server;
  }

  static grpc::Status CallStop(const std::shared_ptr<grpc::Channel>& channel) {
    auto stub = v1::ControllerService::NewStub(channel);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    v1::StopRequest req;
    v1::StopResponse resp;
    return stub->Stop(&ctx, req, &resp);
  }

  static std::shared_ptr<grpc::Channel> Channel(const GrpcServer& server,
                                                ChannelSecurity security) {
    absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
        MakeChannel(server.address(), security);
    EXPECT_TRUE(channel.ok()) << channel.status();
    return *channel;
  }

  static TestCa* ca_;
  static TestCa* other_ca_;
  v1::ControllerService::Service service_;
};

TestCa* GrpcSecurityTest::ca_ = nullptr;
TestCa* GrpcSecurityTest::other_ca_ = nullptr;

TEST_F(GrpcSecurityTest, LoadTlsNamesTheMissingOrBadFlag) {
  ASSERT_TRUE(ca_->ok());
  TlsFiles files;
  files.cert_file = ca_->Path("service.crt");
  EXPECT_THAT(LoadTls(files, TlsRole::kServer).status().message(),
              HasSubstr("--tls_key_file: required with --tls_cert_file"));
  files = {};
  files.key_file = ca_->Path("service.key");
  EXPECT_THAT(LoadTls(files, TlsRole::kClient).status().message(),
              HasSubstr("--tls_cert_file: required with --tls_key_file"));
  files = {};
  files.ca_file = ca_->Path("ca.crt");
  EXPECT_THAT(LoadTls(files, TlsRole::kServer).status().message(),
              HasSubstr("--tls_cert_file and --tls_key_file: required with --tls_ca_file"));
  EXPECT_TRUE(LoadTls(files, TlsRole::kClient).ok());  // a client needs no certificate
  files = ServerFiles();
  files.require_client_cert = true;
  EXPECT_THAT(LoadTls(files, TlsRole::kServer).status().message(),
              HasSubstr("--tls_ca_file: required with --tls_require_client_cert"));
  files = ServerFiles();
  files.cert_file = ca_->Path("missing.crt");
  const absl::Status missing = LoadTls(files, TlsRole::kServer).status();
  EXPECT_EQ(missing.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.message(), HasSubstr("--tls_cert_file: cannot read"));
  files = ServerFiles();
  files.key_file = ca_->Path("service.crt");
  const absl::Status not_a_key = LoadTls(files, TlsRole::kServer).status();
  EXPECT_EQ(not_a_key.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(not_a_key.message(), HasSubstr("--tls_key_file: "));
  EXPECT_THAT(not_a_key.message(), HasSubstr("holds no PEM PRIVATE KEY block"));
  absl::StatusOr<TlsConfig> whole = LoadTls(ServerFiles(), TlsRole::kServer);
  ASSERT_TRUE(whole.ok()) << whole.status();
  EXPECT_TRUE(whole->server_enabled());
  EXPECT_TRUE(LoadTls({}, TlsRole::kServer).ok());  // nothing set: plaintext
  EXPECT_FALSE(LoadTls({}, TlsRole::kServer)->server_enabled());
}

TEST_F(GrpcSecurityTest, TokensWithoutTlsAreRefused) {
  ServerOptions options;  // plaintext
  GrpcServer server(options);
  server.AddService(&service_, "clasp.v1.ControllerService", ServiceTokens{{kToken}, {}});
  const absl::Status started = server.Start();
  EXPECT_EQ(started.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(started.message(), HasSubstr("bearer tokens need TLS"));
  // Nor does a client send a token in clear text.
  EXPECT_EQ(MakeChannelCredentials(ChannelSecurity{{}, kToken}).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_F(GrpcSecurityTest, GuardedMethodsNeedTheTokenOpenOnesAndHealthDoNot) {
  ASSERT_TRUE(ca_->ok());
  std::unique_ptr<GrpcServer> server = StartServer(ServerFiles());
  const TlsConfig tls = ClientTls(*ca_);

  const grpc::Status without = CallStop(Channel(*server, {tls, ""}));
  EXPECT_EQ(without.error_code(), grpc::StatusCode::UNAUTHENTICATED) << without.error_message();
  EXPECT_THAT(without.error_message(), HasSubstr("missing bearer token"));
  const std::string wrong_token = "the-wrong-token-0123456789";
  const grpc::Status wrong = CallStop(Channel(*server, {tls, wrong_token}));
  EXPECT_EQ(wrong.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(wrong.error_message(), Not(HasSubstr(wrong_token)));
  // Past the check: the base service answers UNIMPLEMENTED.
  EXPECT_EQ(CallStop(Channel(*server, {tls, kToken})).error_code(),
            grpc::StatusCode::UNIMPLEMENTED);

  auto stub = v1::ControllerService::NewStub(Channel(*server, {tls, ""}));
  grpc::ClientContext ctx;
  v1::GetJointStateRequest req;
  v1::GetJointStateResponse resp;
  EXPECT_EQ(stub->GetJointState(&ctx, req, &resp).error_code(), grpc::StatusCode::UNIMPLEMENTED);
  auto health = grpc::health::v1::Health::NewStub(Channel(*server, {tls, ""}));
  grpc::ClientContext health_ctx;
  grpc::health::v1::HealthCheckRequest health_req;
  grpc::health::v1::HealthCheckResponse health_resp;
  ASSERT_TRUE(health->Check(&health_ctx, health_req, &health_resp).ok());
  EXPECT_EQ(health_resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
}

TEST_F(GrpcSecurityTest, MalformedAuthorizationIsUnauthenticated) {
  ASSERT_TRUE(ca_->ok());
  std::unique_ptr<GrpcServer> server = StartServer(ServerFiles());
  auto stub = v1::ControllerService::NewStub(Channel(*server, {ClientTls(*ca_), ""}));
  for (const std::string& value :
       {std::string("Basic ") + kToken, std::string(kToken), std::string("Bearer ")}) {
    grpc::ClientContext ctx;
    ctx.AddMetadata("authorization", value);
    v1::StopRequest req;
    v1::StopResponse resp;
    const grpc::Status s = stub->Stop(&ctx, req, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << value;
    EXPECT_THAT(s.error_message(), Not(HasSubstr(kToken)));
  }
}

TEST_F(GrpcSecurityTest, ClientsThatCannotVerifyTheServerAreRefused) {
  ASSERT_TRUE(ca_->ok() && other_ca_->ok());
  std::unique_ptr<GrpcServer> server = StartServer(ServerFiles());
  EXPECT_EQ(CallStop(Channel(*server, {ClientTls(*other_ca_), kToken})).error_code(),
            grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(CallStop(MakeChannel(server->address())).error_code(),  // plaintext
            grpc::StatusCode::UNAVAILABLE);
}

TEST_F(GrpcSecurityTest, MutualTlsRefusesClientsWithoutACertificate) {
  ASSERT_TRUE(ca_->ok() && other_ca_->ok());
  TlsFiles files = ServerFiles();
  files.ca_file = ca_->Path("ca.crt");
  files.require_client_cert = true;
  std::unique_ptr<GrpcServer> server = StartServer(files);
  const TlsConfig without_cert = ClientTls(*ca_);
  EXPECT_EQ(CallStop(Channel(*server, {without_cert, kToken})).error_code(),
            grpc::StatusCode::UNAVAILABLE);
  // A certificate from another CA is no better.
  TlsFiles foreign;
  foreign.ca_file = ca_->Path("ca.crt");
  foreign.cert_file = other_ca_->Path("client.crt");
  foreign.key_file = other_ca_->Path("client.key");
  absl::StatusOr<TlsConfig> foreign_tls = LoadTls(foreign, TlsRole::kClient);
  ASSERT_TRUE(foreign_tls.ok()) << foreign_tls.status();
  EXPECT_EQ(CallStop(Channel(*server, {*foreign_tls, kToken})).error_code(),
            grpc::StatusCode::UNAVAILABLE);
  TlsFiles own = foreign;
  own.cert_file = ca_->Path("client.crt");
  own.key_file = ca_->Path("client.key");
  absl::StatusOr<TlsConfig> own_tls = LoadTls(own, TlsRole::kClient);
  ASSERT_TRUE(own_tls.ok()) << own_tls.status();
  EXPECT_EQ(CallStop(Channel(*server, {*own_tls, kToken})).error_code(),
            grpc::StatusCode::UNIMPLEMENTED);
}

TEST_F(GrpcSecurityTest, MakeTestCaWritesUsableTokens) {
  ASSERT_TRUE(ca_->ok());
  EXPECT_GE(FirstToken(ca_->Path("client.tokens")).size(), 40u);
  EXPECT_NE(FirstToken(ca_->Path("client.tokens")), FirstToken(ca_->Path("coordinator.token")));
  EXPECT_NE(FirstToken(ca_->Path("client.tokens")), FirstToken(other_ca_->Path("client.tokens")));
}

// The processor alone, on hand-made metadata.
TEST(TokenAuthProcessorTest, DecidesByServiceMethodAndHeader) {
  TokenAuthProcessor processor(
      {{"clasp.v1.ControllerService", ServiceTokens{{kToken}, {"GetJointState"}}},
       {"clasp.v1.JudgerService", ServiceTokens{}}});
  const std::string bearer = std::string("Bearer ") + kToken;
  auto process = [&](const std::string& path, std::vector<std::string> authorization) {
    grpc::AuthMetadataProcessor::InputMetadata md;
    if (!path.empty()) md.emplace(":path", path);
    for (const std::string& a : authorization) md.emplace("authorization", a);
    grpc::AuthMetadataProcessor::OutputMetadata consumed, response;
    const grpc::Status s = processor.Process(md, nullptr, &consumed, &response);
    if (s.ok() && !authorization.empty()) {
      EXPECT_EQ(consumed.count("authorization"), 1u) << path;
    }
    return s.error_code();
  };
  EXPECT_EQ(process("/clasp.v1.ControllerService/MoveTo", {bearer}), grpc::StatusCode::OK);
  EXPECT_EQ(process("/clasp.v1.ControllerService/MoveTo", {}), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(process("/clasp.v1.ControllerService/AnyNewMotion", {}),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(process("/clasp.v1.ControllerService/MoveTo", {bearer, bearer}),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(process("/clasp.v1.ControllerService/GetJointState", {}), grpc::StatusCode::OK);
  EXPECT_EQ(process("/clasp.v1.JudgerService/Judge", {}), grpc::StatusCode::OK);
  EXPECT_EQ(process("/grpc.health.v1.Health/Check", {}), grpc::StatusCode::OK);
  EXPECT_EQ(process("", {bearer}), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(process("nonsense", {bearer}), grpc::StatusCode::UNAUTHENTICATED);
}

}  // namespace
}  // namespace clasp
