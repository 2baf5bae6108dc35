// DynamixelBus against the servo emulator through an in-memory transport (no pty, no
// threads): transactions, access rules, Secondary ID, Status Return Level, retries.

#include "services/controller/dynamixel/dxl_bus.h"

#include <deque>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "tests/status_matchers.h"

namespace clasp::dynamixel {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

// Each write is executed by the emulator at once; its replies wait to be read.
class EmulatorTransport : public Transport {
 public:
  explicit EmulatorTransport(const EmulatorOptions& options) : emulator_(options) {}
  absl::Status Write(std::span<const uint8_t> bytes, absl::Duration) override {
    parser_.Feed(bytes);
    while (auto p = parser_.Next()) {
      if (!p->ok()) continue;
      const std::vector<uint8_t> out = emulator_.Handle(**p, absl::Now());
      rx_.insert(rx_.end(), out.begin(), out.end());
    }
    return absl::OkStatus();
  }
  absl::StatusOr<size_t> Read(std::span<uint8_t> buffer, absl::Duration timeout) override {
    if (rx_.empty()) {
      absl::SleepFor(timeout);
      return 0;
    }
    size_t n = 0;
    while (n < buffer.size() && !rx_.empty()) {
      buffer[n++] = rx_.front();
      rx_.pop_front();
    }
    return n;
  }
  void DiscardInput() override { rx_.clear(); }
  int baud() const override { return 1'000'000; }
  std::string name() const override { return "in-memory emulator"; }
  Wx250sBusEmulator& emulator() { return emulator_; }

 private:
  Wx250sBusEmulator emulator_;
  PacketParser parser_;
  std::deque<uint8_t> rx_;
};

BusOptions FastBus() {
  BusOptions o;
  o.timeout_margin = absl::Milliseconds(2);
  return o;
}

TEST(DynamixelBus, PingsAllNineServosWithTheirModels) {
  EmulatorTransport t({});
  DynamixelBus bus(&t, FastBus());
  for (const ServoSpec& s : Wx250sServos()) {
    auto ping = bus.Ping(s.id);
    ASSERT_THAT(ping, IsOk());
    EXPECT_EQ(ping->id, s.id);
    EXPECT_EQ(ping->model_number, s.model_number);
    EXPECT_EQ(ping->error, 0);
  }
  EXPECT_EQ(bus.stats().retries, 0);
  EXPECT_THAT(bus.Ping(42), StatusIs(absl::StatusCode::kUnavailable,
                                     HasSubstr("no reply from servo 42 to PING")));
}

TEST(DynamixelBus, ReadWriteAndAccessRules) {
  EmulatorTransport t({});
  DynamixelBus bus(&t, FastBus());
  auto model = bus.Read(8, ct::kModelNumber, 2);
  ASSERT_THAT(model, IsOk());
  EXPECT_EQ(ReadLe16(model->data, 0), kModelXl430W250);

  // EEPROM is writable with torque off...
  const std::vector<uint8_t> pwm_mode = {kOperatingModePwm};
  ASSERT_THAT(bus.Write(6, ct::kOperatingMode, pwm_mode), IsOk());
  EXPECT_EQ(t.emulator().ReadField(6, ct::kOperatingMode, 1), kOperatingModePwm);
  // ...and locked with torque on: access error naming the servo.
  const std::vector<uint8_t> on = {1};
  ASSERT_THAT(bus.Write(6, ct::kTorqueEnable, on), IsOk());
  EXPECT_THAT(bus.Write(6, ct::kOperatingMode, std::vector<uint8_t>{3}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("servo 6: access error")));
  // Read-only fields and invalid values.
  EXPECT_THAT(bus.Write(6, ct::kPresentPosition, std::vector<uint8_t>{0, 0, 0, 0}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("access error")));
  EXPECT_THAT(bus.Write(8, ct::kOperatingMode, std::vector<uint8_t>{0}),  // XL430: no current mode
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("servo 8: data range")));
  EXPECT_THAT(bus.Read(1, 140, 20),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("data range")));
}

