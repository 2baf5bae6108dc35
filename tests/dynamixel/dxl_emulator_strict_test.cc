// The servo emulator is as strict as real X-series servos (issue 15): model-specific control
// tables (Access error on an address the model does not define), Data Length errors on
// partial field writes, CRC-error status replies, Return Delay Time, Homing Offset.
// Pure: packets in, bytes out, no threads.

#include <cstdint>
#include <optional>
#include <vector>

#include "gtest/gtest.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dxl_packet.h"
#include "services/controller/dynamixel/wx250s_servo_map.h"

namespace clasp::dynamixel {
namespace {

// Status error numbers (Protocol 2.0).
constexpr uint8_t kCrcError = 3;
constexpr uint8_t kDataLengthError = 5;
constexpr uint8_t kAccessError = 7;

struct Status {
  uint8_t id;
  uint8_t error;  // number, without the alert bit
};

std::vector<Status> Parse(const std::vector<uint8_t>& bytes) {
  PacketParser parser;
  parser.Feed(bytes);
  std::vector<Status> out;
  while (auto p = parser.Next()) {
    EXPECT_TRUE(p->ok());
    if (p->ok()) out.push_back({(*p)->id, ErrorNumber(StatusPacketError(**p))});
  }
  return out;
}

std::optional<Status> Write(Wx250sBusEmulator& e, uint8_t id, uint16_t address,
                            std::vector<uint8_t> data) {
  RawPacket p{id, static_cast<uint8_t>(Instruction::kWrite), WriteParams(address, data)};
  const std::vector<Status> replies = Parse(e.Handle(p, absl::Now()));
  if (replies.size() != 1) return std::nullopt;
  return replies[0];
}

TEST(EmulatorStrictness, AccessErrorOnAddressesTheModelDoesNotDefine) {
  Wx250sBusEmulator e({});
  // Goal Current (102) exists on the XM430 waist, not on the XL430 wrist rotate or gripper.
  EXPECT_EQ(Write(e, 1, ct::kGoalCurrent, {0, 0})->error, 0);
  EXPECT_EQ(Write(e, 8, ct::kGoalCurrent, {0, 0})->error, kAccessError);
  EXPECT_EQ(Write(e, 9, ct::kGoalCurrent, {0, 0})->error, kAccessError);
  // Current Limit (38, EEPROM) likewise; a reserved address (14) on both.
  EXPECT_EQ(Write(e, 1, ct::kCurrentLimit, {0x10, 0x02})->error, 0);
  EXPECT_EQ(Write(e, 8, ct::kCurrentLimit, {0x10, 0x02})->error, kAccessError);
  EXPECT_EQ(Write(e, 1, 14, {0})->error, kAccessError);
  // Beyond the table.
  EXPECT_EQ(Write(e, 1, 146, {0, 0})->error, kAccessError);
}

TEST(EmulatorStrictness, TheOldTwentyByteGoalBlockIsRefusedByTheXl430) {
  Wx250sBusEmulator e({});
  const uint32_t before = e.ReadField(8, ct::kGoalPosition, 4);
  // Goal PWM .. Goal Position (100..119) spans 102-103: the whole write is refused, so the
  // wrist rotate never saw its goal (what the driver did before issue 15).
  std::vector<uint8_t> block;
  AppendLe16(block, 885);
  AppendLe16(block, 0);
  AppendLe32(block, 0);
  AppendLe32(block, 0);
  AppendLe32(block, 100);
  AppendLe32(block, 2500);
  EXPECT_EQ(Write(e, 8, ct::kGoalPwm, block)->error, kAccessError);
  EXPECT_EQ(e.ReadField(8, ct::kGoalPosition, 4), before);
  // 108..119 is defined on both models and goes through.
  block.erase(block.begin(), block.begin() + 8);
  EXPECT_EQ(Write(e, 8, ct::kProfileAcceleration, block)->error, 0);
  EXPECT_EQ(e.ReadField(8, ct::kGoalPosition, 4), 2500u);
}

TEST(EmulatorStrictness, DataLengthErrorOnPartialFieldWrites) {
  Wx250sBusEmulator e({});
  // One byte of the 4-byte Goal Position; two bytes starting inside it; whole is fine.
  EXPECT_EQ(Write(e, 1, ct::kGoalPosition, {0x00})->error, kDataLengthError);
  EXPECT_EQ(Write(e, 1, ct::kGoalPosition + 1, {0x08, 0x00})->error, kDataLengthError);
  EXPECT_EQ(Write(e, 1, ct::kGoalPosition, {0x00, 0x08, 0x00, 0x00})->error, 0);
  // A span that ends inside a field (Profile Velocity's first two bytes after Profile
  // Acceleration).
  EXPECT_EQ(Write(e, 1, ct::kProfileAcceleration, {0, 0, 0, 0, 100, 0})->error, kDataLengthError);
}

TEST(EmulatorStrictness, CrcErrorStatusForACorruptPacketAddressedToAServo) {
  Wx250sBusEmulator e({});
  std::vector<Status> replies = Parse(e.HandleCorrupt(4, absl::Now()));
  ASSERT_EQ(replies.size(), 1u);
  EXPECT_EQ(replies[0].id, 4);
  EXPECT_EQ(replies[0].error, kCrcError);
  EXPECT_TRUE(e.HandleCorrupt(kBroadcastId, absl::Now()).empty());
  EXPECT_TRUE(e.HandleCorrupt(42, absl::Now()).empty());
  // The parser reports the corrupt packet's ID.
  std::vector<uint8_t> ping = *EncodeInstruction(4, Instruction::kPing, {});
  ping.back() ^= 0x5A;
  PacketParser parser;
  parser.Feed(ping);
  auto next = parser.Next();
  ASSERT_TRUE(next.has_value());
  EXPECT_FALSE(next->ok());
  ASSERT_TRUE(parser.last_corrupt_id().has_value());
  EXPECT_EQ(*parser.last_corrupt_id(), 4);
}

TEST(EmulatorStrictness, ReturnDelayTimePerReply) {
  Wx250sBusEmulator e({});  // factory Return Delay Time 250 = 500 µs
  RawPacket ping{1, static_cast<uint8_t>(Instruction::kPing), {}};
  ASSERT_EQ(Parse(e.Handle(ping, absl::Now())).size(), 1u);
  EXPECT_EQ(e.last_reply_delay(), absl::Microseconds(500));
  // A SYNC_READ of seven servos: each waits its own delay after the previous reply.
  RawPacket sync{kBroadcastId, static_cast<uint8_t>(Instruction::kSyncRead),
                 SyncReadParams(ct::kPresentPosition, 4, kPrimaryIds)};
  ASSERT_EQ(Parse(e.Handle(sync, absl::Now())).size(), 7u);
  EXPECT_EQ(e.last_reply_delay(), absl::Microseconds(3500));
  // Written to 0 (EEPROM, torque off): no delay.
  EXPECT_EQ(Write(e, 1, ct::kReturnDelayTime, {0})->error, 0);
  ASSERT_EQ(Parse(e.Handle(ping, absl::Now())).size(), 1u);
  EXPECT_EQ(e.last_reply_delay(), absl::ZeroDuration());
}

TEST(EmulatorStrictness, HomingOffsetShiftsPresentAndGoal) {
  EmulatorOptions o;
  o.shadow_mount_offset_ticks = 150;
  Wx250sBusEmulator e(o);
  // The shoulder's shadow (3) is bolted 150 ticks off its primary (2): with the reverse drive
  // mode set both read the same joint, 150 ticks apart.
  EXPECT_EQ(Write(e, 3, ct::kDriveMode, {kDriveModeTimeBasedProfile | kDriveModeReverse})->error,
            0);
  e.Advance(absl::Now());
  const auto present = [&](uint8_t id) {
    return static_cast<int32_t>(e.ReadField(id, ct::kPresentPosition, 4));
  };
  EXPECT_NEAR(present(2) - present(3), 150, 1);
  // A Homing Offset of the difference makes them agree.
  std::vector<uint8_t> offset;
  AppendLe32(offset, 150);
  EXPECT_EQ(Write(e, 3, ct::kHomingOffset, offset)->error, 0);
  e.Advance(absl::Now());
  EXPECT_NEAR(present(2) - present(3), 0, 1);
}

}  // namespace
}  // namespace clasp::dynamixel
