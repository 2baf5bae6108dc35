// Issue 15, "a driver that survives real servos": DynamixelArm over a pseudo-terminal against
// the in-process servo emulator — EEPROM configuration written and verified as Interbotix
// does (Return Delay Time 0, limits, shadow Homing Offsets), rejected goals reported naming
// the joint, per-servo faults with Reboot + Reconnect in the same process, current sensing
// (grasp, stall, collision), the release (shutdown) policies, and the adapter latency.

#include <fcntl.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dynamixel_arm.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
namespace dxl = ::clasp::dynamixel;

robot::JointVector SleepPose() {
  robot::JointVector q;
  q << 0, -1.80, 1.55, 0, 0.8, 0;
  return q;
}

struct Rig {
  std::unique_ptr<dxl::EmulatorServer> server;
  std::unique_ptr<DynamixelArm> arm;
  uint32_t Field(uint8_t id, uint16_t address, int size) {
    return server->WithEmulator(
        [&](const dxl::Wx250sBusEmulator& e) { return e.ReadField(id, address, size); });
  }
};

DynamixelArmOptions FastOptions(const std::string& device) {
  DynamixelArmOptions o;
  o.device = device;
  // Generous for a loaded 2-core CI machine (other builds compete for the emulator thread).
  o.bus.timeout_margin = absl::Milliseconds(50);
  o.bus.max_attempts = 5;
  return o;
}

Rig MakeRig(dxl::EmulatorOptions emulator_options = {},
            std::function<void(DynamixelArmOptions&)> tweak = nullptr) {
  emulator_options.time_constant = absl::Milliseconds(20);
  Rig rig;
  auto server = dxl::EmulatorServer::CreatePty(emulator_options);
  EXPECT_THAT(server, IsOk());
  rig.server = std::move(*server);
  rig.server->Start();
  DynamixelArmOptions options = FastOptions(rig.server->device_path());
  if (tweak) tweak(options);
  auto arm = DynamixelArm::Open(options);
  EXPECT_THAT(arm, IsOk());
  rig.arm = std::move(*arm);
  return rig;
}

// Streams `goal` until the joints are within `tol_rad` or `timeout` passes.
absl::StatusOr<ArmState> MoveTo(DynamixelArm& arm, const ArmGoal& goal, double tol_rad,
                                absl::Duration timeout = absl::Seconds(3)) {
  const absl::Time deadline = absl::Now() + timeout;
  absl::StatusOr<ArmState> state;
  do {
    if (absl::Status s = arm.WriteGoal(goal); !s.ok()) return s;
    absl::SleepFor(absl::Milliseconds(10));
    state = arm.ReadState();
    if (!state.ok()) return state;
    if ((state->position_rad - goal.position_rad).cwiseAbs().maxCoeff() < tol_rad) return state;
  } while (absl::Now() < deadline);
  return state;
}

TEST(DynamixelEeprom, ConnectWritesTheInterbotixConfigAndCalibratesShadows) {
  dxl::EmulatorOptions emulator;
  emulator.shadow_mount_offset_ticks = 150;  // each shadow's horn sits 150 ticks off
  Rig rig = MakeRig(emulator);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  for (const dxl::ServoSpec& s : dxl::Wx250sServos()) {
    SCOPED_TRACE(dxl::ServoLabel(s.id));
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kReturnDelayTime, 1), 0u);  // factory 250 → 0
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kDriveMode, 1), s.drive_mode);
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kVelocityLimit, 4), 131u);
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kMaxPositionLimit, 4),
              static_cast<uint32_t>(s.max_position_tick));
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kMinPositionLimit, 4),
              static_cast<uint32_t>(s.min_position_tick));
    EXPECT_EQ(static_cast<int32_t>(rig.Field(s.id, dxl::ct::kHomingOffset, 4)),
              s.primary() ? 0 : 150);
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kTorqueEnable, 1), 1u);
  }
  EXPECT_EQ(rig.Field(4, dxl::ct::kMaxPositionLimit, 4), 3094u);
  EXPECT_EQ(rig.arm->bus().options().return_delay, absl::ZeroDuration());
  // The calibrated pairs agree: the arm moves home without a shadow overloading.
  ArmGoal home;
  home.position_rad = robot::JointVector::Zero();
  auto state = MoveTo(*rig.arm, home, 2e-3);
  ASSERT_THAT(state, IsOk());
  EXPECT_LT(state->position_rad.cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_EQ(rig.Field(3, dxl::ct::kHardwareErrorStatus, 1), 0u);
  EXPECT_EQ(rig.Field(5, dxl::ct::kHardwareErrorStatus, 1), 0u);

  // Connect again with the arm holding at home: nothing to write, torque stays on, no jump.
  const int64_t before = rig.arm->bus().stats().transactions;
  ASSERT_THAT(rig.arm->Reconnect(), IsOk());
  const int64_t reconnect_transactions = rig.arm->bus().stats().transactions - before;
  EXPECT_LE(reconnect_transactions, 9 + 9 * 2 + 4 + 2 + 5) << "PING, read + read back, shadows";
  state = rig.arm->ReadState();
  ASSERT_THAT(state, IsOk());
  EXPECT_LT(state->position_rad.cwiseAbs().maxCoeff(), 3e-3);
}

