// End to end with TLS, mutual TLS and bearer tokens on every service as its own process
// (docs/SECURITY.md): an operator with the CA, a client certificate and a token runs a task
// to SUCCEEDED; without a token, with a wrong or malformed one, trusting another CA or
// without a client certificate the coordinator refuses; and the controller moves the arm
// only for the coordinator's token. The CA is made at run time (scripts/make-test-ca).

#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "services/common/grpc/tls.h"
#include "tests/common/test_ca.h"
#include "tests/integration/coordinator_client.h"
#include "tests/integration/stack_processes.h"

namespace clasp {
namespace {

using ::clasp::testing::EventLog;
using ::clasp::testing::FirstToken;
using ::clasp::testing::RunToEnd;
using ::clasp::testing::Service;
using ::clasp::testing::StackProcesses;
using ::clasp::testing::TestCa;
using ::testing::HasSubstr;
using ::testing::Not;

// What a client presents: the CA it trusts, its certificate (none = ""), its token.
struct Client {
  const TestCa* trusted;
  std::string cert_name;  // "client" = client.crt/key of `trusted`'s directory
  std::string token;
};

std::shared_ptr<grpc::Channel> ChannelTo(int port, const Client& client) {
  TlsFiles files;
  files.ca_file = client.trusted->Path("ca.crt");
  if (!client.cert_name.empty()) {
    files.cert_file = client.trusted->Path(client.cert_name + ".crt");
    files.key_file = client.trusted->Path(client.cert_name + ".key");
  }
  absl::StatusOr<TlsConfig> tls = LoadTls(files, TlsRole::kClient);
  EXPECT_TRUE(tls.ok()) << tls.status();
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 50);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 50);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 200);
  args.SetMaxReceiveMessageSize(64 << 20);
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      MakeSecuredChannel(absl::StrCat("127.0.0.1:", port),
                         ChannelSecurity{tls.ok() ? *tls : TlsConfig{}, client.token}, args);
  EXPECT_TRUE(channel.ok()) << channel.status();
  return *channel;
}

class SecurityE2eTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ca_ = new TestCa("e2e");
    other_ca_ = new TestCa("e2e-other");
    ASSERT_TRUE(ca_->ok() && other_ca_->ok());
    client_token_ = FirstToken(ca_->Path("client.tokens"));
    coordinator_token_ = FirstToken(ca_->Path("coordinator.token"));
    // Every service: TLS with the service certificate, mutual TLS against the test CA.
    const std::vector<std::string> tls = {
        "--tls_cert_file=" + ca_->Path("service.crt"), "--tls_key_file=" + ca_->Path("service.key"),
        "--tls_ca_file=" + ca_->Path("ca.crt"), "--tls_require_client_cert"};
    StackProcesses::ExtraFlags flags;
    for (Service s : {Service::kSimulator, Service::kController, Service::kPerception,
                      Service::kReasoner, Service::kJudger, Service::kCoordinator}) {
      flags[s] = tls;
    }
    flags[Service::kCoordinator].push_back("--auth_tokens_file=" + ca_->Path("client.tokens"));
    flags[Service::kCoordinator].push_back("--controller_token_file=" +
                                           ca_->Path("coordinator.token"));
    flags[Service::kController].push_back("--auth_tokens_file=" + ca_->Path("coordinator.token"));
    stack_ = new StackProcesses(flags, [](int port) {
      return ChannelTo(port, Client{ca_, "client", client_token_});
    });
    ASSERT_TRUE(stack_->AllServing(absl::Seconds(40))) << stack_->Output();
  }
  static void TearDownTestSuite() {
    delete stack_;
    delete ca_;
    delete other_ca_;
  }

  static std::unique_ptr<v1::CoordinatorService::Stub> Coordinator(const Client& client) {
    return v1::CoordinatorService::NewStub(ChannelTo(stack_->port(Service::kCoordinator), client));
  }
  static std::unique_ptr<v1::ControllerService::Stub> Controller(const Client& client) {
    return v1::ControllerService::NewStub(ChannelTo(stack_->port(Service::kController), client));
  }

  static grpc::Status ListTasks(v1::CoordinatorService::Stub& stub) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    v1::ListTasksRequest req;
    v1::ListTasksResponse resp;
    return stub.ListTasks(&ctx, req, &resp);
  }

  static std::vector<double> JointPositions() {
    auto stub = Controller(Client{ca_, "client", ""});  // reading needs no token
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    v1::GetJointStateRequest req;
    req.set_sim_session_id("session-1");  // the coordinator's robot sim-0
    v1::GetJointStateResponse resp;
    const grpc::Status s = stub->GetJointState(&ctx, req, &resp);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return {resp.joint_state().position_rad().begin(), resp.joint_state().position_rad().end()};
  }

  static grpc::Status MoveWaist(const std::string& token, const std::vector<double>& from,
                                double delta_rad) {
    auto stub = Controller(Client{ca_, "client", token});
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    v1::MoveToRequest req;
    req.set_sim_session_id("session-1");
    for (size_t i = 0; i < from.size(); ++i) {
      req.mutable_joints()->add_position_rad(from[i] + (i == 0 ? delta_rad : 0.0));
    }
    v1::MoveToResponse resp;
    return stub->MoveTo(&ctx, req, &resp);
  }

  static TestCa* ca_;
  static TestCa* other_ca_;
  static StackProcesses* stack_;
  static std::string client_token_;
  static std::string coordinator_token_;
};

