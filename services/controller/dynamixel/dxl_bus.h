#pragma once
// DynamixelBus: Protocol 2.0 transactions over a Transport with bounded retries. Every call
// returns within (attempts × per-attempt timeout); nothing here can hang.

#include <cstdint>
#include <functional>
#include <span>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/controller/dynamixel/dxl_packet.h"
#include "services/controller/dynamixel/serial_port.h"

namespace clasp::dynamixel {

struct BusOptions {
  // Attempts per transaction: timeouts, CRC errors, garbled replies and servo-reported CRC
  // errors (error 3) are retried; after the last attempt the call fails UNAVAILABLE.
  int max_attempts = 3;
  // Per-attempt reply timeout, sized as ROBOTIS' DynamixelSDK sizes its packet timeout
  // (port_handler_linux.cpp setPacketTimeout: wire time + 2 × LATENCY_TIMER + 2 ms):
  //   wire time of request + replies + 2 × adapter_latency + replies × return_delay
  //   + timeout_margin.
  // adapter_latency: the USB-serial adapter's latency timer (DynamixelArm::Open reads it from
  // sysfs; 16 ms is the FTDI default, 0 for a pty). return_delay: each servo's Return Delay
  // Time (factory 250 = 500 µs; DynamixelArm sets 0 and then tells the bus). timeout_margin:
  // scheduling and the servo's own processing.
  absl::Duration adapter_latency = absl::ZeroDuration();
  absl::Duration return_delay = absl::Microseconds(500);
  absl::Duration timeout_margin = absl::Milliseconds(10);
  // Time budget to hand the request bytes to the port.
  absl::Duration write_timeout = absl::Milliseconds(50);
};

// One servo's reply: its ID, the status error byte (the alert bit may be set while the
// instruction still succeeded) and the data.
struct ServoReply {
  uint8_t id = 0;
  uint8_t error = 0;
  std::vector<uint8_t> data;
  bool alert() const { return HasAlert(error); }
};

// PING result: model number and firmware version.
struct PingReply {
  uint8_t id = 0;
  uint8_t error = 0;
  uint16_t model_number = 0;
  uint8_t firmware_version = 0;
};

// Counters since construction.
struct BusStats {
  int64_t transactions = 0;  // calls made (each may take several attempts)
  int64_t retries = 0;       // attempts beyond the first
  int64_t timeouts = 0;      // attempts that ran out of time
  int64_t crc_errors = 0;    // replies dropped for a bad CRC (or servo error 3)
  int64_t bytes_written = 0;
  int64_t bytes_read = 0;
};

class DynamixelBus {
 public:
  // Builds the request for the given (still missing) servo IDs.
  using PacketBuilder =
      std::function<absl::StatusOr<std::vector<uint8_t>>(std::span<const uint8_t> ids)>;

  // `transport` must outlive the bus.
  explicit DynamixelBus(Transport* transport, BusOptions options = {});

  // PING `id` (0-252). UNAVAILABLE if no valid reply after all attempts; a status error
  // number maps per StatusErrorToStatus (the alert bit is returned in the reply, not as an
  // error).
  absl::StatusOr<PingReply> Ping(uint8_t id);

  // READ `length` bytes at `address` from `id`. Errors as Ping; INTERNAL if the reply has
  // the wrong length.
  absl::StatusOr<ServoReply> Read(uint8_t id, uint16_t address, uint16_t length);

  // WRITE `data` at `address` to `id` and wait for its status (Status Return Level 2).
  // With `expect_status` false (broadcast, or SRL < 2) the packet is sent and not answered.
  absl::StatusOr<ServoReply> Write(uint8_t id, uint16_t address, std::span<const uint8_t> data,
                                   bool expect_status = true);

  // SYNC_READ `length` bytes at `address` from every ID in `ids` (one packet out, one status
  // packet per ID back). A retry asks only the servos whose reply is missing. Returns the
  // replies in the order of `ids`. UNAVAILABLE naming the first servo that did not answer
  // after all attempts.
  absl::StatusOr<std::vector<ServoReply>> SyncRead(uint16_t address, uint16_t length,
                                                   std::span<const uint8_t> ids);

  // SYNC_WRITE: one packet, `length` bytes at `address` per servo, no replies.
  // INVALID_ARGUMENT if a data block is not `length` bytes.
  absl::Status SyncWrite(uint16_t address, uint16_t length,
                         std::span<const std::pair<uint8_t, std::vector<uint8_t>>> data);

  // REBOOT `id` and wait for its status (sent before it restarts).
  absl::StatusOr<ServoReply> Reboot(uint8_t id);

  // Reply timeout for one attempt expecting `replies` status packets of `reply_bytes` in all
  // after sending `request_bytes` (BusOptions: the SDK's formula plus Return Delay Time).
  absl::Duration AttemptTimeout(size_t request_bytes, size_t reply_bytes, size_t replies = 1) const;

  const BusStats& stats() const { return stats_; }
  const BusOptions& options() const { return options_; }
  // The servos' Return Delay Time once known (after Connect configured it).
  void set_return_delay(absl::Duration d) { options_.return_delay = d; }
  void set_adapter_latency(absl::Duration d) { options_.adapter_latency = d; }
  Transport& transport() { return *transport_; }

 private:
  // Sends build(ids) and collects one status packet per ID, each with `data_length` data
  // bytes; each retry sends build(ids still missing). Replies are returned in `ids` order.
  absl::StatusOr<std::vector<ServoReply>> Transact(const PacketBuilder& build,
                                                   std::span<const uint8_t> ids, size_t data_length,
                                                   uint8_t instruction);
  absl::Status Send(const std::vector<uint8_t>& packet);

  Transport* transport_;
  BusOptions options_;
  PacketParser parser_;
  BusStats stats_;
};

}  // namespace clasp::dynamixel