TEST(DynamixelEeprom, WithoutShadowCalibrationTheShadowFightsItsPrimary) {
  // Mutation check of the calibration: a tolerance that never calibrates leaves the 150-tick
  // mounting error in place, and the emulated shadow overloads fighting its primary.
  dxl::EmulatorOptions emulator;
  emulator.shadow_mount_offset_ticks = 150;
  Rig rig = MakeRig(emulator,
                    [](DynamixelArmOptions& o) { o.shadow_calibration_tolerance_ticks = 100000; });
  EXPECT_THAT(rig.arm->Connect(),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("servo 3 (shoulder_shadow) reports hardware error status 0x20")));
}

TEST(DynamixelGoals, XL430JointsReachTheirGoals) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal goal;
  goal.position_rad = SleepPose();
  goal.position_rad[robot::kWristRotate] = 0.5;  // an XL430-W250
  auto state = MoveTo(*rig.arm, goal, 2e-3);
  ASSERT_THAT(state, IsOk());
  EXPECT_NEAR(state->position_rad[robot::kWristRotate], 0.5, 2e-3);
  EXPECT_EQ(rig.Field(8, dxl::ct::kGoalPosition, 4), static_cast<uint32_t>(dxl::RadToTick(0.5)));
}

TEST(DynamixelGoals, ARejectedGoalFailsNamingTheJoint) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal goal;
  goal.position_rad = SleepPose();
  goal.position_rad[robot::kElbow] = 1.7;  // tick 3156, beyond the elbow's Max Position 3094
  absl::Status failure;
  for (int i = 0; i < 5 && failure.ok(); ++i) {
    ASSERT_THAT(rig.arm->WriteGoal(goal), IsOk());  // a SYNC_WRITE has no reply
    failure = rig.arm->ReadState().status();
  }
  EXPECT_THAT(failure, StatusIs(absl::StatusCode::kFailedPrecondition,
                                HasSubstr("joint elbow: servo 4 (elbow) did not take its goal: "
                                          "sent tick 3156")));
  EXPECT_THAT(failure.message(), HasSubstr("position limits 648..3094"));
  // A reachable goal afterwards works.
  goal.position_rad[robot::kElbow] = 1.2;
  EXPECT_THAT(MoveTo(*rig.arm, goal, 2e-3), IsOk());
}

TEST(DynamixelFaults, RebootServoAndReconnectRecoverInTheSameProcess) {
  dxl::EmulatorOptions faults;
  faults.hardware_error_id = 4;
  faults.hardware_error_after = absl::Seconds(1);
  faults.reboot_time = absl::Milliseconds(300);  // the servos take a while to restart
  Rig rig = MakeRig(faults);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  absl::Status failure;
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while (failure.ok() && absl::Now() < deadline) {
    failure = rig.arm->ReadState().status();
    absl::SleepFor(absl::Milliseconds(10));
  }
  ASSERT_THAT(failure, StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("servo 4")));
  // Reboot every faulted servo (the elbow and, with it, its shadow), then reconnect.
  auto rebooted = rig.arm->RebootServo(0);
  ASSERT_THAT(rebooted, IsOk());
  EXPECT_THAT(*rebooted, ElementsAre(4, 5));
  EXPECT_THAT(rig.arm->ReadState(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("not connected")));
  ASSERT_THAT(rig.arm->Reconnect(), IsOk());
  auto health = rig.arm->ReadHealth();
  ASSERT_THAT(health, IsOk());
  EXPECT_TRUE(health->connected);
  EXPECT_TRUE(health->faults.empty());
  ArmGoal home;
  home.position_rad = robot::JointVector::Zero();
  EXPECT_THAT(MoveTo(*rig.arm, home, 2e-3), IsOk());
  EXPECT_THAT(rig.arm->RebootServo(42), StatusIs(absl::StatusCode::kNotFound, HasSubstr("42")));
}

