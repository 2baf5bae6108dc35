#include "services/controller/dynamixel/dxl_packet.h"

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/controller/dynamixel/wx250s_servo_map.h"
#include "tests/status_matchers.h"

namespace clasp::dynamixel {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::HasSubstr;

using Bytes = std::vector<uint8_t>;

TEST(Crc16, CheckValueOfCrc16Buypass) {
  const std::string s = "123456789";
  EXPECT_EQ(Crc16(Bytes(s.begin(), s.end())), 0xFEE8);
}

TEST(Crc16, ManualPingExample) {
  // e-manual: PING to ID 1 is FF FF FD 00 01 03 00 01 19 4E; the CRC covers the first 8.
  const Bytes head = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01};
  EXPECT_EQ(Crc16(head), 0x4E19);
  // Incremental computation gives the same result.
  EXPECT_EQ(
      Crc16(Bytes(head.begin() + 4, head.end()), Crc16(Bytes(head.begin(), head.begin() + 4))),
      0x4E19);
}

TEST(EncodeInstruction, PingMatchesManual) {
  auto bytes = EncodeInstruction(1, Instruction::kPing, {});
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  EXPECT_THAT(*bytes, ElementsAre(0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E));
}

TEST(EncodeInstruction, ReadLayoutAndLength) {
  // READ ID 1, Present Position (132), 4 bytes: LEN = 4 params + 3 = 7.
  auto bytes = EncodeInstruction(1, Instruction::kRead, ReadParams(132, 4));
  ASSERT_TRUE(bytes.ok());
  ASSERT_EQ(bytes->size(), 14u);
  EXPECT_THAT(Bytes(bytes->begin(), bytes->begin() + 12),
              ElementsAre(0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00));
  const uint16_t crc = Crc16(Bytes(bytes->begin(), bytes->begin() + 12));
  EXPECT_EQ((*bytes)[12], crc & 0xFF);
  EXPECT_EQ((*bytes)[13], crc >> 8);
}

TEST(EncodeInstruction, RejectsReservedIds) {
  EXPECT_THAT(EncodeInstruction(0xFF, Instruction::kPing, {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("id 255")));
  EXPECT_THAT(EncodeInstruction(0xFD, Instruction::kPing, {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("reserved")));
}

TEST(EncodeStatus, LenIsParamsPlusFour) {
  auto bytes = EncodeStatus(7, 0x00, Bytes{0x10, 0x20, 0x30, 0x40});
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ((*bytes)[5] | ((*bytes)[6] << 8), 4 + 4);
  EXPECT_EQ((*bytes)[7], 0x55);
  EXPECT_EQ((*bytes)[8], 0x00);
}

TEST(ByteStuffing, BothWays) {
  const Bytes raw = {0x01, 0xFF, 0xFF, 0xFD, 0x02, 0xFF, 0xFF, 0xFD};
  const Bytes stuffed = StuffBytes(raw);
  EXPECT_THAT(stuffed, ElementsAre(0x01, 0xFF, 0xFF, 0xFD, 0xFD, 0x02, 0xFF, 0xFF, 0xFD, 0xFD));
  auto back = UnstuffBytes(stuffed);
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(*back, raw);
  // Nothing to stuff: unchanged.
  EXPECT_EQ(StuffBytes(Bytes{0xFF, 0xFD, 0xFF}), (Bytes{0xFF, 0xFD, 0xFF}));
  // FF FF FD not followed by the stuffing byte cannot come from StuffBytes.
  EXPECT_THAT(UnstuffBytes(Bytes{0xFF, 0xFF, 0xFD, 0x00}),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("stuffing")));
}

TEST(ByteStuffing, PacketWithHeaderInParamsRoundTrips) {
  // WRITE to ID 3 whose data contains FF FF FD: LEN counts the stuffed byte.
  const Bytes data = {0xFF, 0xFF, 0xFD, 0x07};
  auto bytes = EncodeInstruction(3, Instruction::kWrite, WriteParams(116, data));
  ASSERT_TRUE(bytes.ok());
  // INST + ADDR(2) + 4 data + 1 stuffing + CRC(2) = 10.
  EXPECT_EQ((*bytes)[5] | ((*bytes)[6] << 8), 10);
  EXPECT_THAT(Bytes(bytes->begin() + 10, bytes->begin() + 15),
              ElementsAre(0xFF, 0xFF, 0xFD, 0xFD, 0x07));
  PacketParser parser;
  parser.Feed(*bytes);
  auto p = parser.Next();
  ASSERT_TRUE(p.has_value());
  ASSERT_TRUE(p->ok()) << p->status();
  EXPECT_EQ((*p)->id, 3);
  EXPECT_EQ((*p)->instruction, 0x03);
  EXPECT_THAT((*p)->params, ElementsAre(116, 0, 0xFF, 0xFF, 0xFD, 0x07));
}

TEST(StatusErrorToStatus, EveryErrorNumberAndTheAlert) {
  EXPECT_TRUE(StatusErrorToStatus(0, 1).ok());
  struct Case {
    uint8_t error;
    absl::StatusCode code;
    const char* text;
  };
  const Case cases[] = {
      {1, absl::StatusCode::kInternal, "result fail"},
      {2, absl::StatusCode::kInvalidArgument, "instruction error"},
      {3, absl::StatusCode::kUnavailable, "CRC error"},
      {4, absl::StatusCode::kOutOfRange, "data range"},
      {5, absl::StatusCode::kInvalidArgument, "data length"},
      {6, absl::StatusCode::kOutOfRange, "data limit"},
      {7, absl::StatusCode::kFailedPrecondition, "access error"},
      {9, absl::StatusCode::kInternal, "unknown error number 9"},
      {0x80, absl::StatusCode::kFailedPrecondition, "hardware error alert"},
  };
  for (const Case& c : cases) {
    EXPECT_THAT(StatusErrorToStatus(c.error, 4), StatusIs(c.code, HasSubstr(c.text)))
        << int(c.error);
    EXPECT_THAT(StatusErrorToStatus(c.error, 4), StatusIs(c.code, HasSubstr("servo 4")));
  }
  // Error number with the alert: the number decides the code, the message shows both.
  EXPECT_THAT(StatusErrorToStatus(0x87, 2),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("access error (error 7: read-only field, or EEPROM with torque "
                                 "on) (hardware error alert set)")));
  EXPECT_TRUE(HasAlert(0x84));
  EXPECT_EQ(ErrorNumber(0x84), 4);
}

