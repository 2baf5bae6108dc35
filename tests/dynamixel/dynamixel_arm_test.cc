// DynamixelArm end to end over a pseudo-terminal against the in-process servo emulator:
// Connect, motion to home and sleep, gripper, faults (drops, bad CRCs, hardware error,
// silent bus) and port errors.

#include "services/controller/dynamixel/dynamixel_arm.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;
namespace dxl = ::clasp::dynamixel;

// Sleep pose mirrored from robot::Wx250s().sleep_pose_rad (wx250s.md).
robot::JointVector SleepPose() {
  robot::JointVector q;
  q << 0, -1.80, 1.55, 0, 0.8, 0;
  return q;
}

struct Rig {
  std::unique_ptr<dxl::EmulatorServer> server;
  std::unique_ptr<DynamixelArm> arm;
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
            absl::Duration time_constant = absl::Milliseconds(20)) {
  emulator_options.time_constant = time_constant;
  Rig rig;
  auto server = dxl::EmulatorServer::CreatePty(emulator_options);
  EXPECT_THAT(server, IsOk());
  rig.server = std::move(*server);
  rig.server->Start();
  auto arm = DynamixelArm::Open(FastOptions(rig.server->device_path()));
  EXPECT_THAT(arm, IsOk());
  rig.arm = std::move(*arm);
  return rig;
}

// Streams `goal` until the joints are within `tol_rad` or `timeout` passes; returns the last
// state.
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

TEST(DynamixelArm, ConnectConfiguresServosAndTurnsTorqueOn) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  EXPECT_TRUE(rig.arm->connected());
  rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    for (const dxl::ServoSpec& s : dxl::Wx250sServos()) {
      EXPECT_EQ(e.ReadField(s.id, dxl::ct::kTorqueEnable, 1), 1u) << int(s.id);
      EXPECT_EQ(e.ReadField(s.id, dxl::ct::kDriveMode, 1), s.drive_mode) << int(s.id);
      EXPECT_EQ(e.ReadField(s.id, dxl::ct::kOperatingMode, 1), s.operating_mode) << int(s.id);
      EXPECT_EQ(e.ReadField(s.id, dxl::ct::kSecondaryId, 1), s.secondary_id) << int(s.id);
      EXPECT_EQ(e.ReadField(s.id, dxl::ct::kHardwareErrorStatus, 1), 0u) << int(s.id);
    }
  });
  // The arm powers up in the sleep pose and stays there.
  auto state = rig.arm->ReadState();
  ASSERT_THAT(state, IsOk());
  EXPECT_TRUE(state->torque_enabled);
  EXPECT_LT((state->position_rad - SleepPose()).cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_EQ(rig.arm->control_period(), absl::Milliseconds(20));
}

// Present Current / Present Load as N·m: XM430-W350 4.1 N·m at 2.3 A (855 counts of
// 2.69 mA), XL430-W250 1.5 N·m at 100 % load (1000 counts of 0.1 %).
TEST(ServoMap, EffortCountsAreLoadTorque) {
  EXPECT_NEAR(dxl::EffortUnitsToNewtonMetres(dxl::kModelXm430W350, 855), 4.1, 0.01);
  EXPECT_NEAR(dxl::EffortUnitsToNewtonMetres(dxl::kModelXm430W350, -100), -0.4796, 1e-3);
  EXPECT_NEAR(dxl::kXm430NmPerAmp, 1.783, 1e-3);
  EXPECT_DOUBLE_EQ(dxl::EffortUnitsToNewtonMetres(dxl::kModelXl430W250, 1000), 1.5);
  EXPECT_DOUBLE_EQ(dxl::EffortUnitsToNewtonMetres(dxl::kModelXl430W250, -500), -0.75);
  EXPECT_DOUBLE_EQ(dxl::StallTorqueNm(dxl::kModelXm430W350), 4.1);
  EXPECT_DOUBLE_EQ(dxl::StallTorqueNm(dxl::kModelXl430W250), 1.5);
  // The shoulder and the elbow each have a shadow sharing the load.
  EXPECT_EQ(dxl::ServosOnJoint(robot::kWaist), 1);
  EXPECT_EQ(dxl::ServosOnJoint(robot::kShoulder), 2);
  EXPECT_EQ(dxl::ServosOnJoint(robot::kElbow), 2);
  EXPECT_EQ(dxl::ServosOnJoint(robot::kWristRotate), 1);
  EXPECT_EQ(dxl::ServosOnJoint(dxl::kGripperJoint), 0);
}