TEST(DynamixelBus, SyncReadAndSyncWrite) {
  EmulatorOptions options;
  options.time_constant = absl::Milliseconds(1);
  EmulatorTransport t(options);
  DynamixelBus bus(&t, FastBus());
  const std::vector<uint8_t> ids = {1, 2, 4};
  // Torque on and goals 1000, 2000, 3000 in one packet each.
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> torque, goals;
  for (size_t i = 0; i < ids.size(); ++i) {
    torque.push_back({ids[i], {1}});
    std::vector<uint8_t> g;
    AppendLe32(g, 1000 * (i + 1));
    goals.push_back({ids[i], g});
  }
  ASSERT_THAT(bus.SyncWrite(ct::kGoalPosition, 4, goals), IsOk());
  ASSERT_THAT(bus.SyncWrite(ct::kTorqueEnable, 1, torque), IsOk());
  absl::SleepFor(absl::Milliseconds(30));
  auto replies = bus.SyncRead(ct::kPresentPosition, 4, ids);
  ASSERT_THAT(replies, IsOk());
  ASSERT_EQ(replies->size(), 3u);
  for (size_t i = 0; i < ids.size(); ++i) {
    EXPECT_EQ((*replies)[i].id, ids[i]);
    EXPECT_NEAR(static_cast<int32_t>(ReadLe32((*replies)[i].data, 0)), 1000 * (i + 1.0), 2.0);
  }
  EXPECT_THAT(bus.SyncWrite(ct::kGoalPosition, 4, torque),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("expected 4")));
}

TEST(DynamixelBus, SecondaryIdShadowFollowsRamWritesSilently) {
  EmulatorTransport t({});
  DynamixelBus bus(&t, FastBus());
  ASSERT_THAT(bus.Write(3, ct::kSecondaryId, std::vector<uint8_t>{2}), IsOk());
  // A WRITE to ID 2 is executed by 2 and 3 but answered by 2 only (one status packet, no
  // collision): the transaction succeeds with servo 2's status.
  auto w = bus.Write(2, ct::kGoalPosition, std::vector<uint8_t>{0x00, 0x09, 0, 0});
  ASSERT_THAT(w, IsOk());
  EXPECT_EQ(w->id, 2);
  EXPECT_EQ(t.emulator().ReadField(2, ct::kGoalPosition, 4), 0x900u);
  EXPECT_EQ(t.emulator().ReadField(3, ct::kGoalPosition, 4), 0x900u);
  // EEPROM is not written through the Secondary ID.
  ASSERT_THAT(bus.Write(2, ct::kDriveMode, std::vector<uint8_t>{kDriveModeTimeBasedProfile}),
              IsOk());
  EXPECT_EQ(t.emulator().ReadField(2, ct::kDriveMode, 1), kDriveModeTimeBasedProfile);
  EXPECT_EQ(t.emulator().ReadField(3, ct::kDriveMode, 1), 0u);
}

TEST(DynamixelBus, ShadowWithoutReversedDriveModeFightsItsPrimary) {
  // Servo 3 is mounted mirrored to 2: following 2's goal without the reverse drive mode
  // makes it push against 2, which the emulator reports as an overload on 3.
  EmulatorOptions options;
  options.time_constant = absl::Milliseconds(1);
  EmulatorTransport t(options);
  DynamixelBus bus(&t, FastBus());
  ASSERT_THAT(bus.Write(3, ct::kSecondaryId, std::vector<uint8_t>{2}), IsOk());
  // Goal tick 3000 (not the centre 2048, where mirrored goals coincide).
  ASSERT_THAT(bus.Write(2, ct::kGoalPosition, std::vector<uint8_t>{0xB8, 0x0B, 0, 0}), IsOk());
  ASSERT_THAT(bus.Write(2, ct::kTorqueEnable, std::vector<uint8_t>{1}), IsOk());
  auto ping = bus.Ping(3);
  ASSERT_THAT(ping, IsOk());
  EXPECT_TRUE(HasAlert(ping->error));
  auto hw = bus.Read(3, ct::kHardwareErrorStatus, 1);
  ASSERT_THAT(hw, IsOk());
  EXPECT_EQ(hw->data[0], kHwErrorOverload);
  // Servo 2 itself is fine.
  ping = bus.Ping(2);
  ASSERT_THAT(ping, IsOk());
  EXPECT_EQ(ping->error, 0);
}

TEST(DynamixelBus, StatusReturnLevelZeroAnswersPingOnly) {
  EmulatorTransport t({});
  DynamixelBus bus(&t, FastBus());
  ASSERT_THAT(bus.Write(1, ct::kStatusReturnLevel, std::vector<uint8_t>{0}, false), IsOk());
  EXPECT_THAT(bus.Ping(1), IsOk());
  EXPECT_THAT(bus.Read(1, ct::kPresentPosition, 4),
              StatusIs(absl::StatusCode::kUnavailable, HasSubstr("no reply from servo 1 to READ")));
  EXPECT_EQ(t.emulator().ReadField(1, ct::kStatusReturnLevel, 1), 0u);
}

