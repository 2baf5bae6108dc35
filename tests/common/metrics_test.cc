// clasp_metrics and the gRPC metrics interceptor in one process: the exposition is valid
// Prometheus text, bad metric names cannot throw, method labels stay a fixed set, an
// in-process server counts its RPCs by method and code, and the exposer serves /metrics.

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <string>

#include "clasp/v1/judger.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "services/common/grpc/metrics_interceptor.h"
#include "services/common/grpc/server.h"
#include "services/common/metrics/metrics.h"
#include "services/judger/grpc/judger_service.h"
#include "tests/integration/prometheus_text.h"
#include "tests/status_matchers.h"
#include "tests/test_server_options.h"

namespace clasp {
namespace {

using ::clasp::testing::ParseExposition;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

TEST(MetricsTest, ExpositionIsValidTextFormatWithEscapedLabels) {
  metrics::GetCounter("clasp_test_events_total", "Test events", {{"kind", "a\"b\\c"}}).Increment(2);
  metrics::GetGauge("clasp_test_depth", "Test depth").Set(-3.5);
  const metrics::Histogram h =
      metrics::GetHistogram("clasp_test_seconds", "Test latency", {0.1, 1.0}, {{"stage", "x"}});
  h.Observe(0.05);
  h.Observe(0.5);
  h.Observe(5.0);

  absl::StatusOr<testing::Exposition> parsed = ParseExposition(metrics::ExpositionText());
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->Sum("clasp_test_events_total", {{"kind", "a\"b\\c"}}), 2);
  EXPECT_EQ(parsed->Sum("clasp_test_depth"), -3.5);
  EXPECT_EQ(parsed->types.at("clasp_test_seconds"), "histogram");
  EXPECT_EQ(parsed->Sum("clasp_test_seconds_bucket", {{"stage", "x"}, {"le", "0.1"}}), 1);
  EXPECT_EQ(parsed->Sum("clasp_test_seconds_bucket", {{"stage", "x"}, {"le", "1"}}), 2);
  EXPECT_EQ(parsed->Sum("clasp_test_seconds_bucket", {{"stage", "x"}, {"le", "+Inf"}}), 3);
  EXPECT_EQ(parsed->Sum("clasp_test_seconds_count", {{"stage", "x"}}), 3);
  EXPECT_DOUBLE_EQ(parsed->Sum("clasp_test_seconds_sum", {{"stage", "x"}}), 5.55);
}

TEST(MetricsTest, TheParserRejectsWhatPrometheusWould) {
  EXPECT_FALSE(ParseExposition("x_total 1\n").ok());  // no TYPE
  EXPECT_FALSE(ParseExposition("# TYPE x counter\nx{a=\"1\" 1\n").ok());
  EXPECT_FALSE(ParseExposition("# TYPE x counter\nx{1a=\"1\"} 1\n").ok());
  EXPECT_FALSE(ParseExposition("# TYPE x counter\nx one\n").ok());
  EXPECT_FALSE(ParseExposition("# TYPE x counter\nx 1").ok());  // no final newline
  EXPECT_FALSE(ParseExposition("# TYPE x counter\n# TYPE x gauge\nx 1\n").ok());
  EXPECT_TRUE(ParseExposition("# HELP x h\n# TYPE x gauge\nx{a=\"q\\\"\"} -Inf 17\n").ok());
}

TEST(MetricsTest, BadNamesAndTypeClashesGiveHandlesThatDoNothing) {
  metrics::GetCounter("9 not a name", "bad").Increment();
  metrics::GetCounter("clasp_test_ok_total", "ok", {{"bad label", "v"}}).Increment();
  metrics::GetGauge("clasp_test_clash", "a gauge").Set(1);
  metrics::GetCounter("clasp_test_clash", "now a counter").Increment();  // logged, ignored
  metrics::Counter().Increment();
  metrics::Histogram().Observe(1.0);
  absl::StatusOr<testing::Exposition> parsed = ParseExposition(metrics::ExpositionText());
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->types.at("clasp_test_clash"), "gauge");
  EXPECT_EQ(parsed->Sum("clasp_test_clash"), 1);
}

TEST(MetricsTest, MethodLabelsAreKnownMethodsOrUnknown) {
  EXPECT_EQ(MethodLabel("/clasp.v1.JudgerService/Judge"), "/clasp.v1.JudgerService/Judge");
  EXPECT_EQ(MethodLabel("/grpc.health.v1.Health/Check"), "/grpc.health.v1.Health/Check");
  EXPECT_EQ(MethodLabel("/clasp.v1.JudgerService/Nope"), "unknown");
  EXPECT_EQ(MethodLabel("/no.such.Service/Judge"), "unknown");
  EXPECT_EQ(MethodLabel("clasp.v1.JudgerService/Judge"), "unknown");
  EXPECT_EQ(MethodLabel("/"), "unknown");
  EXPECT_EQ(MethodLabel(""), "unknown");
}

double Handled(const std::string& code) {
  absl::StatusOr<testing::Exposition> parsed = ParseExposition(metrics::ExpositionText());
  EXPECT_TRUE(parsed.ok()) << parsed.status();
  return parsed.ok() ? parsed->Sum("clasp_grpc_server_handled_total",
                                   {{"method", "/clasp.v1.JudgerService/Judge"}, {"code", code}})
                     : -1;
}

TEST(MetricsTest, AServerCountsItsRpcsByMethodAndCode) {
  judger::JudgerServiceImpl judger;
  GrpcServer server(clasp::testing::TestServerOptions());
  server.AddService(&judger, "clasp.v1.JudgerService");
  ASSERT_TRUE(server.Start().ok());
  auto stub = v1::JudgerService::NewStub(MakeChannel(server.address()));
  const double before = Handled("INVALID_ARGUMENT");
  for (int i = 0; i < 2; ++i) {
    grpc::ClientContext ctx;
    v1::JudgeResponse resp;
    EXPECT_EQ(stub->Judge(&ctx, v1::JudgeRequest(), &resp).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  // The status is counted as it is sent, so by the time the client has it.
  EXPECT_EQ(Handled("INVALID_ARGUMENT") - before, 2);
  EXPECT_EQ(Handled("OK"), 0);
}

TEST(MetricsTest, TheExposerServesMetricsOnce) {
  EXPECT_THAT(metrics::StartExposer("127.0.0.1", 70000),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("70000")));
  // A port held by another socket: UNAVAILABLE naming it.
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  ASSERT_EQ(listen(fd, 1), 0);
  socklen_t len = sizeof(addr);
  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int taken = ntohs(addr.sin_port);
  EXPECT_THAT(metrics::StartExposer("127.0.0.1", taken),
              StatusIs(absl::StatusCode::kUnavailable, HasSubstr(std::to_string(taken))));
  close(fd);
  EXPECT_EQ(metrics::ExposerPort(), 0);

  absl::StatusOr<int> port = metrics::StartExposer("127.0.0.1", 0);
  ASSERT_TRUE(port.ok()) << port.status();
  EXPECT_GT(*port, 0);
  EXPECT_EQ(metrics::ExposerPort(), *port);
  EXPECT_THAT(metrics::StartExposer("127.0.0.1", 0),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("already")));
  metrics::GetCounter("clasp_test_served_total", "Served").Increment(7);
  absl::StatusOr<std::string> body = clasp::testing::HttpGetMetrics(*port);
  ASSERT_TRUE(body.ok()) << body.status();
  absl::StatusOr<testing::Exposition> parsed = ParseExposition(*body);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->Sum("clasp_test_served_total"), 7);
}

}  // namespace
}  // namespace clasp
