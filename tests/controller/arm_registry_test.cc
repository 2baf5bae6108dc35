// ArmRegistry against FakeArms: one arm per session, created on first use and reused, idle
// arms released on a later lookup (never while held), the session-id cap, and the busy rule
// (one motion at a time per arm; Stop halts the running motion or the idle arm).
#include "services/controller/arm_registry.h"

#include <map>
#include <memory>
#include <string>
#include <thread>
#include <utility>

#include "absl/synchronization/notification.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/controller/fake_arm.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::controller::testing::FakeArm;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

// A FakeArm that counts its releases in a counter that outlives it (the registry destroys a
// released arm).
class CountingArm : public FakeArm {
 public:
  CountingArm(FakeArm::Options options, int* releases) : FakeArm(options), releases_(releases) {}
  absl::Status Release() override {
    ++*releases_;
    return FakeArm::Release();
  }

 private:
  int* const releases_;
};

// The registry's factory and clock, with what they were asked for.
struct Rig {
  absl::Time now = absl::FromUnixSeconds(1000);
  std::map<std::string, int> created;    // factory calls by session id
  std::map<std::string, int> released;   // Release calls by session id
  std::map<std::string, FakeArm*> arms;  // the latest arm of each session
  absl::Status next_error;               // the factory's next answer, if not OK
  FakeArm::Options arm_options;

  ArmFactory factory() {
    return [this](const std::string& id) -> absl::StatusOr<std::unique_ptr<Arm>> {
      if (!next_error.ok()) return std::exchange(next_error, absl::OkStatus());
      ++created[id];
      auto arm = std::make_unique<CountingArm>(arm_options, &released[id]);
      arms[id] = arm.get();
      return arm;
    };
  }

  std::unique_ptr<ArmRegistry> Registry(absl::Duration idle_timeout,
                                        std::string default_session = "") {
    ArmRegistryOptions options;
    options.default_session = std::move(default_session);
    options.arm_idle_timeout = idle_timeout;
    options.clock = [this] { return now; };
    return std::make_unique<ArmRegistry>(factory(), options);
  }
};

// A motion that succeeds without moving the arm.
absl::StatusOr<ExecutionResult> NoMotion(MotionController&, const RunControl&) {
  return ExecutionResult{};
}

TEST(ArmRegistryTest, CreatesOneArmPerSessionOnFirstUseAndReusesIt) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  absl::StatusOr<ArmRegistry::Lease> a1 = registry->Acquire("session-1");
  ASSERT_THAT(a1, IsOk());
  absl::StatusOr<ArmRegistry::Lease> a2 = registry->Acquire("session-1");
  ASSERT_THAT(a2, IsOk());
  absl::StatusOr<ArmRegistry::Lease> b = registry->Acquire("session-2");
  ASSERT_THAT(b, IsOk());
  EXPECT_EQ(&a1->arm(), &a2->arm());
  EXPECT_EQ(&a1->arm(), rig.arms["session-1"]);
  EXPECT_EQ(&b->arm(), rig.arms["session-2"]);
  EXPECT_EQ(rig.created["session-1"], 1);
  EXPECT_EQ(rig.created["session-2"], 1);
  EXPECT_EQ(registry->size(), 2u);
}

TEST(ArmRegistryTest, AnEmptySessionIdMeansTheDefaultSession) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration(), "session-7");
  absl::StatusOr<ArmRegistry::Lease> unnamed = registry->Acquire("");
  ASSERT_THAT(unnamed, IsOk());
  absl::StatusOr<ArmRegistry::Lease> named = registry->Acquire("session-7");
  ASSERT_THAT(named, IsOk());
  EXPECT_EQ(&unnamed->arm(), &named->arm());
  EXPECT_EQ(rig.created.size(), 1u);
  EXPECT_EQ(rig.created["session-7"], 1);
}