// At rest the arm feels nothing; a goal far away makes the emulated servos pull (the
// emulator's current follows the position error) and the state reports it as torque.
TEST(DynamixelArm, ReportsLoadTorqueAndNoStallWhileMoving) {
  Rig rig = MakeRig({}, absl::Milliseconds(200));
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  auto rest = rig.arm->ReadState();
  ASSERT_THAT(rest, IsOk());
  EXPECT_LT(rest->effort_n_m.cwiseAbs().maxCoeff(), 0.1) << rest->effort_n_m.transpose();
  for (bool stalled : rest->stalled) EXPECT_FALSE(stalled);
  EXPECT_TRUE(rest->contacts.empty());
  EXPECT_FALSE(rest->contact_stop);
  ArmGoal goal;
  goal.position_rad = SleepPose();
  goal.position_rad[robot::kWaist] += 1.0;
  double max_waist_n_m = 0.0;
  for (int i = 0; i < 20; ++i) {
    ASSERT_THAT(rig.arm->WriteGoal(goal), IsOk());
    absl::SleepFor(absl::Milliseconds(10));
    auto state = rig.arm->ReadState();
    ASSERT_THAT(state, IsOk());
    max_waist_n_m = std::max(max_waist_n_m, std::abs(state->effort_n_m[robot::kWaist]));
    // Pulling hard while moving is not a stall.
    if (std::abs(state->velocity_rad_s[robot::kWaist]) > 0.1) {
      EXPECT_FALSE(state->stalled[robot::kWaist]);
    }
  }
  // The emulator caps its current at the stall current, 855 counts: 855 · 2.69 mA ·
  // 1.783 N·m/A = 4.1 N·m.
  EXPECT_GT(max_waist_n_m, 0.1);
  EXPECT_LE(max_waist_n_m, 4.1 + 1e-6);
}

TEST(DynamixelArm, MovesHomeAndBackToSleep) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal goal;
  goal.position_rad = robot::JointVector::Zero();
  auto home = MoveTo(*rig.arm, goal, 2e-3);
  ASSERT_THAT(home, IsOk());
  EXPECT_LT(home->position_rad.cwiseAbs().maxCoeff(), 2e-3) << home->position_rad.transpose();
  // Each shadow moved with its primary, mirrored, without fighting it.
  rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    EXPECT_NEAR(static_cast<int32_t>(e.ReadField(3, dxl::ct::kPresentPosition, 4)), 2048, 4);
    EXPECT_NEAR(static_cast<int32_t>(e.ReadField(5, dxl::ct::kPresentPosition, 4)), 2048, 4);
    EXPECT_EQ(e.ReadField(3, dxl::ct::kHardwareErrorStatus, 1), 0u);
  });

  goal.position_rad = SleepPose();
  auto sleep = MoveTo(*rig.arm, goal, 2e-3);
  ASSERT_THAT(sleep, IsOk());
  EXPECT_LT((sleep->position_rad - SleepPose()).cwiseAbs().maxCoeff(), 2e-3);
  rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    // Goal position written with the time-based profile.
    EXPECT_EQ(e.ReadField(2, dxl::ct::kGoalPosition, 4),
              static_cast<uint32_t>(dxl::RadToTick(-1.80)));
    EXPECT_EQ(e.ReadField(2, dxl::ct::kProfileVelocity, 4), 100u);
    EXPECT_EQ(e.ReadField(2, dxl::ct::kProfileAcceleration, 4), 25u);
    EXPECT_EQ(e.ReadField(3, dxl::ct::kHardwareErrorStatus, 1), 0u);
    EXPECT_EQ(e.ReadField(5, dxl::ct::kHardwareErrorStatus, 1), 0u);
  });
}

