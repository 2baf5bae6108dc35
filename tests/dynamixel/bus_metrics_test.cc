// The Dynamixel bus's Prometheus counters follow its BusStats: a servo that never answers
// costs one transaction, its retries and one timeout per attempt.

#include <string>

#include "gtest/gtest.h"
#include "services/common/metrics/metrics.h"
#include "services/controller/dynamixel/dxl_bus.h"
#include "tests/integration/prometheus_text.h"

namespace clasp::dynamixel {
namespace {

// Takes every request, never answers.
class SilentTransport : public Transport {
 public:
  absl::Status Write(std::span<const uint8_t>, absl::Duration) override { return absl::OkStatus(); }
  absl::StatusOr<size_t> Read(std::span<uint8_t>, absl::Duration timeout) override {
    absl::SleepFor(timeout);
    return 0;
  }
  void DiscardInput() override {}
  int baud() const override { return 1'000'000; }
  std::string name() const override { return "silent"; }
};

double Scraped(const std::string& name, const std::map<std::string, std::string>& labels = {}) {
  absl::StatusOr<clasp::testing::Exposition> parsed =
      clasp::testing::ParseExposition(metrics::ExpositionText());
  EXPECT_TRUE(parsed.ok()) << parsed.status();
  return parsed.ok() ? parsed->Sum(name, labels) : -1;
}

TEST(BusMetrics, CountTransactionsRetriesAndTimeoutsLikeBusStats) {
  SilentTransport silent;
  BusOptions options;
  options.max_attempts = 3;
  options.timeout_margin = absl::Milliseconds(1);
  DynamixelBus bus(&silent, options);
  EXPECT_EQ(bus.Ping(1).status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(bus.stats().transactions, 1);
  EXPECT_EQ(Scraped("clasp_dynamixel_transactions_total"), 1);
  EXPECT_EQ(Scraped("clasp_dynamixel_retries_total"), bus.stats().retries);
  EXPECT_EQ(bus.stats().retries, 2);
  EXPECT_EQ(Scraped("clasp_dynamixel_bus_errors_total", {{"kind", "timeout"}}), 3);
  EXPECT_EQ(Scraped("clasp_dynamixel_bus_errors_total", {{"kind", "crc"}}), 0);
}

}  // namespace
}  // namespace clasp::dynamixel