TEST(ArmRegistryTest, ReleasesArmsIdlePastTheTimeoutOnTheNextLookupOfAnotherSession) {
  Rig rig;
  auto registry = rig.Registry(absl::Minutes(2));
  ASSERT_THAT(registry->Acquire("session-1"), IsOk());
  rig.now += absl::Minutes(1);
  ASSERT_THAT(registry->Acquire("session-2"), IsOk());
  // session-1 idle 1 min: kept.
  EXPECT_EQ(rig.released["session-1"], 0);
  EXPECT_EQ(registry->size(), 2u);

  rig.now += absl::Minutes(1) + absl::Seconds(1);
  ASSERT_THAT(registry->Acquire("session-2"), IsOk());
  // session-1 idle 2 min 1 s: released; session-2 is the one looked up.
  EXPECT_EQ(rig.released["session-1"], 1);
  EXPECT_EQ(rig.released["session-2"], 0);
  EXPECT_EQ(registry->size(), 1u);

  // Its next use creates it again.
  ASSERT_THAT(registry->Acquire("session-1"), IsOk());
  EXPECT_EQ(rig.created["session-1"], 2);
}

TEST(ArmRegistryTest, AnArmLookedUpAfterLongIdleIsReusedNotReleased) {
  Rig rig;
  auto registry = rig.Registry(absl::Minutes(2));
  ASSERT_THAT(registry->Acquire("session-1"), IsOk());
  rig.now += absl::Hours(1);
  ASSERT_THAT(registry->Acquire("session-1"), IsOk());
  EXPECT_EQ(rig.created["session-1"], 1);
  EXPECT_EQ(rig.released["session-1"], 0);
}

TEST(ArmRegistryTest, AHeldArmIsNeverReleasedAsIdle) {
  Rig rig;
  auto registry = rig.Registry(absl::Minutes(2));
  absl::StatusOr<ArmRegistry::Lease> held = registry->Acquire("session-1");
  ASSERT_THAT(held, IsOk());
  rig.now += absl::Hours(1);
  ASSERT_THAT(registry->Acquire("session-2"), IsOk());
  EXPECT_EQ(rig.released["session-1"], 0);
  EXPECT_EQ(registry->size(), 2u);
}

TEST(ArmRegistryTest, AZeroTimeoutNeverReleases) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  ASSERT_THAT(registry->Acquire("session-1"), IsOk());
  rig.now += absl::Hours(24);
  ASSERT_THAT(registry->Acquire("session-2"), IsOk());
  EXPECT_EQ(rig.released["session-1"], 0);
  EXPECT_EQ(registry->size(), 2u);
}

TEST(ArmRegistryTest, ReleasesEveryArmWhenDestroyed) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  ASSERT_THAT(registry->Acquire("session-1"), IsOk());
  ASSERT_THAT(registry->Acquire("session-2"), IsOk());
  registry.reset();
  EXPECT_EQ(rig.released["session-1"], 1);
  EXPECT_EQ(rig.released["session-2"], 1);
}

TEST(ArmRegistryTest, RefusesASessionIdLongerThan128BytesBeforeTheFactorySeesIt) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  EXPECT_THAT(registry->Acquire(std::string(129, 's')),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("sim_session_id: 129 bytes, at most 128")));
  EXPECT_TRUE(rig.created.empty());
  EXPECT_THAT(registry->Acquire(std::string(128, 's')), IsOk());
}

TEST(ArmRegistryTest, AFactoryErrorPassesThroughAndTheNextLookupTriesAgain) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  rig.next_error = absl::UnavailableError("simulator at 127.0.0.1:1 is unreachable");
  EXPECT_THAT(registry->Acquire("session-1"),
              StatusIs(absl::StatusCode::kUnavailable, HasSubstr("unreachable")));
  EXPECT_EQ(registry->size(), 0u);
  EXPECT_THAT(registry->Acquire("session-1"), IsOk());
  EXPECT_EQ(rig.created["session-1"], 1);
}