TEST(DynamixelArm, GripperOpensAndCloses) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  auto start = rig.arm->ReadState();
  ASSERT_THAT(start, IsOk());
  ArmGoal goal;
  goal.position_rad = start->position_rad;
  const auto drive = [&](GripperCommand::Mode mode, double effort) -> absl::StatusOr<ArmState> {
    goal.gripper.mode = mode;
    goal.gripper.effort_fraction = effort;
    absl::StatusOr<ArmState> s;
    for (int i = 0; i < 60; ++i) {
      if (absl::Status w = rig.arm->WriteGoal(goal); !w.ok()) return w;
      goal.gripper.mode = GripperCommand::Mode::kHold;  // keeps the last command
      absl::SleepFor(absl::Milliseconds(10));
      s = rig.arm->ReadState();
      if (!s.ok()) return s;
    }
    return s;
  };
  auto open = drive(GripperCommand::Mode::kOpen, 0.5);
  ASSERT_THAT(open, IsOk());
  EXPECT_NEAR(open->finger_position_m, dxl::kFingerMaxM, 1e-3);
  // At the end of travel the opening PWM is dropped.
  EXPECT_EQ(rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    return e.ReadField(9, dxl::ct::kGoalPwm, 2);
  }),
            0u);

  auto closed = drive(GripperCommand::Mode::kClose, 1.0);
  ASSERT_THAT(closed, IsOk());
  EXPECT_NEAR(closed->finger_position_m, dxl::kFingerMinM, 1e-3);
  // Full effort squeezes with close_pwm_max.
  EXPECT_EQ(rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    return static_cast<int16_t>(e.ReadField(9, dxl::ct::kGoalPwm, 2));
  }),
            -350);
  // The arm joints did not move meanwhile.
  EXPECT_LT((closed->position_rad - start->position_rad).cwiseAbs().maxCoeff(), 2e-3);
}

TEST(DynamixelArm, RejectsNonFiniteGoalsWithoutWriting) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  const int64_t writes = rig.arm->bus().stats().transactions;
  ArmGoal goal;
  goal.position_rad = SleepPose();
  goal.position_rad[2] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(rig.arm->WriteGoal(goal),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("goal.position_rad[2]")));
  goal.position_rad[2] = std::numeric_limits<double>::infinity();
  EXPECT_THAT(rig.arm->WriteGoal(goal),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not finite")));
  goal.position_rad = SleepPose();
  goal.gripper.effort_fraction = std::nan("");
  EXPECT_THAT(rig.arm->WriteGoal(goal),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("effort_fraction")));
  goal.gripper.effort_fraction = 0.5;
  goal.position_rad[0] = 4.0;
  EXPECT_THAT(rig.arm->WriteGoal(goal),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("goal.position_rad[0] = 4")));
  EXPECT_EQ(rig.arm->bus().stats().transactions, writes);
}

TEST(DynamixelArm, HaltHoldsThePresentPosition) {
  Rig rig = MakeRig({}, absl::Milliseconds(200));
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal goal;
  goal.position_rad = robot::JointVector::Zero();
  ASSERT_THAT(rig.arm->WriteGoal(goal), IsOk());
  absl::SleepFor(absl::Milliseconds(50));
  ASSERT_THAT(rig.arm->Halt(), IsOk());
  absl::SleepFor(absl::Seconds(1));  // SYNC_WRITE is not answered: let it land and settle
  // The goal is now where the arm was at the halt: part-way between sleep and home...
  const double goal_shoulder_rad = rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    return dxl::TickToRad(static_cast<int32_t>(e.ReadField(2, dxl::ct::kGoalPosition, 4)));
  });
  EXPECT_GT(std::abs(goal_shoulder_rad + 1.80), 0.1);
  EXPECT_GT(std::abs(goal_shoulder_rad), 0.1);
  // ...and the arm settled there instead of continuing home.
  auto later = rig.arm->ReadState();
  ASSERT_THAT(later, IsOk());
  EXPECT_NEAR(later->position_rad[robot::kShoulder], goal_shoulder_rad, 5e-3);
}

TEST(DynamixelArm, ReleaseTurnsTorqueOffAndIsIdempotent) {
  Rig rig = MakeRig();
  EXPECT_THAT(rig.arm->Release(), IsOk());  // before Connect
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  EXPECT_THAT(rig.arm->Release(), IsOk());
  EXPECT_THAT(rig.arm->Release(), IsOk());
  // A round trip after the (unanswered) SYNC_WRITE: it has been executed.
  ASSERT_THAT(rig.arm->ReadHardwareErrors(), IsOk());
  rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    for (uint8_t id = 1; id <= 9; ++id) EXPECT_EQ(e.ReadField(id, dxl::ct::kTorqueEnable, 1), 0u);
  });
  EXPECT_THAT(rig.arm->ReadState(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("not connected")));
}

