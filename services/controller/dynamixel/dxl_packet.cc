#include "services/controller/dynamixel/dxl_packet.h"

#include <algorithm>
#include <array>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace clasp::dynamixel {
namespace {

constexpr std::array<uint8_t, 4> kHeader = {0xFF, 0xFF, 0xFD, 0x00};

// The CRC table of polynomial 0x8005 (MSB first), built once at compile time.
constexpr std::array<uint16_t, 256> MakeCrcTable() {
  std::array<uint16_t, 256> table{};
  for (int i = 0; i < 256; ++i) {
    uint16_t crc = static_cast<uint16_t>(i << 8);
    for (int bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x8005)
                           : static_cast<uint16_t>(crc << 1);
    }
    table[i] = crc;
  }
  return table;
}
constexpr std::array<uint16_t, 256> kCrcTable = MakeCrcTable();

bool IsStuffRun(std::span<const uint8_t> bytes, size_t i) {
  return i >= 2 && bytes[i - 2] == 0xFF && bytes[i - 1] == 0xFF && bytes[i] == 0xFD;
}

}  // namespace

std::string InstructionName(uint8_t instruction) {
  switch (static_cast<Instruction>(instruction)) {
    case Instruction::kPing:
      return "PING";
    case Instruction::kRead:
      return "READ";
    case Instruction::kWrite:
      return "WRITE";
    case Instruction::kRegWrite:
      return "REG_WRITE";
    case Instruction::kAction:
      return "ACTION";
    case Instruction::kFactoryReset:
      return "FACTORY_RESET";
    case Instruction::kReboot:
      return "REBOOT";
    case Instruction::kClear:
      return "CLEAR";
    case Instruction::kStatus:
      return "STATUS";
    case Instruction::kSyncRead:
      return "SYNC_READ";
    case Instruction::kSyncWrite:
      return "SYNC_WRITE";
    case Instruction::kFastSyncRead:
      return "FAST_SYNC_READ";
    case Instruction::kBulkRead:
      return "BULK_READ";
    case Instruction::kBulkWrite:
      return "BULK_WRITE";
  }
  return absl::StrFormat("0x%02X", instruction);
}

uint16_t Crc16(std::span<const uint8_t> bytes, uint16_t crc) {
  for (uint8_t b : bytes) {
    crc = static_cast<uint16_t>((crc << 8) ^ kCrcTable[((crc >> 8) ^ b) & 0xFF]);
  }
  return crc;
}

std::vector<uint8_t> StuffBytes(std::span<const uint8_t> bytes) {
  std::vector<uint8_t> out;
  out.reserve(bytes.size() + bytes.size() / 3 + 1);
  for (size_t i = 0; i < bytes.size(); ++i) {
    out.push_back(bytes[i]);
    if (IsStuffRun(bytes, i)) out.push_back(0xFD);
  }
  return out;
}

absl::StatusOr<std::vector<uint8_t>> UnstuffBytes(std::span<const uint8_t> bytes) {
  std::vector<uint8_t> out;
  out.reserve(bytes.size());
  for (size_t i = 0; i < bytes.size(); ++i) {
    out.push_back(bytes[i]);
    if (IsStuffRun(bytes, i)) {
      // The run FF FF FD must be followed by the stuffing byte FD, which is dropped.
      if (i + 1 >= bytes.size() || bytes[i + 1] != 0xFD) {
        return absl::DataLossError(
            absl::StrCat("byte stuffing missing after FF FF FD at offset ", i));
      }
      ++i;
    }
  }
  return out;
}

absl::StatusOr<std::vector<uint8_t>> EncodePacket(const RawPacket& packet) {
  if (packet.id == 0xFF || packet.id == 0xFD) {
    return absl::InvalidArgumentError(
        absl::StrCat("packet id ", static_cast<int>(packet.id), " is reserved"));
  }
  std::vector<uint8_t> body;
  body.reserve(packet.params.size() + 1);
  body.push_back(packet.instruction);
  body.insert(body.end(), packet.params.begin(), packet.params.end());
  const std::vector<uint8_t> stuffed = StuffBytes(body);
  const size_t length = stuffed.size() + 2;
  if (length > 0xFFFF) {
    return absl::InvalidArgumentError(absl::StrCat("packet LEN ", length, " exceeds 65535"));
  }
  std::vector<uint8_t> out(kHeader.begin(), kHeader.end());
  out.reserve(kHeader.size() + 3 + length);
  out.push_back(packet.id);
  AppendLe16(out, static_cast<uint16_t>(length));
  out.insert(out.end(), stuffed.begin(), stuffed.end());
  AppendLe16(out, Crc16(out));
  return out;
}

