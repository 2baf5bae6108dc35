#include "services/controller/dynamixel/dxl_bus.h"

#include <algorithm>
#include <array>
#include <map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/status_macros.h"
#include "services/controller/dynamixel/bus_metrics.h"

namespace clasp::dynamixel {
namespace {

// A status packet with `data` bytes: header 7 + INST + ERR + data + CRC 2 (ignoring the
// rare stuffing bytes).
size_t StatusPacketSize(size_t data) { return kHeaderSize + 2 + data + 2; }

// A builder that always sends the same packet (single-servo instructions).
DynamixelBus::PacketBuilder Fixed(absl::StatusOr<std::vector<uint8_t>> packet) {
  return [packet = std::move(packet)](std::span<const uint8_t>) { return packet; };
}

}  // namespace

DynamixelBus::DynamixelBus(Transport* transport, BusOptions options)
    : transport_(transport), options_(options) {
  if (options_.max_attempts < 1) options_.max_attempts = 1;
}

absl::Duration DynamixelBus::AttemptTimeout(size_t request_bytes, size_t reply_bytes,
                                            size_t replies) const {
  return TransmitTime(request_bytes + reply_bytes, transport_->baud()) +
         2 * options_.adapter_latency + static_cast<int64_t>(replies) * options_.return_delay +
         options_.timeout_margin;
}

absl::Status DynamixelBus::Send(const std::vector<uint8_t>& packet) {
  RETURN_IF_ERROR(transport_->Write(packet, options_.write_timeout));
  stats_.bytes_written += static_cast<int64_t>(packet.size());
  return absl::OkStatus();
}

absl::StatusOr<std::vector<ServoReply>> DynamixelBus::Transact(const PacketBuilder& build,
                                                               std::span<const uint8_t> ids,
                                                               size_t data_length,
                                                               uint8_t instruction) {
  ++stats_.transactions;
  const std::string what = InstructionName(instruction);
  std::map<uint8_t, ServoReply> got;
  std::string last_error;
  std::array<uint8_t, 512> buffer;
  for (int attempt = 1; attempt <= options_.max_attempts; ++attempt) {
    if (attempt > 1) ++stats_.retries;
    // Ask again only the servos whose reply is still missing.
    std::vector<uint8_t> missing;
    for (uint8_t id : ids) {
      if (!got.contains(id)) missing.push_back(id);
    }
    ASSIGN_OR_RETURN(const std::vector<uint8_t> packet, build(missing));
    const absl::Duration timeout = AttemptTimeout(
        packet.size(), missing.size() * StatusPacketSize(data_length), missing.size());
    // Stale bytes from an earlier, late reply must not be taken for this one's.
    transport_->DiscardInput();
    parser_.Clear();
    RETURN_IF_ERROR(Send(packet));

    const absl::Time deadline = absl::Now() + timeout;
    size_t received = 0;
    while (received < missing.size()) {
      // Take every complete packet already buffered.
      while (received < missing.size()) {
        auto next = parser_.Next();
        if (!next.has_value()) break;
        if (!next->ok()) {
          ++stats_.crc_errors;
          last_error = absl::StrCat(what, " reply corrupted: ", next->status().message());
          continue;
        }
        const RawPacket& p = **next;
        // Ignore what is not a status packet for us (an echo of our own request, a stray).
        if (p.instruction != static_cast<uint8_t>(Instruction::kStatus) || p.params.empty() ||
            std::find(missing.begin(), missing.end(), p.id) == missing.end() ||
            got.contains(p.id)) {
          continue;
        }
        ServoReply reply{p.id, StatusPacketError(p), {}};
        const auto data = StatusPacketData(p);
        reply.data.assign(data.begin(), data.end());
        if (ErrorNumber(reply.error) == 3) {
          // The servo saw our request corrupted: ask it again.
          ++stats_.crc_errors;
          last_error = std::string(StatusErrorToStatus(reply.error, reply.id).message());
          continue;
        }
        if (ErrorNumber(reply.error) != 0) {
          const absl::Status e = StatusErrorToStatus(reply.error, reply.id);
          return absl::Status(e.code(), absl::StrCat(what, " rejected: ", e.message()));
        }
        if (reply.data.size() != data_length) {
          return absl::InternalError(
              absl::StrCat(what, " reply from servo ", static_cast<int>(reply.id), " has ",
                           reply.data.size(), " data bytes, expected ", data_length));
        }
        got[reply.id] = std::move(reply);
        ++received;
      }
      if (received == missing.size()) break;
      const absl::Duration left = deadline - absl::Now();
      if (left <= absl::ZeroDuration()) {
        ++stats_.timeouts;
        uint8_t first_missing = 0;
        for (uint8_t id : missing) {
          if (!got.contains(id)) {
            first_missing = id;
            break;
          }
        }
        last_error = absl::StrFormat(
            "no reply from servo %d to %s within %.1f ms (%d of %d replies%s)", first_missing, what,
            absl::ToDoubleMilliseconds(timeout), received, missing.size(),
            last_error.empty() ? "" : absl::StrCat("; last error: ", last_error));
        break;
      }
      ASSIGN_OR_RETURN(const size_t n, transport_->Read(buffer, left));
      stats_.bytes_read += static_cast<int64_t>(n);
      parser_.Feed(std::span<const uint8_t>(buffer.data(), n));
    }
    if (got.size() == ids.size()) {
      std::vector<ServoReply> replies;
      replies.reserve(ids.size());
      for (uint8_t id : ids) replies.push_back(std::move(got[id]));
      return replies;
    }
  }
  return absl::UnavailableError(absl::StrCat(last_error, " [after ", options_.max_attempts,
                                             " attempts on ", transport_->name(), "]"));
}

absl::StatusOr<PingReply> DynamixelBus::Ping(uint8_t id) {
  const BusStatsPublisher published(stats_);
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(Fixed(EncodeInstruction(id, Instruction::kPing, {})), ids, 3,
                            static_cast<uint8_t>(Instruction::kPing)));
  const ServoReply& r = replies[0];
  return PingReply{r.id, r.error, ReadLe16(r.data, 0), r.data[2]};
}