TEST(DynamixelArm, RecoversFromDroppedAndCorruptedReplies) {
  dxl::EmulatorOptions faults;
  faults.drop_fraction = 0.05;
  faults.corrupt_fraction = 0.05;
  faults.seed = 3;
  Rig rig = MakeRig(faults);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  ArmGoal goal;
  goal.position_rad = robot::JointVector::Zero();
  auto home = MoveTo(*rig.arm, goal, 2e-3);
  ASSERT_THAT(home, IsOk());
  EXPECT_LT(home->position_rad.cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_GT(rig.arm->bus().stats().retries, 0);
  EXPECT_GT(rig.arm->bus().stats().crc_errors, 0);
  EXPECT_GT(rig.arm->bus().stats().timeouts, 0);
}

TEST(DynamixelArm, HardwareErrorReportedAndClearedByReboot) {
  dxl::EmulatorOptions faults;
  faults.hardware_error_id = 4;
  // Late enough that Connect finishes first even on a loaded machine.
  faults.hardware_error_after = absl::Seconds(1);
  Rig rig = MakeRig(faults);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  // The elbow overloads while the arm runs: reported, naming the servo; only its torque is
  // off, the other servos hold.
  absl::Status failure;
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while (failure.ok() && absl::Now() < deadline) {
    failure = rig.arm->ReadState().status();
    absl::SleepFor(absl::Milliseconds(10));
  }
  EXPECT_THAT(failure, StatusIs(absl::StatusCode::kFailedPrecondition,
                                HasSubstr("servo 4 (elbow) reports hardware error status 0x20 "
                                          "(overload)")));
  EXPECT_EQ(rig.arm->faults().size(), 1u);
  EXPECT_EQ(rig.arm->faults().at(4), dxl::kHwErrorOverload);
  rig.server->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    for (uint8_t id : {1, 2, 3, 6, 7, 8}) EXPECT_EQ(e.ReadField(id, dxl::ct::kTorqueEnable, 1), 1u);
    EXPECT_EQ(e.ReadField(4, dxl::ct::kTorqueEnable, 1), 0u);
  });
  // No new goals while a servo is faulted; Halt still holds the healthy ones.
  ArmGoal hold;
  hold.position_rad = SleepPose();
  EXPECT_THAT(rig.arm->WriteGoal(hold),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("servo 4 (elbow)")));
  EXPECT_THAT(rig.arm->Halt(), IsOk());
  auto health = rig.arm->ReadHealth();
  ASSERT_THAT(health, IsOk());
  EXPECT_FALSE(health->connected);
  ASSERT_EQ(health->faults.size(), 1u);
  EXPECT_EQ(health->faults[0].servo_id, 4);
  EXPECT_EQ(health->faults[0].joint, "elbow");
  EXPECT_EQ(health->faults[0].description, "overload");
  EXPECT_THAT(health->last_error, HasSubstr("servo 4 (elbow)"));
  auto errors = rig.arm->ReadHardwareErrors();
  ASSERT_THAT(errors, IsOk());
  EXPECT_EQ(errors->at(4), dxl::kHwErrorOverload);
  EXPECT_EQ(errors->at(1), 0);
  // Connect refuses while the error stands.
  EXPECT_THAT(rig.arm->Connect(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("servo 4 (elbow)")));
  // Reboot clears it; the arm connects again.
  EXPECT_THAT(rig.arm->Reboot(42), StatusIs(absl::StatusCode::kNotFound, HasSubstr("42")));
  ASSERT_THAT(rig.arm->Reboot(4), IsOk());
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  errors = rig.arm->ReadHardwareErrors();
  ASSERT_THAT(errors, IsOk());
  EXPECT_EQ(errors->at(4), 0);
  EXPECT_THAT(rig.arm->ReadState(), IsOk());
}

TEST(DynamixelArm, HardwareErrorAtConnectNamesTheServo) {
  dxl::EmulatorOptions faults;
  faults.hardware_error_id = 7;
  Rig rig = MakeRig(faults);
  EXPECT_THAT(rig.arm->Connect(),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("servo 7 (wrist_angle) reports hardware error status 0x20")));
}