absl::StatusOr<std::vector<uint8_t>> EncodeInstruction(uint8_t id, Instruction instruction,
                                                       std::span<const uint8_t> params) {
  return EncodePacket(RawPacket{id, static_cast<uint8_t>(instruction),
                                std::vector<uint8_t>(params.begin(), params.end())});
}

absl::StatusOr<std::vector<uint8_t>> EncodeStatus(uint8_t id, uint8_t error,
                                                  std::span<const uint8_t> data) {
  RawPacket packet{id, static_cast<uint8_t>(Instruction::kStatus), {}};
  packet.params.reserve(data.size() + 1);
  packet.params.push_back(error);
  packet.params.insert(packet.params.end(), data.begin(), data.end());
  return EncodePacket(packet);
}

std::vector<uint8_t> ReadParams(uint16_t address, uint16_t length) {
  std::vector<uint8_t> p;
  AppendLe16(p, address);
  AppendLe16(p, length);
  return p;
}

std::vector<uint8_t> WriteParams(uint16_t address, std::span<const uint8_t> data) {
  std::vector<uint8_t> p;
  p.reserve(2 + data.size());
  AppendLe16(p, address);
  p.insert(p.end(), data.begin(), data.end());
  return p;
}

std::vector<uint8_t> SyncReadParams(uint16_t address, uint16_t length,
                                    std::span<const uint8_t> ids) {
  std::vector<uint8_t> p = ReadParams(address, length);
  p.insert(p.end(), ids.begin(), ids.end());
  return p;
}

absl::StatusOr<std::vector<uint8_t>> SyncWriteParams(
    uint16_t address, uint16_t length,
    std::span<const std::pair<uint8_t, std::vector<uint8_t>>> data) {
  std::vector<uint8_t> p = ReadParams(address, length);
  std::set<uint8_t> seen;
  for (const auto& [id, bytes] : data) {
    if (bytes.size() != length) {
      return absl::InvalidArgumentError(absl::StrCat("sync write data for servo ",
                                                     static_cast<int>(id), " has ", bytes.size(),
                                                     " bytes, expected ", length));
    }
    if (!seen.insert(id).second) {
      return absl::InvalidArgumentError(
          absl::StrCat("sync write lists servo ", static_cast<int>(id), " twice"));
    }
    p.push_back(id);
    p.insert(p.end(), bytes.begin(), bytes.end());
  }
  return p;
}

uint8_t StatusPacketError(const RawPacket& status) {
  return status.params.empty() ? 0 : status.params[0];
}

std::span<const uint8_t> StatusPacketData(const RawPacket& status) {
  if (status.params.empty()) return {};
  return std::span<const uint8_t>(status.params).subspan(1);
}

absl::Status StatusErrorToStatus(uint8_t error, uint8_t id) {
  if (error == 0) return absl::OkStatus();
  const std::string alert = HasAlert(error) ? " (hardware error alert set)" : "";
  const std::string who = absl::StrCat("servo ", static_cast<int>(id), ": ");
  switch (ErrorNumber(error)) {
    case 0:
      return absl::FailedPreconditionError(
          absl::StrCat(who, "hardware error alert (read Hardware Error Status, address 70)"));
    case 1:
      return absl::InternalError(absl::StrCat(who, "result fail (error 1)", alert));
    case 2:
      return absl::InvalidArgumentError(absl::StrCat(who, "instruction error (error 2)", alert));
    case 3:
      return absl::UnavailableError(absl::StrCat(who, "servo saw a CRC error (error 3)", alert));
    case 4:
      return absl::OutOfRangeError(absl::StrCat(who, "data range error (error 4)", alert));
    case 5:
      return absl::InvalidArgumentError(absl::StrCat(who, "data length error (error 5)", alert));
    case 6:
      return absl::OutOfRangeError(absl::StrCat(who, "data limit error (error 6)", alert));
    case 7:
      return absl::FailedPreconditionError(absl::StrCat(
          who, "access error (error 7: read-only field, or EEPROM with torque on)", alert));
    default:
      return absl::InternalError(
          absl::StrCat(who, "unknown error number ", ErrorNumber(error), alert));
  }
}