TEST(SyncPackets, SyncReadLayout) {
  const Bytes ids = {1, 2, 4};
  auto bytes =
      EncodeInstruction(kBroadcastId, Instruction::kSyncRead, SyncReadParams(126, 10, ids));
  ASSERT_TRUE(bytes.ok());
  // FE, LEN = 4 + 3 ids + 3 = 10, 0x82, ADDR 126, LEN 10, ids.
  EXPECT_THAT(Bytes(bytes->begin() + 4, bytes->end() - 2),
              ElementsAre(0xFE, 10, 0, 0x82, 126, 0, 10, 0, 1, 2, 4));
}

TEST(SyncPackets, SyncWriteLayoutAndValidation) {
  const std::vector<std::pair<uint8_t, Bytes>> data = {{1, {0x00, 0x08, 0x00, 0x00}},
                                                       {2, {0xFF, 0x0F, 0x00, 0x00}}};
  auto params = SyncWriteParams(116, 4, data);
  ASSERT_TRUE(params.ok());
  EXPECT_THAT(*params, ElementsAre(116, 0, 4, 0, 1, 0x00, 0x08, 0, 0, 2, 0xFF, 0x0F, 0, 0));
  auto bytes = EncodeInstruction(kBroadcastId, Instruction::kSyncWrite, *params);
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ((*bytes)[5] | ((*bytes)[6] << 8), 14 + 3);
  EXPECT_EQ((*bytes)[7], 0x83);

  const std::vector<std::pair<uint8_t, Bytes>> short_block = {{1, {0x00, 0x08}}};
  EXPECT_THAT(SyncWriteParams(116, 4, short_block),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("servo 1 has 2 bytes")));
  const std::vector<std::pair<uint8_t, Bytes>> twice = {{1, {0}}, {1, {1}}};
  EXPECT_THAT(SyncWriteParams(64, 1, twice),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("servo 1 twice")));
}

Bytes Status(uint8_t id, uint8_t error, Bytes data) {
  auto b = EncodeStatus(id, error, data);
  EXPECT_TRUE(b.ok());
  return *b;
}

TEST(PacketParser, DecodesBackToBackPacketsAcrossChunks) {
  Bytes stream = Status(1, 0, {0x01, 0x02});
  const Bytes second = Status(2, 0x80, {0xAA});
  stream.insert(stream.end(), second.begin(), second.end());
  PacketParser parser;
  std::vector<RawPacket> got;
  // Feed one byte at a time: every prefix is a truncated packet.
  for (uint8_t b : stream) {
    parser.Feed(Bytes{b});
    while (auto p = parser.Next()) {
      ASSERT_TRUE(p->ok()) << p->status();
      got.push_back(**p);
    }
  }
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].id, 1);
  EXPECT_EQ(StatusPacketError(got[0]), 0);
  EXPECT_THAT(StatusPacketData(got[0]), ElementsAre(0x01, 0x02));
  EXPECT_EQ(got[1].id, 2);
  EXPECT_TRUE(HasAlert(StatusPacketError(got[1])));
  EXPECT_EQ(parser.buffered_bytes(), 0u);
}

