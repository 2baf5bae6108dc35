// Starts every service binary as its own process on a free localhost port, waits for health
// SERVING, lists its services through reflection, calls one RPC with a malformed request
// (checking the code and that the message names the field), then sends SIGTERM and
// checks for a clean exit. Also checks the binaries' handling of bad command lines.

#include <signal.h>

#include <functional>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/judger.grpc.pb.h"
#include "clasp/v1/perception.grpc.pb.h"
#include "clasp/v1/reasoner.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpc/reflection/v1alpha/reflection.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/subprocess.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::BinaryPath;
using ::clasp::testing::PickFreePort;
using ::clasp::testing::Subprocess;
using ::clasp::testing::TestChannel;
using ::clasp::testing::WaitForServing;
using ::testing::Contains;
using ::testing::HasSubstr;

std::chrono::system_clock::time_point In(absl::Duration d) {
  return std::chrono::system_clock::now() + absl::ToChronoMilliseconds(d);
}

std::vector<std::string> ReflectedServices(const std::shared_ptr<grpc::Channel>& channel) {
  using grpc::reflection::v1alpha::ServerReflection;
  auto stub = ServerReflection::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(In(absl::Seconds(5)));
  auto stream = stub->ServerReflectionInfo(&ctx);
  grpc::reflection::v1alpha::ServerReflectionRequest req;
  req.set_list_services("*");
  stream->Write(req);
  grpc::reflection::v1alpha::ServerReflectionResponse resp;
  std::vector<std::string> names;
  // One request, one response; then end the stream from this side.
  if (stream->Read(&resp)) {
    for (const auto& s : resp.list_services_response().service()) names.push_back(s.name());
  }
  stream->WritesDone();
  ctx.TryCancel();
  stream->Finish();
  return names;
}

struct ServiceCase {
  std::string binary;
  std::string service;
  // Calls one RPC with a request that is empty or malformed; returns the status.
  std::function<grpc::Status(const std::shared_ptr<grpc::Channel>&)> probe;
  grpc::StatusCode expected;
  std::string message;  // a part of the expected error message
};

template <typename Stub, typename Req, typename Resp>
grpc::Status CallUnary(const std::shared_ptr<grpc::Channel>& ch,
                       grpc::Status (Stub::*method)(grpc::ClientContext*, const Req&, Resp*)) {
  Stub stub(ch);
  grpc::ClientContext ctx;
  ctx.set_deadline(In(absl::Seconds(10)));
  Req req;
  Resp resp;
  return (stub.*method)(&ctx, req, &resp);
}

std::vector<ServiceCase> Cases() {
  using namespace v1;  // NOLINT
  // Each probe sends an empty request: the server must name what is missing.
  return {
      {"clasp-simulator", "clasp.v1.SimulatorService",
       [](auto& ch) { return CallUnary(ch, &SimulatorService::Stub::GetGroundTruth); },
       grpc::StatusCode::NOT_FOUND, "session"},
      {"clasp-controller", "clasp.v1.ControllerService",
       [](auto& ch) { return CallUnary(ch, &ControllerService::Stub::MoveTo); },
       grpc::StatusCode::INVALID_ARGUMENT, "target"},
      {"clasp-perception", "clasp.v1.PerceptionService",
       [](auto& ch) { return CallUnary(ch, &PerceptionService::Stub::Perceive); },
       grpc::StatusCode::INVALID_ARGUMENT, "frame.rgb"},
      {"clasp-reasoner", "clasp.v1.ReasonerService",
       [](auto& ch) { return CallUnary(ch, &ReasonerService::Stub::Reason); },
       grpc::StatusCode::INVALID_ARGUMENT, "scene"},
      {"clasp-judger", "clasp.v1.JudgerService",
       [](auto& ch) { return CallUnary(ch, &JudgerService::Stub::Judge); },
       grpc::StatusCode::INVALID_ARGUMENT, "before"},
      {"clasp-coordinator", "clasp.v1.CoordinatorService",
       [](auto& ch) { return CallUnary(ch, &CoordinatorService::Stub::GetTask); },
       grpc::StatusCode::INVALID_ARGUMENT, "task_id"},
  };
}

class ServiceBinaryTest : public ::testing::TestWithParam<ServiceCase> {};

