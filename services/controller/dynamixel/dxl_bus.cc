#include "services/controller/dynamixel/dxl_bus.h"

#include <array>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/status_macros.h"

namespace clasp::dynamixel {
namespace {

// A status packet with `data` bytes: header 7 + INST + ERR + data + CRC 2 (ignoring the
// rare stuffing bytes).
size_t StatusPacketSize(size_t data) { return kHeaderSize + 2 + data + 2; }

}  // namespace

DynamixelBus::DynamixelBus(Transport* transport, BusOptions options)
    : transport_(transport), options_(options) {
  if (options_.max_attempts < 1) options_.max_attempts = 1;
}

absl::Duration DynamixelBus::AttemptTimeout(size_t request_bytes, size_t reply_bytes) const {
  return TransmitTime(request_bytes + reply_bytes, transport_->baud()) + options_.timeout_margin;
}

absl::Status DynamixelBus::Send(const std::vector<uint8_t>& packet) {
  RETURN_IF_ERROR(transport_->Write(packet, options_.write_timeout));
  stats_.bytes_written += static_cast<int64_t>(packet.size());
  return absl::OkStatus();
}

absl::StatusOr<std::vector<ServoReply>> DynamixelBus::Transact(const std::vector<uint8_t>& packet,
                                                               std::span<const uint8_t> ids,
                                                               size_t data_length,
                                                               uint8_t instruction) {
  ++stats_.transactions;
  const std::string what = InstructionName(instruction);
  const absl::Duration timeout =
      AttemptTimeout(packet.size(), ids.size() * StatusPacketSize(data_length));
  absl::Status last_error;
  std::array<uint8_t, 512> buffer;
  for (int attempt = 1; attempt <= options_.max_attempts; ++attempt) {
    if (attempt > 1) ++stats_.retries;
    // Stale bytes from an earlier, late reply must not be taken for this one's.
    transport_->DiscardInput();
    parser_.Clear();
    RETURN_IF_ERROR(Send(packet));

    std::vector<ServoReply> replies;
    const absl::Time deadline = absl::Now() + timeout;
    bool retry = false;
    while (replies.size() < ids.size() && !retry) {
      // Take every complete packet already buffered.
      while (replies.size() < ids.size()) {
        auto next = parser_.Next();
        if (!next.has_value()) break;
        if (!next->ok()) {
          ++stats_.crc_errors;
          last_error = absl::UnavailableError(absl::StrCat(
              what, " reply from servo ", static_cast<int>(ids[replies.size()]), " corrupted: ",
              next->status().message()));
          retry = true;
          break;
        }
        const RawPacket& p = **next;
        // Ignore anything that is not a status packet (an echo of our own request).
        if (p.instruction != static_cast<uint8_t>(Instruction::kStatus)) continue;
        const uint8_t expected_id = ids[replies.size()];
        if (p.id != expected_id || p.params.empty()) {
          last_error = absl::UnavailableError(absl::StrCat(
              what, ": expected a status from servo ", static_cast<int>(expected_id), ", got one from ",
              static_cast<int>(p.id)));
          retry = true;
          break;
        }
        ServoReply reply{p.id, StatusPacketError(p), {}};
        const auto data = StatusPacketData(p);
        reply.data.assign(data.begin(), data.end());
        if (ErrorNumber(reply.error) == 3) {
          // The servo saw our request corrupted: resend.
          ++stats_.crc_errors;
          last_error = StatusErrorToStatus(reply.error, reply.id);
          retry = true;
          break;
        }
        if (ErrorNumber(reply.error) != 0) {
          return absl::Status(StatusErrorToStatus(reply.error, reply.id).code(),
                              absl::StrCat(what, " rejected: ",
                                           StatusErrorToStatus(reply.error, reply.id).message()));
        }
        if (reply.data.size() != data_length) {
          return absl::InternalError(absl::StrCat(what, " reply from servo ", static_cast<int>(reply.id), " has ",
                                                  reply.data.size(), " data bytes, expected ",
                                                  data_length));
        }
        replies.push_back(std::move(reply));
      }
      if (retry || replies.size() == ids.size()) break;
      const absl::Duration left = deadline - absl::Now();
      if (left <= absl::ZeroDuration()) {
        ++stats_.timeouts;
        last_error = absl::UnavailableError(absl::StrFormat(
            "no reply from servo %d to %s within %.1f ms (%d of %d replies, %d bytes pending)",
            ids[replies.size()], what, absl::ToDoubleMilliseconds(timeout), replies.size(),
            ids.size(), parser_.buffered_bytes()));
        break;
      }
      ASSIGN_OR_RETURN(const size_t n, transport_->Read(buffer, left));
      stats_.bytes_read += static_cast<int64_t>(n);
      parser_.Feed(std::span<const uint8_t>(buffer.data(), n));
    }
    if (replies.size() == ids.size()) return replies;
  }
  return absl::UnavailableError(absl::StrCat(last_error.message(), " [after ",
                                             options_.max_attempts, " attempts on ",
                                             transport_->name(), "]"));
}

absl::StatusOr<PingReply> DynamixelBus::Ping(uint8_t id) {
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(id, Instruction::kPing, {}));
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(packet, ids, 3, static_cast<uint8_t>(Instruction::kPing)));
  const ServoReply& r = replies[0];
  return PingReply{r.id, r.error, ReadLe16(r.data, 0), r.data[2]};
}

absl::StatusOr<ServoReply> DynamixelBus::Read(uint8_t id, uint16_t address, uint16_t length) {
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(id, Instruction::kRead, ReadParams(address, length)));
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(packet, ids, length, static_cast<uint8_t>(Instruction::kRead)));
  return std::move(replies[0]);
}

absl::StatusOr<ServoReply> DynamixelBus::Write(uint8_t id, uint16_t address,
                                               std::span<const uint8_t> data, bool expect_status) {
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(id, Instruction::kWrite, WriteParams(address, data)));
  if (!expect_status || id == kBroadcastId) {
    ++stats_.transactions;
    RETURN_IF_ERROR(Send(packet));
    return ServoReply{id, 0, {}};
  }
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(packet, ids, 0, static_cast<uint8_t>(Instruction::kWrite)));
  return std::move(replies[0]);
}

absl::StatusOr<std::vector<ServoReply>> DynamixelBus::SyncRead(uint16_t address, uint16_t length,
                                                               std::span<const uint8_t> ids) {
  if (ids.empty()) return std::vector<ServoReply>{};
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(kBroadcastId, Instruction::kSyncRead,
                                     SyncReadParams(address, length, ids)));
  return Transact(packet, ids, length, static_cast<uint8_t>(Instruction::kSyncRead));
}

absl::Status DynamixelBus::SyncWrite(
    uint16_t address, uint16_t length,
    std::span<const std::pair<uint8_t, std::vector<uint8_t>>> data) {
  ASSIGN_OR_RETURN(const std::vector<uint8_t> params, SyncWriteParams(address, length, data));
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(kBroadcastId, Instruction::kSyncWrite, params));
  ++stats_.transactions;
  return Send(packet);
}

absl::StatusOr<ServoReply> DynamixelBus::Reboot(uint8_t id) {
  ASSIGN_OR_RETURN(const std::vector<uint8_t> packet,
                   EncodeInstruction(id, Instruction::kReboot, {}));
  const std::array<uint8_t, 1> ids = {id};
  ASSIGN_OR_RETURN(std::vector<ServoReply> replies,
                   Transact(packet, ids, 0, static_cast<uint8_t>(Instruction::kReboot)));
  return std::move(replies[0]);
}

}  // namespace clasp::dynamixel