TEST(PacketParser, TruncatedInputWaits) {
  const Bytes p = Status(5, 0, {1, 2, 3, 4});
  PacketParser parser;
  parser.Feed(Bytes(p.begin(), p.end() - 3));
  EXPECT_FALSE(parser.Next().has_value());
  EXPECT_EQ(parser.buffered_bytes(), p.size() - 3);
  parser.Feed(Bytes(p.end() - 3, p.end()));
  auto got = parser.Next();
  ASSERT_TRUE(got.has_value() && got->ok());
  EXPECT_EQ((*got)->id, 5);
}

TEST(PacketParser, ResyncsOnGarbageAndBadCrc) {
  Bytes stream = {0x00, 0xFF, 0x13, 0xFF, 0xFF, 0x0A};  // noise, including a partial header
  Bytes corrupt = Status(3, 0, {9, 9});
  corrupt.back() ^= 0x01;
  stream.insert(stream.end(), corrupt.begin(), corrupt.end());
  // A header with an impossible LEN (0xFFFF) must not stall the parser.
  const Bytes bogus = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0xFF, 0xFF};
  stream.insert(stream.end(), bogus.begin(), bogus.end());
  const Bytes good = Status(4, 0, {7});
  stream.insert(stream.end(), good.begin(), good.end());

  PacketParser parser;
  parser.Feed(stream);
  auto first = parser.Next();
  ASSERT_TRUE(first.has_value());
  EXPECT_THAT(*first, StatusIs(absl::StatusCode::kDataLoss, HasSubstr("CRC mismatch")));
  std::optional<absl::StatusOr<RawPacket>> next;
  while ((next = parser.Next()).has_value() && !next->ok()) {
  }
  ASSERT_TRUE(next.has_value());
  ASSERT_TRUE(next->ok());
  EXPECT_EQ((*next)->id, 4);
  EXPECT_THAT(StatusPacketData(**next), ElementsAre(7));
  EXPECT_GT(parser.discarded_bytes(), 6u);
  EXPECT_FALSE(parser.Next().has_value());
}

TEST(PacketParser, RoundTripsRandomPackets) {
  uint32_t x = 12345;
  auto rnd = [&x] {
    x = x * 1664525u + 1013904223u;
    return static_cast<uint8_t>(x >> 24);
  };
  for (int trial = 0; trial < 200; ++trial) {
    RawPacket in{static_cast<uint8_t>(rnd() % 253), static_cast<uint8_t>(rnd()), {}};
    const int n = rnd() % 40;
    for (int i = 0; i < n; ++i) {
      // Bias toward FF/FD so stuffing is exercised.
      const uint8_t r = rnd();
      in.params.push_back(r < 100 ? 0xFF : r < 160 ? 0xFD : r);
    }
    auto bytes = EncodePacket(in);
    ASSERT_TRUE(bytes.ok());
    PacketParser parser;
    parser.Feed(*bytes);
    auto out = parser.Next();
    ASSERT_TRUE(out.has_value() && out->ok()) << trial;
    EXPECT_EQ((*out)->id, in.id);
    EXPECT_EQ((*out)->instruction, in.instruction);
    EXPECT_EQ((*out)->params, in.params);
  }
}

TEST(ServoMap, TickConversionAndMap) {
  EXPECT_EQ(RadToTick(0.0), 2048);
  EXPECT_EQ(RadToTick(3.14159265358979323846 / 2), 3072);
  EXPECT_EQ(RadToTick(-3.14159265358979323846 / 2), 1024);
  EXPECT_NEAR(TickToRad(1024), -3.14159265358979323846 / 2, 1e-12);
  EXPECT_NEAR(TickToRad(RadToTick(1.234)), 1.234, 0.5 / kTicksPerRad);
  // 131 velocity units ≈ π rad/s (widowx250s.md).
  EXPECT_NEAR(VelocityUnitsToRadPerSec(131), 3.14159, 0.01);

  ASSERT_EQ(Wx250sServos().size(), 9u);
  for (uint8_t id = 1; id <= 9; ++id) EXPECT_EQ(Wx250sServos()[id - 1].id, id);
  EXPECT_EQ(FindServo(3)->secondary_id, 2);
  EXPECT_EQ(FindServo(5)->secondary_id, 4);
  for (uint8_t id : {3, 5, 7})
    EXPECT_TRUE(FindServo(id)->drive_mode & kDriveModeReverse) << int(id);
  for (uint8_t id : {1, 2, 4, 6, 8}) EXPECT_FALSE(FindServo(id)->drive_mode & kDriveModeReverse);
  EXPECT_EQ(FindServo(9)->operating_mode, kOperatingModePwm);
  EXPECT_EQ(FindServo(8)->model_number, kModelXl430W250);
  EXPECT_EQ(FindServo(1)->model_number, kModelXm430W350);
  EXPECT_EQ(ServoLabel(4), "servo 4 (elbow)");
  EXPECT_EQ(FindServo(10), nullptr);
  EXPECT_EQ(HardwareErrorName(kHwErrorOverload | kHwErrorOverheating), "overheating|overload");
  EXPECT_NEAR(GripperRadToFingerM(GripperOpenRad()), kFingerMaxM, 1e-9);
  EXPECT_NEAR(GripperRadToFingerM(GripperClosedRad()), kFingerMinM, 1e-9);
  EXPECT_DOUBLE_EQ(GripperRadToFingerM(-1.0), kFingerMinM);  // clamped to the finger range
  // Position limits: the URDF's angles rounded inward (the elbow's +92° is 3094, not 3095).
  EXPECT_EQ(FindServo(4)->max_position_tick, 3094);
  EXPECT_EQ(FindServo(5)->max_position_tick, 3094);
  EXPECT_EQ(FindServo(4)->min_position_tick, 648);
  EXPECT_EQ(FindServo(2)->min_position_tick, 819);
  EXPECT_EQ(FindServo(7)->max_position_tick, 3447);
  EXPECT_LT(TickToRad(3094), 92.0 * std::numbers::pi / 180.0);
  EXPECT_GT(TickToRad(3095), 92.0 * std::numbers::pi / 180.0);
}