TEST_P(ServiceBinaryTest, ServesHealthReflectionAnRpcAndStopsCleanly) {
  const ServiceCase& c = GetParam();
  const int port = PickFreePort();
  ASSERT_GT(port, 0);
  Subprocess proc({BinaryPath(c.binary), absl::StrCat("--port=", port)});
  ASSERT_TRUE(proc.started());
  auto channel = TestChannel(port);

  ASSERT_TRUE(WaitForServing(port, c.service, absl::Seconds(20))) << proc.Output();
  EXPECT_TRUE(WaitForServing(port, "", absl::Seconds(1)));
  const std::vector<std::string> names = ReflectedServices(channel);
  EXPECT_THAT(names, Contains(c.service));
  EXPECT_THAT(names, Contains("grpc.health.v1.Health"));

  const grpc::Status status = c.probe(channel);
  EXPECT_EQ(status.error_code(), c.expected) << status.error_message();
  EXPECT_THAT(status.error_message(), HasSubstr(c.message));

  // Close our connection first: gRPC's drain waits for connected clients to go away.
  channel.reset();
  const absl::Time t0 = absl::Now();
  proc.Signal(SIGTERM);
  const std::optional<int> code = proc.Wait(absl::Seconds(15));
  ASSERT_TRUE(code.has_value()) << "did not exit after SIGTERM\n" << proc.Output();
  EXPECT_EQ(*code, 0) << proc.Output();
  EXPECT_THAT(proc.Output(), HasSubstr("stopped"));
  // An idle connected client would hold the drain open; with none, shutdown is prompt.
  EXPECT_LT(absl::Now() - t0, absl::Seconds(3));
}

INSTANTIATE_TEST_SUITE_P(AllServices, ServiceBinaryTest, ::testing::ValuesIn(Cases()),
                         [](const auto& info) {
                           std::string n = info.param.binary.substr(6);  // drop "clasp-"
                           return n;
                         });

TEST(StackBinaryTest, HostsAllSixServices) {
  const int port = PickFreePort();
  Subprocess proc({BinaryPath("clasp-stack"), absl::StrCat("--port=", port)});
  auto channel = TestChannel(port);
  for (const ServiceCase& c : Cases()) {
    EXPECT_TRUE(WaitForServing(port, c.service, absl::Seconds(20))) << c.service;
  }
  const std::vector<std::string> names = ReflectedServices(channel);
  for (const ServiceCase& c : Cases()) EXPECT_THAT(names, Contains(c.service));
  channel.reset();
  proc.Signal(SIGINT);
  const std::optional<int> code = proc.Wait(absl::Seconds(15));
  ASSERT_TRUE(code.has_value()) << proc.Output();
  EXPECT_EQ(*code, 0) << proc.Output();
}

TEST(BadCommandLineTest, UnknownFlagFailsFastWithOneLineError) {
  Subprocess proc({BinaryPath("clasp-judger"), "--no_such_flag=1"});
  const std::optional<int> code = proc.Wait(absl::Seconds(10));
  ASSERT_TRUE(code.has_value()) << "hung on an unknown flag";
  EXPECT_NE(*code, 0);
  EXPECT_THAT(proc.Output(), HasSubstr("no_such_flag"));
}

TEST(BadCommandLineTest, PortInUseFailsWithClearError) {
  const int port = PickFreePort();
  Subprocess first({BinaryPath("clasp-reasoner"), absl::StrCat("--port=", port)});
  auto channel = TestChannel(port);
  ASSERT_TRUE(WaitForServing(port, "", absl::Seconds(20))) << first.Output();
  Subprocess second({BinaryPath("clasp-reasoner"), absl::StrCat("--port=", port)});
  const std::optional<int> code = second.Wait(absl::Seconds(10));
  ASSERT_TRUE(code.has_value()) << "second server hung on a busy port";
  EXPECT_NE(*code, 0);
  EXPECT_THAT(second.Output(), HasSubstr("cannot listen"));
}

TEST(BadCommandLineTest, UnreadableFlagFileFails) {
  Subprocess proc({BinaryPath("clasp-simulator"), "--flagfile=/nonexistent/clasp.flags"});
  const std::optional<int> code = proc.Wait(absl::Seconds(10));
  ASSERT_TRUE(code.has_value());
  EXPECT_NE(*code, 0);
  EXPECT_THAT(proc.Output(), HasSubstr("clasp.flags"));
}

TEST(HealthProbeTest, ReportsServingAndListsServices) {
  const int port = PickFreePort();
  Subprocess server({BinaryPath("clasp-judger"), absl::StrCat("--port=", port)});
  auto channel = TestChannel(port);
  ASSERT_TRUE(WaitForServing(port, "", absl::Seconds(20)));
  Subprocess probe({BinaryPath("clasp-health-probe"), absl::StrCat("--addr=127.0.0.1:", port),
                    "--list_services"});
  const std::optional<int> code = probe.Wait(absl::Seconds(10));
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 0) << probe.Output();
  EXPECT_THAT(probe.Output(), HasSubstr("SERVING"));
  EXPECT_THAT(probe.Output(), HasSubstr("clasp.v1.JudgerService"));
  // Nothing listens on a fresh port: exit code 2.
  Subprocess dead({BinaryPath("clasp-health-probe"),
                   absl::StrCat("--addr=127.0.0.1:", PickFreePort()), "--timeout=500ms"});
  const std::optional<int> dead_code = dead.Wait(absl::Seconds(10));
  ASSERT_TRUE(dead_code.has_value());
  EXPECT_EQ(*dead_code, 2);
}

}  // namespace
}  // namespace clasp