TEST(DynamixelFaults, AShadowFaultShowsInTheCycleItHappens) {
  // The shadows are read every cycle with their primaries: a shadow that overloads is named
  // at once, not after its primary, now carrying the joint alone, overloads too.
  dxl::EmulatorOptions faults;
  faults.hardware_error_id = 3;
  faults.hardware_error_after = absl::Milliseconds(500);
  Rig rig = MakeRig(faults);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  absl::Status failure;
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while (failure.ok() && absl::Now() < deadline) {
    failure = rig.arm->ReadState().status();
    absl::SleepFor(absl::Milliseconds(10));
  }
  EXPECT_THAT(failure, StatusIs(absl::StatusCode::kFailedPrecondition,
                                HasSubstr("servo 3 (shoulder_shadow) reports hardware error "
                                          "status 0x20 (overload)")));
  EXPECT_EQ(rig.arm->faults().size(), 1u);
}

TEST(DynamixelCurrentSensing, GripperTellsAnObjectFromEmptyFingers) {
  for (const double width : {0.05, 0.0}) {
    SCOPED_TRACE(width);
    dxl::EmulatorOptions emulator;
    emulator.gripper_object_width_m = width;
    Rig rig = MakeRig(emulator);
    ASSERT_THAT(rig.arm->Connect(), IsOk());
    ArmGoal goal;
    goal.position_rad = SleepPose();
    goal.gripper.mode = GripperCommand::Mode::kClose;
    goal.gripper.effort_fraction = 0.5;
    absl::StatusOr<ArmState> state;
    ArmState::GripperSense sense = ArmState::GripperSense::kUnknown;
    const absl::Time deadline = absl::Now() + absl::Seconds(3);
    while (absl::Now() < deadline) {
      ASSERT_THAT(rig.arm->WriteGoal(goal), IsOk());
      goal.gripper.mode = GripperCommand::Mode::kHold;
      absl::SleepFor(absl::Milliseconds(10));
      state = rig.arm->ReadState();
      ASSERT_THAT(state, IsOk());
      sense = state->gripper_sense;
      if (sense == ArmState::GripperSense::kHoldingObject ||
          sense == ArmState::GripperSense::kClosedEmpty) {
        break;
      }
    }
    if (width > 0) {
      EXPECT_EQ(sense, ArmState::GripperSense::kHoldingObject);
      EXPECT_NEAR(state->finger_position_m, 0.025, 1e-3);
    } else {
      EXPECT_EQ(sense, ArmState::GripperSense::kClosedEmpty);
      EXPECT_NEAR(state->finger_position_m, dxl::kFingerMinM, 1e-3);
    }
  }
}

TEST(DynamixelCurrentSensing, ABlockedJointReadsAsCollisionThenStall) {
  dxl::EmulatorOptions emulator;
  emulator.blocked_joint = robot::kWaist;
  Rig rig = MakeRig(emulator);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal goal;
  goal.position_rad = SleepPose();
  goal.position_rad[robot::kWaist] = 1.0;      // blocked
  goal.position_rad[robot::kShoulder] = -1.5;  // free
  bool collision = false, stalled = false, free_collision = false;
  const absl::Time deadline = absl::Now() + absl::Seconds(2);
  while (absl::Now() < deadline && !(collision && stalled)) {
    ASSERT_THAT(rig.arm->WriteGoal(goal), IsOk());
    absl::SleepFor(absl::Milliseconds(10));
    auto state = rig.arm->ReadState();
    ASSERT_THAT(state, IsOk());
    collision |= state->collision[robot::kWaist];
    stalled |= state->stalled[robot::kWaist];
    free_collision |= state->collision[robot::kShoulder];
  }
  EXPECT_TRUE(collision);
  EXPECT_TRUE(stalled);
  EXPECT_FALSE(free_collision);
}