absl::StatusOr<ServoReply> DynamixelBus::Read(uint8_t id, uint16_t address, uint16_t length) {
  const BusStatsPublisher published(stats_);
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(
      std::vector<ServoReply> replies,
      Transact(Fixed(EncodeInstruction(id, Instruction::kRead, ReadParams(address, length))), ids,
               length, static_cast<uint8_t>(Instruction::kRead)));
  return std::move(replies[0]);
}

absl::StatusOr<ServoReply> DynamixelBus::Write(uint8_t id, uint16_t address,
                                               std::span<const uint8_t> data, bool expect_status) {
  const BusStatsPublisher published(stats_);
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(id, Instruction::kWrite, WriteParams(address, data)));
  if (!expect_status || id == kBroadcastId) {
    ++stats_.transactions;
    RETURN_IF_ERROR(Send(packet));
    return ServoReply{id, 0, {}};
  }
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(Fixed(packet), ids, 0, static_cast<uint8_t>(Instruction::kWrite)));
  return std::move(replies[0]);
}

absl::StatusOr<std::vector<ServoReply>> DynamixelBus::SyncRead(uint16_t address, uint16_t length,
                                                               std::span<const uint8_t> ids) {
  const BusStatsPublisher published(stats_);
  if (ids.empty()) return std::vector<ServoReply>{};
  const PacketBuilder build = [address, length](std::span<const uint8_t> missing) {
    return EncodeInstruction(kBroadcastId, Instruction::kSyncRead,
                             SyncReadParams(address, length, missing));
  };
  return Transact(build, ids, length, static_cast<uint8_t>(Instruction::kSyncRead));
}

absl::Status DynamixelBus::SyncWrite(
    uint16_t address, uint16_t length,
    std::span<const std::pair<uint8_t, std::vector<uint8_t>>> data) {
  const BusStatsPublisher published(stats_);
  ASSIGN_OR_RETURN(const std::vector<uint8_t> params, SyncWriteParams(address, length, data));
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(kBroadcastId, Instruction::kSyncWrite, params));
  ++stats_.transactions;
  return Send(packet);
}

absl::StatusOr<ServoReply> DynamixelBus::Reboot(uint8_t id) {
  const BusStatsPublisher published(stats_);
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(Fixed(EncodeInstruction(id, Instruction::kReboot, {})), ids, 0,
                            static_cast<uint8_t>(Instruction::kReboot)));
  return std::move(replies[0]);
}

}  // namespace clasp::dynamixel