// The Interbotix linkage d(θ) = r·sin θ + sqrt(L² − r²cos²θ), r = 14 mm, L = 24 mm
// (widowx250s.md): 19.5 mm at θ = 0; the finger limits at θ ≈ −0.378 / 1.268 rad.
TEST(ServoMap, GripperFollowsTheInterbotixLinkage) {
  EXPECT_NEAR(GripperRadToFingerM(0.0), std::sqrt(0.024 * 0.024 - 0.014 * 0.014), 1e-12);
  EXPECT_NEAR(GripperRadToFingerM(0.0), 0.01949, 1e-5);
  EXPECT_NEAR(GripperClosedRad(), -0.378, 2e-3);
  EXPECT_NEAR(GripperOpenRad(), 1.268, 2e-3);
  // The inverse round-trips over the finger range.
  for (double d = kFingerMinM; d <= kFingerMaxM; d += 0.001) {
    EXPECT_NEAR(GripperRadToFingerM(GripperFingerMToRad(d)), d, 1e-9) << d;
  }
  // Mid-travel the old linear model (0..1.5 rad → 15..37 mm) was 5 mm off: at θ = 0.75 rad
  // it gave 26.0 mm, the linkage gives 31.2 mm.
  const double linear_old = 0.015 + 0.75 / 1.5 * 0.022;
  EXPECT_NEAR(GripperRadToFingerM(0.75), 0.03125, 1e-4);
  EXPECT_NEAR(GripperRadToFingerM(0.75) - linear_old, 0.0052, 3e-4);
  // Finger speed is the linkage's slope times the servo speed (positive while opening).
  EXPECT_NEAR(GripperRadPerSecToFingerMPerSec(0.0, 1.0), 0.014, 1e-3);
  EXPECT_GT(GripperRadPerSecToFingerMPerSec(1.0, 1.0), 0.0);
}

// Model-specific control tables (e-Manual): the XL430-W250 has no Goal Current (102) nor
// Current Limit (38); both models share the rest; reserved addresses belong to neither.
TEST(ServoMap, ModelSpecificControlTables) {
  EXPECT_TRUE(ModelDefines(kModelXm430W350, ct::kGoalCurrent, 2));
  EXPECT_FALSE(ModelDefines(kModelXl430W250, ct::kGoalCurrent, 2));
  EXPECT_FALSE(ModelDefines(kModelXl430W250, ct::kCurrentLimit, 2));
  EXPECT_FALSE(ModelDefines(kModelXl430W250, ct::kGoalPwm, 20));  // the old 100..119 block
  EXPECT_TRUE(ModelDefines(kModelXl430W250, ct::kProfileAcceleration, 12));  // 108..119
  EXPECT_TRUE(ModelDefines(kModelXl430W250, ct::kGoalPosition, 20));         // 116..135
  EXPECT_TRUE(ModelDefines(kModelXm430W350, ct::kReturnDelayTime, 4));       // 9..12
  EXPECT_FALSE(ModelDefines(kModelXm430W350, 14, 1));
  EXPECT_FALSE(ModelDefines(kModelXm430W350, 147, 1));
  EXPECT_EQ(FindField(kModelXl430W250, 126)->name, "Present Current / Load");
  EXPECT_EQ(FindField(kModelXm430W350, 118)->address, ct::kGoalPosition);
}

}  // namespace
}  // namespace clasp::dynamixel