TEST(DynamixelRelease, SleepPolicyLowersTheArmThenTurnsTorqueOff) {
  Rig rig = MakeRig({}, [](DynamixelArmOptions& o) {
    o.release_policy = ReleasePolicy::kSleepThenTorqueOff;
    o.release_sleep_time = absl::Milliseconds(300);
  });
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal home;
  home.position_rad = robot::JointVector::Zero();
  ASSERT_THAT(MoveTo(*rig.arm, home, 5e-3), IsOk());
  ASSERT_THAT(rig.arm->Release(), IsOk());
  for (const dxl::ServoSpec& s : dxl::Wx250sServos()) {
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kTorqueEnable, 1), 0u) << dxl::ServoLabel(s.id);
  }
  const int32_t elbow = static_cast<int32_t>(rig.Field(4, dxl::ct::kPresentPosition, 4));
  EXPECT_NEAR(dxl::TickToRad(elbow), 1.55, 0.05);
}

TEST(DynamixelRelease, HoldPolicyKeepsTorqueOn) {
  Rig rig = MakeRig({}, [](DynamixelArmOptions& o) { o.release_policy = ReleasePolicy::kHold; });
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ASSERT_THAT(rig.arm->Release(), IsOk());
  for (const dxl::ServoSpec& s : dxl::Wx250sServos()) {
    EXPECT_EQ(rig.Field(s.id, dxl::ct::kTorqueEnable, 1), 1u) << dxl::ServoLabel(s.id);
  }
}

TEST(DynamixelTiming, LatencyTimerReadFromSysfsThroughTheSymlink) {
  const std::filesystem::path root =
      std::filesystem::temp_directory_path() / ("clasp_latency_" + std::to_string(::getpid()));
  std::filesystem::create_directories(root / "dev");
  std::filesystem::create_directories(root / "sys/bus/usb-serial/devices/ttyUSB7");
  std::ofstream(root / "dev/ttyUSB7") << "";
  std::filesystem::create_symlink(root / "dev/ttyUSB7", root / "dev/ttyDXL");
  std::ofstream(root / "sys/bus/usb-serial/devices/ttyUSB7/latency_timer") << "16\n";
  auto timer = dxl::ReadLatencyTimer((root / "dev/ttyDXL").string(), (root / "sys").string());
  ASSERT_TRUE(timer.has_value());
  EXPECT_EQ(timer->latency, absl::Milliseconds(16));
  EXPECT_THAT(timer->sysfs_path, HasSubstr("ttyUSB7/latency_timer"));
  // A pty has none.
  Rig rig = MakeRig();
  EXPECT_FALSE(rig.arm->latency_timer().has_value());
  EXPECT_FALSE(dxl::ReadLatencyTimer(rig.server->device_path()).has_value());
  std::filesystem::remove_all(root);
}

TEST(DynamixelTiming, TimeoutsSizedFromTheAdapterLatency) {
  // A stock FTDI adapter holds every reply 16 ms: with a 5 ms reply timeout Connect fails (what
  // issue 15 found on an unconfigured U2D2)...
  dxl::EmulatorOptions emulator;
  emulator.adapter_latency = absl::Milliseconds(16);
  {
    Rig rig = MakeRig(emulator, [](DynamixelArmOptions& o) {
      o.bus.timeout_margin = absl::Milliseconds(5);
      o.bus.max_attempts = 2;
    });
    EXPECT_THAT(rig.arm->Connect(),
                StatusIs(absl::StatusCode::kUnavailable, HasSubstr("did not answer PING")));
  }
  // ...and succeeds once the timeout includes twice the latency, as ROBOTIS' SDK sizes it.
  Rig rig = MakeRig(emulator, [](DynamixelArmOptions& o) {
    o.bus.timeout_margin = absl::Milliseconds(5);
    o.bus.max_attempts = 2;
    o.bus.adapter_latency = absl::Milliseconds(16);
  });
  EXPECT_THAT(rig.arm->Connect(), IsOk());
}

}  // namespace
}  // namespace clasp::controller
