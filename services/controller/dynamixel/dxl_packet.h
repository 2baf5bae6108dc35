#pragma once
// Dynamixel Protocol 2.0 packets: CRC-16, byte stuffing, instruction/status packet encoding,
// a streaming parser, and the mapping of the status error byte to absl::Status.
// Facts: ROBOTIS e-manual "Protocol 2.0" (shared/reference/dynamixel-protocol2.md).

#include <cstdint>
#include <deque>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace clasp::dynamixel {

// Broadcast ID: every device executes; only PING and the sync/bulk reads are answered.
inline constexpr uint8_t kBroadcastId = 0xFE;
// Largest device ID (0-252).
inline constexpr uint8_t kMaxDeviceId = 252;
// Header FF FF FD, reserved 00, ID, LEN_L, LEN_H.
inline constexpr size_t kHeaderSize = 7;
// Largest LEN this implementation accepts when parsing (a guard against garbage lengths).
inline constexpr size_t kMaxPacketLength = 1024;

// Protocol 2.0 instruction codes.
enum class Instruction : uint8_t {
  kPing = 0x01,
  kRead = 0x02,
  kWrite = 0x03,
  kRegWrite = 0x04,
  kAction = 0x05,
  kFactoryReset = 0x06,
  kReboot = 0x08,
  kClear = 0x10,
  kStatus = 0x55,
  kSyncRead = 0x82,
  kSyncWrite = 0x83,
  kFastSyncRead = 0x8A,
  kBulkRead = 0x92,
  kBulkWrite = 0x93,
};

// Human-readable name of an instruction byte ("SYNC_READ"); "0x.." for unknown codes.
std::string InstructionName(uint8_t instruction);

// CRC-16/BUYPASS (poly 0x8005, init 0, not reflected, no final XOR) over `bytes`,
// continuing from `crc`. "123456789" gives 0xFEE8.
uint16_t Crc16(std::span<const uint8_t> bytes, uint16_t crc = 0);

// Inserts an extra 0xFD after every FF FF FD run (applied from INST through the params).
std::vector<uint8_t> StuffBytes(std::span<const uint8_t> bytes);
// Removes the extra 0xFD after every FF FF FD run. DATA_LOSS if an FF FF FD run is not
// followed by the stuffing byte (the input was not produced by StuffBytes).
absl::StatusOr<std::vector<uint8_t>> UnstuffBytes(std::span<const uint8_t> bytes);

// A decoded packet of either kind, params un-stuffed. For a status packet `instruction` is
// 0x55 and params[0] is the error byte (see StatusPacketError / StatusPacketData).
struct RawPacket {
  uint8_t id = 0;
  uint8_t instruction = 0;
  std::vector<uint8_t> params;
};

// Encodes a packet: header, ID, LEN (= stuffed INST+params + 2 CRC bytes), INST, stuffed
// params, CRC (low byte first). INVALID_ARGUMENT if the ID is 0xFF/0xFD or LEN > 0xFFFF.
absl::StatusOr<std::vector<uint8_t>> EncodePacket(const RawPacket& packet);

// Instruction packet to `id` with raw parameters.
absl::StatusOr<std::vector<uint8_t>> EncodeInstruction(uint8_t id, Instruction instruction,
                                                       std::span<const uint8_t> params);
// Status packet from `id` with error byte `error` and data `data` (LEN = data + 4).
absl::StatusOr<std::vector<uint8_t>> EncodeStatus(uint8_t id, uint8_t error,
                                                  std::span<const uint8_t> data);

// Parameter builders (little-endian fields). Sync read params: ADDR(2) LEN(2) ID...;
// sync write params: ADDR(2) LEN(2) then for each servo ID followed by LEN data bytes.
std::vector<uint8_t> ReadParams(uint16_t address, uint16_t length);
std::vector<uint8_t> WriteParams(uint16_t address, std::span<const uint8_t> data);
std::vector<uint8_t> SyncReadParams(uint16_t address, uint16_t length,
                                    std::span<const uint8_t> ids);
// INVALID_ARGUMENT if any servo's data is not exactly `length` bytes or an ID repeats.
absl::StatusOr<std::vector<uint8_t>> SyncWriteParams(
    uint16_t address, uint16_t length,
    std::span<const std::pair<uint8_t, std::vector<uint8_t>>> data);

// Error field of a status packet (params[0]); 0 if params is empty.
uint8_t StatusPacketError(const RawPacket& status);
// Data of a status packet (params after the error byte).
std::span<const uint8_t> StatusPacketData(const RawPacket& status);

// Status error byte fields: bit 7 is the hardware Alert, bits 0-6 the error number.
inline constexpr uint8_t kAlertBit = 0x80;
inline bool HasAlert(uint8_t error) { return (error & kAlertBit) != 0; }
inline uint8_t ErrorNumber(uint8_t error) { return error & 0x7F; }

// Maps a status error byte from servo `id` to a Status (OK for 0):
//   1 result fail → INTERNAL, 2 instruction error → INVALID_ARGUMENT, 3 CRC error →
//   UNAVAILABLE (retryable), 4 data range → OUT_OF_RANGE, 5 data length → INVALID_ARGUMENT,
//   6 data limit → OUT_OF_RANGE, 7 access → FAILED_PRECONDITION, other numbers → INTERNAL;
//   the alert bit alone → FAILED_PRECONDITION ("hardware error alert"). The message names
//   the servo ID, the error and, when set, the alert.
absl::Status StatusErrorToStatus(uint8_t error, uint8_t id);

// Little-endian helpers.
void AppendLe16(std::vector<uint8_t>& out, uint16_t value);
void AppendLe32(std::vector<uint8_t>& out, uint32_t value);
uint16_t ReadLe16(std::span<const uint8_t> bytes, size_t offset);
uint32_t ReadLe32(std::span<const uint8_t> bytes, size_t offset);

// Streaming packet parser: feed bytes as they arrive, take complete packets out. Garbage
// before a header is skipped; an impossible header (bad ID, LEN out of range) or a CRC
// mismatch drops one byte and resynchronises on the next header.
class PacketParser {
 public:
  // Appends received bytes.
  void Feed(std::span<const uint8_t> bytes);

  // The next complete packet: nullopt if more bytes are needed (truncated input); a
  // DATA_LOSS status for a packet with a bad CRC or bad stuffing (already discarded).
  std::optional<absl::StatusOr<RawPacket>> Next();

  // Drops all buffered bytes.
  void Clear() { buffer_.clear(); }
  // Bytes held while waiting for the rest of a packet.
  size_t buffered_bytes() const { return buffer_.size(); }
  // Bytes thrown away so far while resynchronising (garbage, corrupt packets).
  size_t discarded_bytes() const { return discarded_bytes_; }
  // The ID field of the last packet Next() rejected for a bad CRC (a servo answers such a
  // packet addressed to it with a CRC error status); nullopt after a good packet.
  std::optional<uint8_t> last_corrupt_id() const { return last_corrupt_id_; }

 private:
  void Discard(size_t n);
  std::deque<uint8_t> buffer_;
  size_t discarded_bytes_ = 0;
  std::optional<uint8_t> last_corrupt_id_;
};

}  // namespace clasp::dynamixel