TestCa* SecurityE2eTest::ca_ = nullptr;
TestCa* SecurityE2eTest::other_ca_ = nullptr;
StackProcesses* SecurityE2eTest::stack_ = nullptr;
std::string SecurityE2eTest::client_token_;
std::string SecurityE2eTest::coordinator_token_;

TEST_F(SecurityE2eTest, AClientWithCaCertificateAndTokenRunsATask) {
  auto stub = Coordinator(Client{ca_, "client", client_token_});
  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  req.set_max_attempts(3);
  v1::ObjectPlacement* cuboid = req.mutable_robot()->mutable_sim_spec()->add_objects();
  cuboid->set_label("cuboid");
  cuboid->set_x_m(0.30);
  cuboid->set_y_m(0.05);
  cuboid->set_yaw_rad(0.4);
  std::vector<v1::TaskEvent> events;
  const std::optional<v1::Task> task = RunToEnd(*stub, req, &events);
  ASSERT_TRUE(task.has_value()) << stack_->Output();
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n" << EventLog(events);
  // Capture, perceive, reason, execute (through the controller's token check) and judge ran.
  EXPECT_GE(events.size(), 6u) << EventLog(events);
}

TEST_F(SecurityE2eTest, TheCoordinatorRefusesMissingWrongAndMalformedTokens) {
  const grpc::Status none = ListTasks(*Coordinator(Client{ca_, "client", ""}));
  EXPECT_EQ(none.error_code(), grpc::StatusCode::UNAUTHENTICATED) << none.error_message();

  const std::string wrong = "not-the-client-token-0123456789";
  const grpc::Status bad = ListTasks(*Coordinator(Client{ca_, "client", wrong}));
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::UNAUTHENTICATED) << bad.error_message();
  EXPECT_THAT(bad.error_message(), Not(HasSubstr(wrong)));
  // The coordinator's own token is for the controller, not for clients.
  EXPECT_EQ(ListTasks(*Coordinator(Client{ca_, "client", coordinator_token_})).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);

  auto stub = Coordinator(Client{ca_, "client", ""});
  grpc::ClientContext ctx;
  ctx.AddMetadata("authorization", "Token " + client_token_);
  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  v1::SubmitTaskResponse resp;
  const grpc::Status malformed = stub->SubmitTask(&ctx, req, &resp);
  EXPECT_EQ(malformed.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(malformed.error_message(), Not(HasSubstr(client_token_)));
  EXPECT_THAT(stack_->Output(), Not(HasSubstr(client_token_)));
}

TEST_F(SecurityE2eTest, HealthAnswersWithoutAToken) {
  auto health = grpc::health::v1::Health::NewStub(
      ChannelTo(stack_->port(Service::kCoordinator), Client{ca_, "client", ""}));
  grpc::ClientContext ctx;
  grpc::health::v1::HealthCheckRequest req;
  req.set_service("clasp.v1.CoordinatorService");
  grpc::health::v1::HealthCheckResponse resp;
  ASSERT_TRUE(health->Check(&ctx, req, &resp).ok());
  EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
}

TEST_F(SecurityE2eTest, ClientsTrustingAnotherCaOrWithoutCertificateAreRefused) {
  // Another CA: the client cannot verify the server (nor the server the client's cert).
  const grpc::Status other = ListTasks(*Coordinator(Client{other_ca_, "client", client_token_}));
  EXPECT_EQ(other.error_code(), grpc::StatusCode::UNAVAILABLE) << other.error_message();
  // Mutual TLS: the right CA and token, but no client certificate.
  const grpc::Status no_cert = ListTasks(*Coordinator(Client{ca_, "", client_token_}));
  EXPECT_EQ(no_cert.error_code(), grpc::StatusCode::UNAVAILABLE) << no_cert.error_message();
}

TEST_F(SecurityE2eTest, TheControllerMovesOnlyForTheCoordinatorsToken) {
  const std::vector<double> before = JointPositions();
  ASSERT_EQ(before.size(), 6u);
  for (const std::string& token : {std::string(""), client_token_}) {
    const grpc::Status s = MoveWaist(token, before, 0.3);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
  }
  {
    auto stub = Controller(Client{ca_, "client", ""});
    grpc::ClientContext ctx;
    v1::StopRequest req;
    req.set_sim_session_id("session-1");
    v1::StopResponse resp;
    EXPECT_EQ(stub->Stop(&ctx, req, &resp).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  }
  const std::vector<double> after_refused = JointPositions();
  ASSERT_EQ(after_refused.size(), 6u);
  for (size_t i = 0; i < 6; ++i) EXPECT_NEAR(after_refused[i], before[i], 1e-6) << "joint " << i;

  // The coordinator's credential moves it: the refusals above were the token's doing.
  const grpc::Status moved = MoveWaist(coordinator_token_, before, 0.3);
  ASSERT_TRUE(moved.ok()) << moved.error_code() << " " << moved.error_message();
  EXPECT_NEAR(JointPositions()[0], before[0] + 0.3, 0.05);
}

}  // namespace
}  // namespace clasp
