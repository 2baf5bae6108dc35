#pragma once
// The Dynamixel bus's Prometheus metrics (docs/METRICS.md): the process-wide twins of
// BusStats (transactions, retries, bus errors by kind), published per bus call.

#include "services/common/metrics/metrics.h"
#include "services/controller/dynamixel/dxl_bus.h"

namespace clasp::dynamixel {

// Publishes what one bus call added to `stats` when it goes out of scope; one at the top
// of each public DynamixelBus call keeps the transaction loop itself free of metrics.
class BusStatsPublisher {
 public:
  explicit BusStatsPublisher(const BusStats& stats) : stats_(stats), start_(stats) {}
  ~BusStatsPublisher() {
    static const Series* series = new Series{
        metrics::GetCounter("clasp_dynamixel_transactions_total",
                            "Dynamixel Protocol 2.0 transactions (each may take several attempts)"),
        metrics::GetCounter("clasp_dynamixel_retries_total",
                            "Dynamixel transaction attempts beyond the first"),
        metrics::GetCounter("clasp_dynamixel_bus_errors_total", "Dynamixel bus errors, by kind",
                            {{"kind", "timeout"}}),
        metrics::GetCounter("clasp_dynamixel_bus_errors_total", "Dynamixel bus errors, by kind",
                            {{"kind", "crc"}})};
    series->transactions.Increment(static_cast<double>(stats_.transactions - start_.transactions));
    series->retries.Increment(static_cast<double>(stats_.retries - start_.retries));
    series->timeouts.Increment(static_cast<double>(stats_.timeouts - start_.timeouts));
    series->crc_errors.Increment(static_cast<double>(stats_.crc_errors - start_.crc_errors));
  }
  BusStatsPublisher(const BusStatsPublisher&) = delete;
  BusStatsPublisher& operator=(const BusStatsPublisher&) = delete;

 private:
  struct Series {
    metrics::Counter transactions;
    metrics::Counter retries;
    metrics::Counter timeouts;    // attempts that ran out of time
    metrics::Counter crc_errors;  // replies dropped for a bad CRC (or servo error 3)
  };
  const BusStats& stats_;
  const BusStats start_;
};

}  // namespace clasp::dynamixel
