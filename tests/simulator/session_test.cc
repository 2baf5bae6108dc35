// SessionManager: ids, exclusive leases, isolation, idle expiry, worlds on several threads.
#include "services/simulator/session_manager.h"

#include <cstring>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/wx250s.h"
#include "tests/status_matchers.h"

namespace clasp::sim {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

ResetRequest Scene(std::uint64_t seed) {
  ResetRequest r;
  r.seed = seed;
  r.num_objects = 4;
  return r;
}

ArmGoal Reach(double waist) {
  ArmGoal c;
  c.position_rad = robot::Wx250s().home_pose_rad;
  c.position_rad[robot::kWaist] = waist;
  c.gripper.mode = GripperCommand::Mode::kOpen;
  return c;
}

TEST(SessionManagerTest, SessionsAreIndependent) {
  SessionManager manager;
  auto a = manager.CreateSession();
  auto b = manager.CreateSession();
  ASSERT_THAT(a, IsOk());
  ASSERT_THAT(b, IsOk());
  EXPECT_NE(*a, *b);
  {
    auto la = manager.Acquire(*a);
    ASSERT_THAT(la, IsOk());
    ASSERT_THAT(la->world().Reset(Scene(1)), IsOk());
    ASSERT_THAT(la->world().StepControl(Reach(0.3)), IsOk());
  }
  {
    auto lb = manager.Acquire(*b);
    ASSERT_THAT(lb, IsOk());
    // b has no scene yet: a's Reset did not touch it.
    EXPECT_THAT(lb->world().GetGroundTruth(),
                StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("Reset")));
  }
  auto la = manager.Acquire(*a);
  ASSERT_THAT(la, IsOk());
  EXPECT_EQ(la->world().GetGroundTruth().value().control_step, 1);
}

TEST(SessionManagerTest, OneOwnerAtATimeAndUnknownIds) {
  SessionManager manager;
  const std::string id = *manager.CreateSession();
  auto lease = manager.Acquire(id);
  ASSERT_THAT(lease, IsOk());
  EXPECT_THAT(manager.TryAcquire(id),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("in use")));
  EXPECT_THAT(manager.Acquire("session-999"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("session_id")));
  EXPECT_THAT(manager.CloseSession("nope"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("session_id")));
  {
    auto moved = std::move(*lease);
    EXPECT_EQ(moved.id(), id);
  }
  EXPECT_THAT(manager.TryAcquire(id), IsOk());
  EXPECT_THAT(manager.CloseSession(id), IsOk());
  EXPECT_THAT(manager.Acquire(id), StatusIs(absl::StatusCode::kNotFound, HasSubstr(id)));
}

TEST(SessionManagerTest, IdleSessionsExpireButLeasedOnesDoNot) {
  absl::Time now = absl::FromUnixSeconds(1000);
  SessionOptions options;
  options.idle_timeout = absl::Seconds(60);
  options.max_sessions = 2;
  SessionManager manager(options, [&] { return now; });
  const std::string a = *manager.CreateSession();
  const std::string b = *manager.CreateSession();
  EXPECT_THAT(manager.CreateSession(),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("sessions")));
  now += absl::Seconds(30);
  { auto touch = manager.Acquire(b); }
  now += absl::Seconds(45);  // a idle 75 s, b idle 45 s
  {
    auto held = manager.Acquire(a);
    now += absl::Seconds(100);
    EXPECT_EQ(manager.ExpireIdle(), 1);  // b expires; a is leased
  }
  EXPECT_THAT(manager.Acquire(b), StatusIs(absl::StatusCode::kNotFound, HasSubstr(b)));
  EXPECT_THAT(manager.Acquire(a), IsOk());
  EXPECT_EQ(manager.SessionIds(), std::vector<std::string>{a});
}

// Worlds stepped concurrently on different threads give the same bits as alone.
TEST(SessionManagerTest, ConcurrentWorldsOnThreadsAreDeterministic) {
  auto run = [](SessionManager& m, const std::string& id, std::vector<double>* out) {
    auto lease = m.Acquire(id);
    ASSERT_THAT(lease, IsOk());
    ASSERT_THAT(lease->world().Reset(Scene(7)), IsOk());
    for (int k = 0; k < 15; ++k) {
      auto r = lease->world().StepControl(Reach(0.1 * k));
      ASSERT_THAT(r, IsOk());
      out->push_back(r->joints.position_rad[0]);
      const GroundTruth gt = lease->world().GetGroundTruth().value();
      for (size_t j = 0; j < gt.objects.size(); ++j) {
        for (int i = 0; i < 3; ++i) out->push_back(gt.objects[j].p_BCm[i]);
      }
    }
  };
  SessionManager manager;
  const std::string s0 = *manager.CreateSession(), s1 = *manager.CreateSession(),
                    s2 = *manager.CreateSession();
  std::vector<double> alone, t1, t2;
  run(manager, s0, &alone);
  std::thread a([&] { run(manager, s1, &t1); });
  std::thread b([&] { run(manager, s2, &t2); });
  a.join();
  b.join();
  ASSERT_EQ(alone.size(), t1.size());
  ASSERT_EQ(alone.size(), t2.size());
  EXPECT_EQ(std::memcmp(alone.data(), t1.data(), alone.size() * sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(alone.data(), t2.data(), alone.size() * sizeof(double)), 0);
}

}  // namespace
}  // namespace clasp::sim