TEST(DynamixelBus, RetriesDroppedAndCorruptedReplies) {
  EmulatorOptions options;
  options.drop_fraction = 0.2;
  options.corrupt_fraction = 0.2;
  options.seed = 7;
  EmulatorTransport t(options);
  BusOptions bo = FastBus();
  bo.max_attempts = 8;  // P(8 failures in a row) = 0.36^8 ≈ 3e-4 per call
  DynamixelBus bus(&t, bo);
  const std::vector<uint8_t> ids = {1, 2, 4, 6, 7, 8, 9};
  for (int i = 0; i < 40; ++i) {
    auto replies = bus.SyncRead(ct::kPresentCurrent, 10, ids);
    ASSERT_THAT(replies, IsOk()) << i;
    ASSERT_EQ(replies->size(), ids.size());
  }
  EXPECT_GT(bus.stats().retries, 0);
  EXPECT_GT(bus.stats().timeouts, 0);
  EXPECT_GT(bus.stats().crc_errors, 0);
  EXPECT_GT(t.emulator().stats().dropped, 0);
  EXPECT_GT(t.emulator().stats().corrupted, 0);
}

TEST(DynamixelBus, GivesUpAfterBoundedAttempts) {
  EmulatorOptions options;
  options.corrupt_fraction = 1.0;
  EmulatorTransport t(options);
  DynamixelBus bus(&t, FastBus());
  const absl::Time start = absl::Now();
  EXPECT_THAT(bus.Ping(1), StatusIs(absl::StatusCode::kUnavailable, HasSubstr("CRC mismatch")));
  EXPECT_THAT(bus.Ping(1), StatusIs(absl::StatusCode::kUnavailable, HasSubstr("after 3 attempts")));
  EXPECT_LT(absl::Now() - start, absl::Seconds(1));
  EXPECT_EQ(bus.stats().crc_errors, 6);
}

TEST(DynamixelBus, HardwareErrorAlertUntilReboot) {
  EmulatorOptions options;
  options.hardware_error_id = 4;
  EmulatorTransport t(options);
  DynamixelBus bus(&t, FastBus());
  auto ping = bus.Ping(4);
  ASSERT_THAT(ping, IsOk());
  EXPECT_TRUE(HasAlert(ping->error));
  auto hw = bus.Read(4, ct::kHardwareErrorStatus, 1);
  ASSERT_THAT(hw, IsOk());
  EXPECT_EQ(hw->data[0], kHwErrorOverload);
  // Torque cannot be turned on while the error stands.
  ASSERT_THAT(bus.Write(4, ct::kTorqueEnable, std::vector<uint8_t>{1}), IsOk());
  EXPECT_EQ(t.emulator().ReadField(4, ct::kTorqueEnable, 1), 0u);
  ASSERT_THAT(bus.Reboot(4), IsOk());
  ping = bus.Ping(4);
  ASSERT_THAT(ping, IsOk());
  EXPECT_EQ(ping->error, 0);
  EXPECT_EQ(t.emulator().ReadField(4, ct::kHardwareErrorStatus, 1), 0u);
}

TEST(DynamixelBus, AttemptTimeoutFollowsBaudAndLength) {
  EmulatorTransport t({});
  BusOptions bo;
  bo.timeout_margin = absl::Milliseconds(3);
  bo.return_delay = absl::ZeroDuration();
  DynamixelBus bus(&t, bo);
  // 100 bytes at 1 Mbps, 10 bits each: 1 ms, plus the margin.
  EXPECT_EQ(bus.AttemptTimeout(40, 60), absl::Milliseconds(4));
  // As ROBOTIS' SDK: twice the adapter's latency timer (a stock FTDI: 16 ms), and each reply's
  // Return Delay Time (factory 500 µs): 1 + 32 + 3 × 0.5 + 3 ms.
  bus.set_adapter_latency(absl::Milliseconds(16));
  bus.set_return_delay(absl::Microseconds(500));
  EXPECT_EQ(bus.AttemptTimeout(40, 60, 3), absl::Microseconds(37500));
  EXPECT_EQ(TransmitTime(10, 57600), absl::Nanoseconds(100 * 1'000'000'000LL / 57600));
}

}  // namespace
}  // namespace clasp::dynamixel