TEST(DynamixelArm, SilentBusFailsUnavailableWithinBoundedTime) {
  dxl::EmulatorOptions faults;
  faults.silent_after = absl::Seconds(1);
  Rig rig = MakeRig(faults);
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  absl::Status failure;
  absl::Duration slowest;
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while (failure.ok() && absl::Now() < deadline) {
    const absl::Time t0 = absl::Now();
    failure = rig.arm->ReadState().status();
    slowest = std::max(slowest, absl::Now() - t0);
  }
  EXPECT_THAT(failure, StatusIs(absl::StatusCode::kUnavailable,
                                HasSubstr("no reply from servo 1 to SYNC_READ")));
  EXPECT_THAT(failure, StatusIs(absl::StatusCode::kUnavailable, HasSubstr("after 5 attempts")));
  // 5 attempts × (wire time + 50 ms margin) = 0.25 s, with slack for a loaded machine.
  EXPECT_LT(slowest, absl::Seconds(1));
  EXPECT_FALSE(rig.arm->connected());
}

TEST(DynamixelArm, MissingOrWrongServoNamesIt) {
  dxl::EmulatorOptions missing;
  missing.missing_id = 5;
  Rig rig = MakeRig(missing);
  EXPECT_THAT(rig.arm->Connect(),
              StatusIs(absl::StatusCode::kUnavailable,
                       HasSubstr("servo 5 (elbow_shadow) did not answer PING")));
  EXPECT_FALSE(rig.arm->connected());

  dxl::EmulatorOptions wrong;
  wrong.wrong_model_id = 8;
  Rig rig2 = MakeRig(wrong);
  EXPECT_THAT(rig2.arm->Connect(),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("servo 8 (wrist_rotate) has model number 1020, expected 1060")));
}

TEST(DynamixelArm, OneSyncReadAndOneSyncWritePerCycle) {
  Rig rig = MakeRig();
  ASSERT_THAT(rig.arm->Connect(), IsOk());
  const auto packets = [&] {
    return rig.server->WithEmulator(
        [](const dxl::Wx250sBusEmulator& e) { return e.stats().packets; });
  };
  const int64_t tx0 = rig.arm->bus().stats().transactions;
  const int64_t pk0 = packets();
  ArmGoal goal;
  goal.position_rad = SleepPose();
  for (int i = 0; i < 10; ++i) {
    ASSERT_THAT(rig.arm->ReadState(), IsOk());
    ASSERT_THAT(rig.arm->WriteGoal(goal), IsOk());
  }
  ASSERT_THAT(rig.arm->ReadState(), IsOk());  // a round trip: the last SYNC_WRITE has landed
  EXPECT_EQ(rig.arm->bus().stats().transactions - tx0, 21);
  EXPECT_EQ(rig.arm->bus().stats().retries, 0);
  EXPECT_EQ(packets() - pk0, 21);
}

TEST(DynamixelArm, NoServosAnsweringNamesTheFirstServo) {
  dxl::EmulatorOptions faults;
  faults.silent_after = absl::ZeroDuration();
  Rig rig = MakeRig(faults);
  EXPECT_THAT(rig.arm->Connect(), StatusIs(absl::StatusCode::kUnavailable,
                                           HasSubstr("servo 1 (waist) did not answer PING")));
}

TEST(DynamixelArm, MissingAndBusyPorts) {
  DynamixelArmOptions o;
  o.device = "/dev/clasp-no-such-tty";
  EXPECT_THAT(DynamixelArm::Open(o),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("/dev/clasp-no-such-tty")));
  o.baud = 12345;
  EXPECT_THAT(DynamixelArm::Open(o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("baud rate 12345")));
  // A second owner of the same bus is refused.
  Rig rig = MakeRig();
  auto second = DynamixelArm::Open(FastOptions(rig.server->device_path()));
  EXPECT_THAT(second, StatusIs(absl::StatusCode::kUnavailable,
                               HasSubstr(rig.server->device_path() + " is busy")));
  // Not a terminal.
  EXPECT_THAT(
      dxl::SerialPort::Open("/dev/null", 1'000'000),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("/dev/null is not a terminal")));
}

}  // namespace
}  // namespace clasp::controller