void AppendLe16(std::vector<uint8_t>& out, uint16_t value) {
  out.push_back(static_cast<uint8_t>(value & 0xFF));
  out.push_back(static_cast<uint8_t>(value >> 8));
}

void AppendLe32(std::vector<uint8_t>& out, uint32_t value) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<uint8_t>((value >> (8 * i)) & 0xFF));
}

uint16_t ReadLe16(std::span<const uint8_t> bytes, size_t offset) {
  return static_cast<uint16_t>(bytes[offset] | (bytes[offset + 1] << 8));
}

uint32_t ReadLe32(std::span<const uint8_t> bytes, size_t offset) {
  return static_cast<uint32_t>(bytes[offset]) | (static_cast<uint32_t>(bytes[offset + 1]) << 8) |
         (static_cast<uint32_t>(bytes[offset + 2]) << 16) |
         (static_cast<uint32_t>(bytes[offset + 3]) << 24);
}

void PacketParser::Feed(std::span<const uint8_t> bytes) {
  buffer_.insert(buffer_.end(), bytes.begin(), bytes.end());
}

void PacketParser::Discard(size_t n) {
  n = std::min(n, buffer_.size());
  buffer_.erase(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(n));
  discarded_bytes_ += n;
}

std::optional<absl::StatusOr<RawPacket>> PacketParser::Next() {
  while (true) {
    // Skip to the first header; keep a partial header at the end of the buffer.
    auto it = std::search(buffer_.begin(), buffer_.end(), kHeader.begin(), kHeader.end());
    if (it == buffer_.end()) {
      size_t keep = 0;
      for (size_t k = std::min<size_t>(3, buffer_.size()); k > 0; --k) {
        if (std::equal(buffer_.end() - static_cast<std::ptrdiff_t>(k), buffer_.end(),
                       kHeader.begin())) {
          keep = k;
          break;
        }
      }
      Discard(buffer_.size() - keep);
      return std::nullopt;
    }
    Discard(static_cast<size_t>(it - buffer_.begin()));
    if (buffer_.size() < kHeaderSize) return std::nullopt;

    // Validate ID and LEN before waiting for the body: garbage must not stall the parser.
    const uint8_t id = buffer_[4];
    const size_t length = buffer_[5] | (buffer_[6] << 8);
    if (id == 0xFF || id == 0xFD || length < 3 || length > kMaxPacketLength) {
      Discard(1);
      continue;
    }
    const size_t total = kHeaderSize + length;
    if (buffer_.size() < total) return std::nullopt;

    std::vector<uint8_t> packet(buffer_.begin(),
                                buffer_.begin() + static_cast<std::ptrdiff_t>(total));
    const uint16_t crc = Crc16(std::span<const uint8_t>(packet).first(total - 2));
    const uint16_t received = static_cast<uint16_t>(packet[total - 2] | (packet[total - 1] << 8));
    if (crc != received) {
      Discard(1);
      last_corrupt_id_ = id;
      return absl::StatusOr<RawPacket>(absl::DataLossError(
          absl::StrFormat("CRC mismatch in packet from id %d: computed 0x%04X, received 0x%04X", id,
                          crc, received)));
    }
    auto body = UnstuffBytes(std::span<const uint8_t>(packet).subspan(kHeaderSize, length - 2));
    if (!body.ok()) {
      Discard(1);
      return absl::StatusOr<RawPacket>(body.status());
    }
    buffer_.erase(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(total));
    last_corrupt_id_.reset();
    RawPacket out;
    out.id = id;
    out.instruction = (*body)[0];
    out.params.assign(body->begin() + 1, body->end());
    return absl::StatusOr<RawPacket>(std::move(out));
  }
}

}  // namespace clasp::dynamixel