TEST(ArmRegistryTest, OneMotionAtATimePerArmAndASecondOneIsRefusedWithoutRunning) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  absl::StatusOr<ArmRegistry::Lease> lease = registry->Acquire("session-1");
  ASSERT_THAT(lease, IsOk());

  // The first motion blocks until the test lets it finish.
  absl::Notification started;
  absl::Notification finish;
  absl::StatusOr<ExecutionResult> first;
  std::thread runner([&] {
    first = registry->RunMotion(*lease, PlannerConfig{}, RunControl{},
                                [&](MotionController&, const RunControl&) {
                                  started.Notify();
                                  finish.WaitForNotification();
                                  return absl::StatusOr<ExecutionResult>(ExecutionResult{});
                                });
  });
  started.WaitForNotification();

  // A second motion on the same arm, through another lease of the session: refused, not run.
  absl::StatusOr<ArmRegistry::Lease> again = registry->Acquire("session-1");
  ASSERT_THAT(again, IsOk());
  bool second_ran = false;
  EXPECT_THAT(registry->RunMotion(*again, PlannerConfig{}, RunControl{},
                                  [&](MotionController&, const RunControl&) {
                                    second_ran = true;
                                    return absl::StatusOr<ExecutionResult>(ExecutionResult{});
                                  }),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("the arm is busy with another motion")));
  EXPECT_FALSE(second_ran);

  // Another session's arm is not busy.
  absl::StatusOr<ArmRegistry::Lease> other = registry->Acquire("session-2");
  ASSERT_THAT(other, IsOk());
  EXPECT_THAT(registry->RunMotion(*other, PlannerConfig{}, RunControl{}, NoMotion), IsOk());

  finish.Notify();
  runner.join();
  EXPECT_THAT(first, IsOk());
  // Once the first motion is done the arm takes the next one.
  EXPECT_THAT(registry->RunMotion(*lease, PlannerConfig{}, RunControl{}, NoMotion), IsOk());
}

TEST(ArmRegistryTest, AMotionsErrorIsItsResult) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  absl::StatusOr<ArmRegistry::Lease> lease = registry->Acquire("session-1");
  ASSERT_THAT(lease, IsOk());
  EXPECT_THAT(registry->RunMotion(*lease, PlannerConfig{}, RunControl{},
                                  [](MotionController&, const RunControl&) {
                                    return absl::StatusOr<ExecutionResult>(
                                        absl::OutOfRangeError("unreachable: x = 2 m"));
                                  }),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("unreachable")));
}

TEST(ArmRegistryTest, StopHaltsTheRunningMotionThroughItsExecutor) {
  Rig rig;
  rig.arm_options.control_period = absl::Milliseconds(20);
  auto registry = rig.Registry(absl::ZeroDuration());
  absl::StatusOr<ArmRegistry::Lease> lease = registry->Acquire("session-1");
  ASSERT_THAT(lease, IsOk());
  FakeArm& arm = *rig.arms["session-1"];

  // Sleep pose to home at a tenth of the speed limits, paced in wall time: several seconds.
  absl::StatusOr<ExecutionResult> result;
  std::thread runner([&] {
    result = registry->RunMotion(
        *lease, PlannerConfig{}, RunControl{}, [](MotionController& mc, const RunControl& control) {
          return mc.MoveToJoints(robot::Wx250s().home_pose_rad, 0.1, {}, control);
        });
  });
  ASSERT_TRUE(arm.WaitForGoals(3, absl::Seconds(10)));
  EXPECT_THAT(registry->Stop(*lease), IsOk());
  runner.join();
  EXPECT_THAT(result, StatusIs(absl::StatusCode::kAborted, ::testing::_));
  EXPECT_GE(arm.halt_count(), 1);
}

TEST(ArmRegistryTest, StopOnAnIdleArmHaltsItDirectly) {
  Rig rig;
  auto registry = rig.Registry(absl::ZeroDuration());
  absl::StatusOr<ArmRegistry::Lease> lease = registry->Acquire("session-1");
  ASSERT_THAT(lease, IsOk());
  EXPECT_EQ(rig.arms["session-1"]->halt_count(), 0);
  EXPECT_THAT(registry->Stop(*lease), IsOk());
  EXPECT_EQ(rig.arms["session-1"]->halt_count(), 1);
  EXPECT_EQ(rig.arms["session-1"]->num_goals(), 0);
}

}  // namespace
}  // namespace clasp::controller
