#include <atomic>
#include <thread>
#include <vector>

#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/coordinator/cancel.h"
#include "services/coordinator/stage_call.h"
#include "services/coordinator/task_event.h"
#include "services/coordinator/worker_pool.h"
#include "tests/status_matchers.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

TEST(CancelToken, ChildFollowsParentButNotTheOtherWay) {
  CancelToken parent;
  CancelToken child = parent.Child();
  CancelToken grandchild = child.Child();
  CancelToken copy = child;
  child.Cancel();
  EXPECT_TRUE(copy.cancelled());
  EXPECT_TRUE(grandchild.cancelled());
  EXPECT_FALSE(parent.cancelled());
  CancelToken other = parent.Child();
  parent.Cancel();
  EXPECT_TRUE(other.cancelled());
}

TEST(CancelToken, SleepForEndsEarlyOnCancel) {
  CancelToken token;
  EXPECT_TRUE(token.SleepFor(absl::Milliseconds(2)));
  std::thread t([token] {
    absl::SleepFor(absl::Milliseconds(20));
    token.Cancel();
  });
  const absl::Time start = absl::Now();
  EXPECT_FALSE(token.SleepFor(absl::Seconds(10)));
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
  t.join();
}

TEST(CallStage, RetriesUnavailableWithGrowingBackoff) {
  RetryPolicy policy;
  policy.max_tries = 4;
  policy.initial_backoff = absl::Milliseconds(10);
  policy.multiplier = 2.0;
  std::vector<absl::Time> calls;
  const absl::Status s = CallStage("reasoner", absl::Seconds(1), absl::InfiniteFuture(), policy,
                                   CancelToken(), [&](absl::Time) {
                                     calls.push_back(absl::Now());
                                     return absl::UnavailableError("down");
                                   });
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kUnavailable,
                          HasSubstr("reasoner: unavailable after 4 tries: down")));
  ASSERT_EQ(calls.size(), 4u);
  // Gaps of about 10, 20 and 40 ms.
  EXPECT_GE(calls[1] - calls[0], absl::Milliseconds(9));
  EXPECT_GE(calls[2] - calls[1], absl::Milliseconds(19));
  EXPECT_GE(calls[3] - calls[2], absl::Milliseconds(39));
}

TEST(CallStage, DoesNotRetryOtherErrorsAndPassesTheDeadline) {
  int calls = 0;
  absl::Time seen = absl::InfinitePast();
  const absl::Time before = absl::Now();
  const absl::StatusOr<int> r =
      CallStage("judger", absl::Seconds(3), absl::InfiniteFuture(), RetryPolicy(), CancelToken(),
                [&](absl::Time deadline) -> absl::StatusOr<int> {
                  ++calls;
                  seen = deadline;
                  return absl::InvalidArgumentError("target_id 9 not in scene");
                });
  EXPECT_THAT(r, StatusIs(absl::StatusCode::kInvalidArgument,
                          HasSubstr("judger: target_id 9 not in scene")));
  EXPECT_EQ(calls, 1);
  EXPECT_GE(seen, before + absl::Seconds(3));
  EXPECT_LE(seen, absl::Now() + absl::Seconds(3));
}

TEST(CallStage, TaskDeadlineCapsTheCallDeadline) {
  const absl::Time task_deadline = absl::Now() + absl::Milliseconds(100);
  absl::Time seen;
  ASSERT_THAT(CallStage("camera", absl::Hours(1), task_deadline, RetryPolicy(), CancelToken(),
                        [&](absl::Time deadline) {
                          seen = deadline;
                          return absl::OkStatus();
                        }),
              IsOk());
  EXPECT_EQ(seen, task_deadline);
  EXPECT_THAT(
      CallStage("camera", absl::Hours(1), absl::Now() - absl::Seconds(1), RetryPolicy(),
                CancelToken(), [&](absl::Time) { return absl::OkStatus(); }),
      StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("camera: task deadline passed")));
}

TEST(CallStage, CancelledTokenStopsBeforeCalling) {
  CancelToken token;
  token.Cancel();
  int calls = 0;
  EXPECT_THAT(
      CallStage("controller", absl::Seconds(1), absl::InfiniteFuture(), RetryPolicy(), token,
                [&](absl::Time) {
                  ++calls;
                  return absl::OkStatus();
                }),
      StatusIs(absl::StatusCode::kCancelled, HasSubstr("controller: cancelled")));
  EXPECT_EQ(calls, 0);
}

TEST(WorkerPool, RunsJobsConcurrentlyAndDrainsOnDestruction) {
  std::atomic<int> done{0};
  std::atomic<int> running{0}, peak{0};
  {
    WorkerPool pool(3);
    EXPECT_EQ(pool.num_threads(), 3);
    for (int i = 0; i < 6; ++i) {
      pool.Post([&] {
        const int now = ++running;
        int p = peak.load();
        while (now > p && !peak.compare_exchange_weak(p, now)) {
        }
        absl::SleepFor(absl::Milliseconds(20));
        --running;
        ++done;
      });
    }
    std::future<int> f = pool.Submit([] { return 41 + 1; });
    EXPECT_EQ(f.get(), 42);
  }
  EXPECT_EQ(done.load(), 6);
  EXPECT_GE(peak.load(), 2);
  EXPECT_LE(peak.load(), 3);
}

TEST(TaskEventJson, RejectsGarbage) {
  EXPECT_THAT(TaskEventFromJson("not json"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not an object")));
  EXPECT_THAT(TaskEventFromJson("{\"sequence\": 1}"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("event json")));
  TaskEvent e;
  e.stage = EventStage::kSpeculationDiscarded;
  e.code = absl::StatusCode::kCancelled;
  absl::StatusOr<TaskEvent> back = TaskEventFromJson(TaskEventToJson(e));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->stage, EventStage::kSpeculationDiscarded);
  EXPECT_EQ(back->code, absl::StatusCode::kCancelled);
  EXPECT_EQ(back->start, absl::InfinitePast());
}

}  // namespace
}  // namespace clasp::coordinator
