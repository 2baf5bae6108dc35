#include "services/coordinator/task_manager.h"

#include <atomic>
#include <deque>
#include <filesystem>
#include <memory>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/robot/wx250s.h"
#include "tests/coordinator/fake_stages.h"
#include "tests/status_matchers.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using fakes::FakeObject;
using fakes::FakeWorld;
using fakes::GraspScript;
using ::testing::HasSubstr;
using ::testing::SizeIs;

constexpr char kHammerTask[] = "put the hammer in the tools zone";

std::string FreshDir(const std::string& name) {
  const std::string dir = absl::StrCat(::testing::TempDir(), "/coord_", name, "_", getpid(), "_",
                                       absl::ToUnixNanos(absl::Now()));
  std::filesystem::remove_all(dir);
  return dir;
}

FakeObject Hammer(int id = 7) {
  FakeObject o;
  o.id = id;
  o.object_class = ObjectClass::kHammer;
  o.p_B = Eigen::Vector2d(0.30, -0.10);
  return o;
}

// A world whose every pick takes about `motion` of arm time (split over the 8 phases).
std::shared_ptr<FakeWorld> World(absl::Duration motion = absl::Milliseconds(8),
                                 std::vector<FakeObject> objects = {Hammer()}) {
  fakes::FakeLatencies l;
  l.approach = l.descend = l.close = l.lift = l.transport = l.place = l.release = l.retreat =
      fakes::Fixed(motion / 8);
  return std::make_shared<FakeWorld>(std::move(objects), fakes::DefaultZones(), l);
}

TaskManagerOptions Options(const std::string& dir) {
  TaskManagerOptions o;
  o.data_dir = dir;
  o.worker_threads = 2;
  o.stage_threads = 2;
  o.retry.initial_backoff = absl::Milliseconds(1);
  return o;
}

TaskSpec Spec(const std::string& robot = "r1", const std::string& client = "c1") {
  TaskSpec s;
  s.instruction = kHammerTask;
  s.robot = robot;
  s.client_id = client;
  return s;
}

// Waits until the task is RUNNING (or ended); false after 5 s.
bool WaitRunning(const TaskManager& m, const std::string& id) {
  const absl::Time end = absl::Now() + absl::Seconds(5);
  while (absl::Now() < end) {
    absl::StatusOr<TaskRecord> r = m.Get(id);
    if (r.ok() && r->state != TaskState::kQueued) return true;
    absl::SleepFor(absl::Milliseconds(1));
  }
  return false;
}

TEST(TaskManager, SubmittedTaskRunsToSuccessAndStreamsEvents) {
  auto world = World();
  absl::StatusOr<std::unique_ptr<TaskManager>> m =
      TaskManager::Create(Options(FreshDir("success")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> id = (*m)->Submit(Spec());
  ASSERT_TRUE(id.ok()) << id.status();
  absl::StatusOr<TaskRecord> done = (*m)->WaitUntilDone(*id, absl::Seconds(10));
  ASSERT_TRUE(done.ok()) << done.status();
  EXPECT_EQ(done->state, TaskState::kSucceeded);
  EXPECT_EQ(done->reason, "placed hammer in the tools zone after 1 attempt(s)");
  EXPECT_EQ(done->attempts, 1);
  EXPECT_EQ(done->objects_placed, 1);
  EXPECT_LE(done->created, done->started);
  EXPECT_LE(done->started, done->finished);

  std::vector<TaskEvent> events;
  ASSERT_THAT((*m)->Watch(*id, 0,
                          [&](const TaskEvent& e) {
                            events.push_back(e);
                            return true;
                          }),
              IsOk());
  ASSERT_GE(events.size(), 10u);
  for (size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].sequence, static_cast<int64_t>(i + 1));
    EXPECT_EQ(events[i].task_id, *id);
  }
  EXPECT_EQ(events.front().stage, EventStage::kTaskStarted);
  EXPECT_EQ(events.back().stage, EventStage::kTaskFinished);

  // From a sequence number: only the tail.
  std::vector<int64_t> tail;
  ASSERT_THAT((*m)->Watch(*id, events.size() - 1,
                          [&](const TaskEvent& e) {
                            tail.push_back(e.sequence);
                            return true;
                          }),
              IsOk());
  EXPECT_EQ(tail, (std::vector<int64_t>{static_cast<int64_t>(events.size()) - 1,
                                        static_cast<int64_t>(events.size())}));
}

TEST(TaskManager, WatchDeliversLiveEventsUntilTheEnd) {
  auto world = World(absl::Milliseconds(200));
  auto m = TaskManager::Create(Options(FreshDir("live")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> id = (*m)->Submit(Spec());
  ASSERT_TRUE(id.ok());
  std::vector<EventStage> stages;
  int64_t last = 0;
  ASSERT_THAT((*m)->Watch(*id, 1,
                          [&](const TaskEvent& e) {
                            EXPECT_EQ(e.sequence, last + 1);
                            last = e.sequence;
                            stages.push_back(e.stage);
                            return true;
                          }),
              IsOk());
  ASSERT_FALSE(stages.empty());
  EXPECT_EQ(stages.back(), EventStage::kTaskFinished);
  EXPECT_EQ((*m)->Get(*id)->state, TaskState::kSucceeded);
}

TEST(TaskManager, RejectsBadInputWithoutDisturbingRunningTask) {
  auto world = World(absl::Milliseconds(150));
  auto m = TaskManager::Create(Options(FreshDir("bad")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> good = (*m)->Submit(Spec());
  ASSERT_TRUE(good.ok());
  ASSERT_TRUE(WaitRunning(**m, *good));

  TaskSpec s = Spec();
  s.instruction = "";
  EXPECT_THAT((*m)->Submit(s),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("instruction is empty")));
  s.instruction = std::string(501, 'a');
  EXPECT_THAT((*m)->Submit(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                        HasSubstr("instruction is 501 characters")));
  s = Spec("r9");
  EXPECT_THAT((*m)->Submit(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                        HasSubstr("robot 'r9' is not one of: r1")));
  s = Spec();
  s.max_attempts = 0;
  EXPECT_THAT((*m)->Submit(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                        HasSubstr("max_attempts must be in [1, 10], got 0")));
  s.max_attempts = 11;
  EXPECT_THAT((*m)->Submit(s), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("got 11")));
  s = Spec();
  s.deadline = absl::Now() - absl::Seconds(1);
  EXPECT_THAT((*m)->Submit(s), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("deadline")));
  EXPECT_THAT((*m)->Get("task-nope"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("task_id 'task-nope'")));
  EXPECT_THAT((*m)->Cancel("task-nope"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("task_id")));
  EXPECT_THAT((*m)->Watch("task-nope", 0, [](const TaskEvent&) { return true; }),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("task_id")));
  EXPECT_THAT((*m)->Watch(*good, -1, [](const TaskEvent&) { return true; }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("from_sequence")));

  absl::StatusOr<TaskRecord> done = (*m)->WaitUntilDone(*good, absl::Seconds(10));
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->state, TaskState::kSucceeded);
  EXPECT_EQ((*m)->List().size(), 1u);  // nothing else was queued
  EXPECT_EQ(world->stats().executes, 1);
}

TEST(TaskManager, IdempotentResubmissionReturnsTheSameTask) {
  auto world = World();
  auto m = TaskManager::Create(Options(FreshDir("idem")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  TaskSpec s = Spec();
  s.idempotency_key = "k-1";
  absl::StatusOr<std::string> a = (*m)->Submit(s);
  absl::StatusOr<std::string> b = (*m)->Submit(s);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a, *b);
  // Another client may use the same key for its own task.
  TaskSpec other = s;
  other.client_id = "c2";
  absl::StatusOr<std::string> c = (*m)->Submit(other);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(*c, *a);
  // Same key, different request: refused.
  TaskSpec changed = s;
  changed.instruction = "put the hammer in the toys zone";
  EXPECT_THAT((*m)->Submit(changed),
              StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("idempotency_key 'k-1'")));
  ASSERT_TRUE((*m)->WaitUntilDone(*a, absl::Seconds(10)).ok());
  ASSERT_TRUE((*m)->WaitUntilDone(*c, absl::Seconds(10)).ok());
  EXPECT_EQ((*m)->List().size(), 2u);
}

TEST(TaskManager, PerClientQueueLimit) {
  auto world = World(absl::Milliseconds(200));
  TaskManagerOptions o = Options(FreshDir("limit"));
  o.max_queued_per_client = 2;
  auto m = TaskManager::Create(o, {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> running = (*m)->Submit(Spec());
  ASSERT_TRUE(running.ok());
  ASSERT_TRUE(WaitRunning(**m, *running));
  ASSERT_TRUE((*m)->Submit(Spec()).ok());
  ASSERT_TRUE((*m)->Submit(Spec()).ok());
  EXPECT_THAT((*m)->Submit(Spec()),
              StatusIs(absl::StatusCode::kResourceExhausted,
                       HasSubstr("client_id 'c1' already has 2 queued tasks (limit 2)")));
  EXPECT_TRUE((*m)->Submit(Spec("r1", "c2")).ok());  // other clients unaffected
  EXPECT_EQ((*m)->List(TaskState::kQueued).size(), 3u);
  EXPECT_EQ((*m)->List(TaskState::kRunning).size(), 1u);
  for (const TaskRecord& r : (*m)->List()) (void)(*m)->Cancel(r.id);
}

TEST(TaskManager, OneTaskPerRobotAndRobotsInParallel) {
  auto w1 = World(absl::Milliseconds(80), {Hammer(1), Hammer(2)});
  auto w2 = World(absl::Milliseconds(80), {Hammer(1), Hammer(2)});
  auto m = TaskManager::Create(Options(FreshDir("robots")),
                               {w1->MakeStages("r1"), w2->MakeStages("r2")});
  ASSERT_TRUE(m.ok()) << m.status();
  std::vector<std::string> ids;
  for (const char* robot : {"r1", "r2", "r1", "r2"}) {
    absl::StatusOr<std::string> id = (*m)->Submit(Spec(robot));
    ASSERT_TRUE(id.ok()) << id.status();
    ids.push_back(*id);
  }
  std::vector<TaskRecord> done;
  for (const std::string& id : ids) {
    absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(id, absl::Seconds(10));
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->state, TaskState::kSucceeded) << r->reason;
    done.push_back(*r);
  }
  // Same robot: strictly one after the other, in submission order.
  EXPECT_LE(done[0].finished, done[2].started);
  EXPECT_LE(done[1].finished, done[3].started);
  // Different robots: their first tasks overlapped in time.
  EXPECT_LT(done[0].started, done[1].finished);
  EXPECT_LT(done[1].started, done[0].finished);
  EXPECT_EQ(w1->stats().executes, 2);
  EXPECT_EQ(w2->stats().executes, 2);
}

TEST(TaskManager, CancelRunningTaskStopsTheController) {
  fakes::FakeLatencies l;
  l.transport = fakes::Fixed(absl::Seconds(20));
  auto world =
      std::make_shared<FakeWorld>(std::vector<FakeObject>{Hammer()}, fakes::DefaultZones(), l);
  auto m = TaskManager::Create(Options(FreshDir("cancel")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> id = (*m)->Submit(Spec());
  ASSERT_TRUE(id.ok());
  ASSERT_TRUE(WaitRunning(**m, *id));
  // Let the arm get into its long transport.
  while (world->stats().executes == 0) absl::SleepFor(absl::Milliseconds(1));
  absl::SleepFor(absl::Milliseconds(20));
  const absl::Time start = absl::Now();
  ASSERT_THAT((*m)->Cancel(*id), IsOk());
  absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(*id, absl::Seconds(5));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
  EXPECT_EQ(r->state, TaskState::kCancelled);
  EXPECT_EQ(r->reason, "cancelled by client");
  EXPECT_GE(world->stats().stops, 1);
  EXPECT_EQ(world->stats().sleeps, 0);
  EXPECT_THAT((*m)->Cancel(*id),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("CANCELLED")));
}

TEST(TaskManager, CancelQueuedTaskNeverRunsIt) {
  auto world = World(absl::Milliseconds(150));
  auto m = TaskManager::Create(Options(FreshDir("cancelq")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> first = (*m)->Submit(Spec());
  absl::StatusOr<std::string> second = (*m)->Submit(Spec());
  ASSERT_TRUE(first.ok() && second.ok());
  ASSERT_TRUE(WaitRunning(**m, *first));
  ASSERT_THAT((*m)->Cancel(*second), IsOk());
  EXPECT_EQ((*m)->Get(*second)->state, TaskState::kCancelled);
  ASSERT_TRUE((*m)->WaitUntilDone(*first, absl::Seconds(10)).ok());
  EXPECT_EQ(world->stats().executes, 1);
}

TEST(TaskManager, FailedStageGivesClearReason) {
  auto world = World();
  world->InjectFailures(fakes::FakeStage::kReason, 1000, absl::StatusCode::kUnavailable);
  auto m = TaskManager::Create(Options(FreshDir("fail")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> id = (*m)->Submit(Spec());
  ASSERT_TRUE(id.ok());
  absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(*id, absl::Seconds(10));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, TaskState::kFailed);
  EXPECT_THAT(r->reason, HasSubstr("UNAVAILABLE: reasoner: unavailable after 6 tries"));
}

TEST(TaskManager, RestartRequeuesQueuedAndFailsInterruptedTasks) {
  const std::string dir = FreshDir("restart");
  std::string running_id, queued_id;
  {
    // The first task blocks in a 20 s transport; the second waits behind it.
    fakes::FakeLatencies l;
    l.transport = fakes::Fixed(absl::Seconds(20));
    auto slow =
        std::make_shared<FakeWorld>(std::vector<FakeObject>{Hammer()}, fakes::DefaultZones(), l);
    auto m = TaskManager::Create(Options(dir), {slow->MakeStages("r1")});
    ASSERT_TRUE(m.ok()) << m.status();
    TaskSpec s = Spec();
    s.idempotency_key = "first";
    absl::StatusOr<std::string> a = (*m)->Submit(s);
    absl::StatusOr<std::string> b = (*m)->Submit(Spec());
    ASSERT_TRUE(a.ok() && b.ok());
    running_id = *a;
    queued_id = *b;
    ASSERT_TRUE(WaitRunning(**m, running_id));
    (*m)->Shutdown();  // as if the process went away mid-task
    EXPECT_EQ((*m)->Get(running_id)->state, TaskState::kRunning);
  }
  {
    auto fast = World();
    auto m = TaskManager::Create(Options(dir), {fast->MakeStages("r1")});
    ASSERT_TRUE(m.ok()) << m.status();
    absl::StatusOr<TaskRecord> interrupted = (*m)->Get(running_id);
    ASSERT_TRUE(interrupted.ok());
    EXPECT_EQ(interrupted->state, TaskState::kFailed);
    // Its robot is a new one (a new world): the task cannot resume.
    EXPECT_EQ(interrupted->reason,
              "interrupted by restart; not resumed: the robot's world did not survive the restart");
    absl::StatusOr<TaskRecord> requeued = (*m)->WaitUntilDone(queued_id, absl::Seconds(10));
    ASSERT_TRUE(requeued.ok()) << requeued.status();
    EXPECT_EQ(requeued->state, TaskState::kSucceeded);
    EXPECT_EQ(fast->stats().executes, 1);
    // The idempotency key survived the restart.
    TaskSpec s = Spec();
    s.idempotency_key = "first";
    EXPECT_EQ(*(*m)->Submit(s), running_id);
    // Stored events of the interrupted task replay, ending with the restart verdict.
    std::vector<TaskEvent> events;
    ASSERT_THAT((*m)->Watch(running_id, 0,
                            [&](const TaskEvent& e) {
                              events.push_back(e);
                              return true;
                            }),
                IsOk());
    ASSERT_GE(events.size(), 3u);
    EXPECT_EQ(events.front().stage, EventStage::kTaskStarted);
    EXPECT_EQ(events.back().stage, EventStage::kTaskFinished);
    EXPECT_EQ(events.back().message, interrupted->reason);
    for (size_t i = 0; i < events.size(); ++i) EXPECT_EQ(events[i].sequence, int64_t(i + 1));
    // Only the restart's verdict ended it (the loop cut short by Shutdown recorded none), and
    // it carries the state the task was failed with.
    EXPECT_EQ(events.back().task_state, TaskState::kFailed);
    for (size_t i = 0; i + 1 < events.size(); ++i) {
      EXPECT_NE(events[i].stage, EventStage::kTaskFinished) << i;
      EXPECT_EQ(events[i].task_state, TaskState::kRunning) << i;
    }
    // New tasks get later submission order than the recovered ones.
    absl::StatusOr<std::string> next = (*m)->Submit(Spec());
    ASSERT_TRUE(next.ok());
    EXPECT_GT((*m)->Get(*next)->submit_order, (*m)->Get(queued_id)->submit_order);
    ASSERT_TRUE((*m)->WaitUntilDone(*next, absl::Seconds(10)).ok());
  }
}

// A restart in the middle of a task, on a robot whose world is kept (the same FakeWorld, as a
// re-attached simulator session): the manager shut down during `interrupt_during` of the first
// attempt, and a new manager over the same world. Returns the task's id; `world` is the world.
struct Interrupted {
  std::string id;
  std::shared_ptr<FakeWorld> world;
};
Interrupted InterruptMidTask(const std::string& dir, fakes::FakeLatencies l, bool during_motion,
                             int max_attempts = 3) {
  auto world =
      std::make_shared<FakeWorld>(std::vector<FakeObject>{Hammer()}, fakes::DefaultZones(), l);
  auto m = TaskManager::Create(Options(dir), {world->MakeStages("r1")});
  EXPECT_TRUE(m.ok()) << m.status();
  TaskSpec spec = Spec();
  spec.max_attempts = max_attempts;
  absl::StatusOr<std::string> id = (*m)->Submit(spec);
  EXPECT_TRUE(id.ok());
  EXPECT_TRUE(WaitRunning(**m, *id));
  const absl::Time give_up = absl::Now() + absl::Seconds(5);
  // While reasoning (perceived, the arm asleep), or once the grasp has begun.
  while (absl::Now() < give_up &&
         (during_motion ? world->stats().executes < 1 : world->stats().perceives < 1)) {
    absl::SleepFor(absl::Milliseconds(1));
  }
  absl::SleepFor(absl::Milliseconds(50));
  (*m)->Shutdown();
  return {*id, world};
}

std::vector<TaskEvent> EventsOf(const TaskManager& m, const std::string& id) {
  std::vector<TaskEvent> events;
  EXPECT_THAT(m.Watch(id, 0,
                      [&](const TaskEvent& e) {
                        events.push_back(e);
                        return true;
                      }),
              IsOk());
  return events;
}

const TaskEvent* FindStage(const std::vector<TaskEvent>& events, EventStage stage) {
  for (const TaskEvent& e : events) {
    if (e.stage == stage) return &e;
  }
  return nullptr;
}

TEST(TaskManager, ResumesATaskInterruptedWithTheArmAsleep) {
  const std::string dir = FreshDir("resume");
  fakes::FakeLatencies l;
  l.reason = fakes::Fixed(absl::Milliseconds(400));
  Interrupted t = InterruptMidTask(dir, l, /*during_motion=*/false);
  ASSERT_EQ(t.world->stats().executes, 0);
  RobotStages stages = t.world->MakeStages("r1");
  stages.world_kept_across_restart = true;
  auto m = TaskManager::Create(Options(dir), {stages});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(t.id, absl::Seconds(10));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->state, TaskState::kSucceeded) << r->reason;
  EXPECT_EQ(r->attempts, 1);  // the interrupted attempt had not moved the arm: not spent
  EXPECT_EQ(t.world->stats().executes, 1);
  EXPECT_TRUE(t.world->object(7).p_B.isApprox(fakes::DefaultZones()[2].center_B));
  const std::vector<TaskEvent> events = EventsOf(**m, t.id);
  const TaskEvent* resumed = FindStage(events, EventStage::kTaskResumed);
  ASSERT_NE(resumed, nullptr);
  EXPECT_EQ(resumed->decision, "resumed");
  EXPECT_THAT(resumed->message, HasSubstr("attempt 1"));
  EXPECT_EQ(resumed->task_state, TaskState::kRunning);
  for (size_t i = 0; i < events.size(); ++i) EXPECT_EQ(events[i].sequence, int64_t(i + 1));
  EXPECT_EQ(events.back().stage, EventStage::kTaskFinished);
  EXPECT_EQ(events.back().task_state, TaskState::kSucceeded);
}

TEST(TaskManager, ResumedPickAndPlaceKeepsTheAttemptsItSpent) {
  const std::string dir = FreshDir("resume_budget");
  fakes::FakeLatencies l;
  l.reason = fakes::Fixed(absl::Milliseconds(400));
  // The first grasp misses (the arm returns to sleep); the restart comes while attempt 2 reasons.
  FakeObject hammer = Hammer();
  hammer.script = {GraspScript::kMiss, GraspScript::kMiss};
  auto world =
      std::make_shared<FakeWorld>(std::vector<FakeObject>{hammer}, fakes::DefaultZones(), l);
  std::string id;
  {
    auto m = TaskManager::Create(Options(dir), {world->MakeStages("r1")});
    ASSERT_TRUE(m.ok()) << m.status();
    TaskSpec spec = Spec();
    spec.max_attempts = 2;
    id = *(*m)->Submit(spec);
    const absl::Time give_up = absl::Now() + absl::Seconds(10);
    const auto asleep = [&] {
      return world->ReadArm().position_rad[robot::kShoulder] ==
             robot::Wx250s().sleep_pose_rad[robot::kShoulder];
    };
    while (absl::Now() < give_up && (world->stats().executes < 1 || !asleep())) {
      absl::SleepFor(absl::Milliseconds(1));
    }
    absl::SleepFor(absl::Milliseconds(100));  // into attempt 2's 400 ms of reasoning
    ASSERT_EQ(world->stats().executes, 1);
    (*m)->Shutdown();
  }
  RobotStages stages = world->MakeStages("r1");
  stages.world_kept_across_restart = true;
  auto m = TaskManager::Create(Options(dir), {stages});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(id, absl::Seconds(10));
  ASSERT_TRUE(r.ok()) << r.status();
  // Attempt 2 of 2 ran after the restart, and missed again: the budget held across it.
  EXPECT_EQ(r->state, TaskState::kFailed);
  EXPECT_EQ(r->attempts, 2);
  EXPECT_EQ(world->stats().executes, 2);
  EXPECT_THAT(r->reason, HasSubstr("after 2 attempt(s)"));
}

TEST(TaskManager, TaskInterruptedMidMotionIsNotResumed) {
  const std::string dir = FreshDir("resume_moving");
  fakes::FakeLatencies l;
  l.transport = fakes::Fixed(absl::Seconds(20));
  Interrupted t = InterruptMidTask(dir, l, /*during_motion=*/true);
  RobotStages stages = t.world->MakeStages("r1");
  stages.world_kept_across_restart = true;
  auto m = TaskManager::Create(Options(dir), {stages});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(t.id, absl::Seconds(10));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->state, TaskState::kFailed);
  EXPECT_THAT(r->reason, HasSubstr("interrupted by restart; not resumed: the arm is not asleep: "
                                   "shoulder is 0.500 rad from its sleep pose"));
  EXPECT_EQ(t.world->stats().executes, 1);  // nothing moved after the restart
  const std::vector<TaskEvent> events = EventsOf(**m, t.id);
  const TaskEvent* resumed = FindStage(events, EventStage::kTaskResumed);
  ASSERT_NE(resumed, nullptr);
  EXPECT_EQ(resumed->decision, "not resumed");
  EXPECT_EQ(events.back().stage, EventStage::kTaskFinished);
  EXPECT_EQ(events.back().task_state, TaskState::kFailed);
}

// Every event carries the state the task had when it was recorded; task_finished is recorded
// with the terminal state, whichever way the task ended.
TEST(TaskManager, EventsCarryTheStateTheyWereRecordedIn) {
  auto world = World(absl::Milliseconds(100));
  auto m = TaskManager::Create(Options(FreshDir("states")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  const auto events_of = [&](const std::string& id) {
    std::vector<TaskEvent> events;
    EXPECT_THAT((*m)->Watch(id, 0,
                            [&](const TaskEvent& e) {
                              events.push_back(e);
                              return true;
                            }),
                IsOk());
    return events;
  };
  absl::StatusOr<std::string> succeeded = (*m)->Submit(Spec());
  absl::StatusOr<std::string> cancelled_queued = (*m)->Submit(Spec());
  TaskSpec missing = Spec();
  missing.instruction = "put the banana in the toys zone";  // not on the table
  absl::StatusOr<std::string> failed = (*m)->Submit(missing);
  absl::StatusOr<std::string> cancelled_running = (*m)->Submit(Spec());
  ASSERT_TRUE(succeeded.ok() && cancelled_queued.ok() && failed.ok() && cancelled_running.ok());
  ASSERT_THAT((*m)->Cancel(*cancelled_queued), IsOk());
  ASSERT_TRUE(WaitRunning(**m, *cancelled_running));
  // Cancelled in the middle of its pick.
  const absl::Time give_up = absl::Now() + absl::Seconds(5);
  while (world->stats().executes < 2 && absl::Now() < give_up) {
    absl::SleepFor(absl::Milliseconds(1));
  }
  ASSERT_EQ(world->stats().executes, 2);
  ASSERT_THAT((*m)->Cancel(*cancelled_running), IsOk());

  const std::vector<std::pair<std::string, TaskState>> expected = {
      {*succeeded, TaskState::kSucceeded},
      {*cancelled_queued, TaskState::kCancelled},
      {*failed, TaskState::kFailed},
      {*cancelled_running, TaskState::kCancelled}};
  for (const auto& [id, state] : expected) {
    SCOPED_TRACE(TaskStateName(state));
    const std::vector<TaskEvent> events = events_of(id);
    ASSERT_FALSE(events.empty());
    EXPECT_EQ(events.back().stage, EventStage::kTaskFinished);
    EXPECT_EQ(events.back().task_state, state);
    EXPECT_EQ((*m)->Get(id)->state, state);
    for (size_t i = 0; i + 1 < events.size(); ++i) {
      EXPECT_EQ(events[i].task_state, TaskState::kRunning) << EventStageName(events[i].stage);
    }
  }
  EXPECT_EQ(events_of(*cancelled_queued).size(), 1u);
  const TaskEvent cancelled_end = events_of(*cancelled_running).back();
  EXPECT_EQ(cancelled_end.decision, "cancelled");
  EXPECT_EQ(cancelled_end.code, absl::StatusCode::kCancelled);
}

// Events stored before events carried a state read back RUNNING, the final one terminal.
TEST(TaskManager, RecoversTheStateOfEventsStoredWithoutOne) {
  const std::string dir = FreshDir("oldevents");
  {
    auto store = TaskStore::Open(dir);
    ASSERT_TRUE(store.ok()) << store.status();
    TaskRecord r;
    r.id = "task-old";
    r.submit_order = 1;
    r.spec = Spec();
    r.state = TaskState::kSucceeded;
    ASSERT_THAT((*store)->Insert(r), IsOk());
    TaskEvent e;
    e.task_id = r.id;
    for (EventStage stage : {EventStage::kTaskStarted, EventStage::kTaskFinished}) {
      ++e.sequence;
      e.stage = stage;
      ASSERT_THAT((*store)->AppendEvent(e), IsOk());  // task_state kUnspecified, as before
    }
  }
  auto world = World();
  auto m = TaskManager::Create(Options(dir), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  std::vector<TaskState> states;
  ASSERT_THAT((*m)->Watch("task-old", 0,
                          [&](const TaskEvent& e) {
                            states.push_back(e.task_state);
                            return true;
                          }),
              IsOk());
  EXPECT_EQ(states, (std::vector<TaskState>{TaskState::kRunning, TaskState::kSucceeded}));
}

TEST(TaskEvent, JsonCarriesTheTaskState) {
  TaskEvent e;
  e.stage = EventStage::kTaskFinished;
  e.task_state = TaskState::kCancelled;
  absl::StatusOr<TaskEvent> back = TaskEventFromJson(TaskEventToJson(e));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->task_state, TaskState::kCancelled);
  // Without the field (stored before it existed): unspecified.
  std::string old = TaskEventToJson(e);
  old.replace(old.find(",\"task_state\":5"), std::string(",\"task_state\":5").size(), "");
  back = TaskEventFromJson(old);
  ASSERT_TRUE(back.ok()) << back.status() << " " << old;
  EXPECT_EQ(back->task_state, TaskState::kUnspecified);
  std::string bad = TaskEventToJson(e);
  bad.replace(bad.find("\"task_state\":5"), std::string("\"task_state\":5").size(),
              "\"task_state\":9");
  EXPECT_THAT(TaskEventFromJson(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("task_state 9")));
}

// Overlong client strings are refused before anything is stored or looked up, and no error
// quotes more than a short prefix of what the client sent.
TEST(TaskManager, BoundsClientStringsAndQuotesOnlyAPrefix) {
  auto world = World();
  auto m = TaskManager::Create(Options(FreshDir("strings")), {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  const std::string huge(10 << 20, 'x');
  TaskSpec s = Spec("r1", std::string(kMaxClientIdBytes + 1, 'c'));
  EXPECT_THAT((*m)->Submit(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                        HasSubstr("client_id is 129 bytes long (limit 128)")));
  s = Spec();
  s.idempotency_key = huge;
  EXPECT_THAT((*m)->Submit(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("idempotency_key is 10485760 bytes long (limit 128)")));
  EXPECT_THAT((*m)->Submit(Spec(huge)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("robot is 10485760 bytes")));
  // At the bound: accepted.
  s = Spec("r1", std::string(kMaxClientIdBytes, 'c'));
  s.idempotency_key = std::string(kMaxIdempotencyKeyBytes, 'k');
  absl::StatusOr<std::string> id = (*m)->Submit(s);
  ASSERT_TRUE(id.ok()) << id.status();
  EXPECT_EQ((*m)->List().size(), 1u);
  ASSERT_TRUE((*m)->WaitUntilDone(*id, absl::Seconds(10)).ok());

  const absl::Status not_found = (*m)->Get(huge).status();
  EXPECT_THAT(not_found, StatusIs(absl::StatusCode::kNotFound, HasSubstr("task_id 'xxx")));
  EXPECT_LT(not_found.message().size(), 100u) << not_found.message();
  EXPECT_LT((*m)->Cancel(huge).message().size(), 100u);
  EXPECT_EQ(QuoteForMessage("abc"), "'abc'");
  EXPECT_EQ(QuoteForMessage(std::string("a\x01'\\\xff", 5)), "'a\\x01\\x27\\x5c\\xff'");
  EXPECT_EQ(QuoteForMessage(std::string(40, 'z')), "'" + std::string(32, 'z') + "'... (40 bytes)");
}

TEST(TaskManager, CreateValidatesOptions) {
  auto world = World();
  EXPECT_THAT(TaskManager::Create(Options(""), {world->MakeStages("r1")}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("data_dir")));
  EXPECT_THAT(TaskManager::Create(Options(FreshDir("v")), {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("robots")));
  EXPECT_THAT(TaskManager::Create(Options(FreshDir("v2")),
                                  {world->MakeStages("r1"), world->MakeStages("r1")}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("'r1' is configured twice")));
}

TEST(TaskStore, PersistsTasksEventsAndKeys) {
  const std::string dir = FreshDir("store");
  TaskRecord r;
  r.id = "task-a";
  r.submit_order = 5;
  r.spec = Spec();
  r.spec.idempotency_key = "key";
  r.spec.policy = Policy::kStreaming;
  r.created = absl::FromUnixMicros(1'700'000'000'000'000);
  {
    auto store = TaskStore::Open(dir);
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_THAT((*store)->Insert(r), IsOk());
    EXPECT_THAT((*store)->Insert(r),
                StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("sqlite")));
    TaskRecord dup = r;
    dup.id = "task-b";
    EXPECT_THAT((*store)->Insert(dup), StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("")));
    TaskEvent e;
    e.task_id = "task-a";
    e.sequence = 1;
    e.stage = EventStage::kJudge;
    e.verdict = Verdict::kAdjustmentNeeded;
    e.rationale = "shift \"left\"";
    e.image_ids = {"img-1", "img-2"};
    e.start = absl::FromUnixMicros(10);
    e.end = absl::FromUnixMicros(20);
    e.speculative = true;
    ASSERT_THAT((*store)->AppendEvent(e), IsOk());
    EXPECT_THAT((*store)->AppendEvent(e),
                StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("")));
    r.state = TaskState::kSucceeded;
    r.reason = "done";
    ASSERT_THAT((*store)->Update(r), IsOk());
    TaskRecord unknown = r;
    unknown.id = "task-z";
    EXPECT_THAT((*store)->Update(unknown),
                StatusIs(absl::StatusCode::kNotFound, HasSubstr("task-z")));
  }
  auto store = TaskStore::Open(dir);
  ASSERT_TRUE(store.ok());
  absl::StatusOr<std::vector<TaskRecord>> tasks = (*store)->LoadTasks();
  ASSERT_TRUE(tasks.ok());
  ASSERT_EQ(tasks->size(), 1u);
  const TaskRecord& t = tasks->front();
  EXPECT_EQ(t.state, TaskState::kSucceeded);
  EXPECT_EQ(t.reason, "done");
  EXPECT_EQ(t.spec.policy, Policy::kStreaming);
  EXPECT_EQ(t.spec.deadline, absl::InfiniteFuture());
  EXPECT_EQ(t.created, r.created);
  EXPECT_EQ(t.last_sequence, 1);
  absl::StatusOr<std::vector<TaskEvent>> events = (*store)->LoadEvents("task-a", 0);
  ASSERT_TRUE(events.ok());
  ASSERT_EQ(events->size(), 1u);
  EXPECT_EQ(events->front().stage, EventStage::kJudge);
  EXPECT_EQ(events->front().verdict, Verdict::kAdjustmentNeeded);
  EXPECT_EQ(events->front().rationale, "shift \"left\"");
  EXPECT_EQ(events->front().image_ids, (std::vector<std::string>{"img-1", "img-2"}));
  EXPECT_EQ(events->front().end, absl::FromUnixMicros(20));
  EXPECT_TRUE(events->front().speculative);
  EXPECT_EQ(*(*store)->FindByIdempotencyKey("c1", "key"), std::optional<std::string>("task-a"));
  EXPECT_FALSE((*store)->FindByIdempotencyKey("c2", "key")->has_value());
  EXPECT_THAT(TaskStore::Open(""),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("data_dir")));
  // WAL mode is on: the write-ahead log sits beside the open database.
  EXPECT_TRUE(std::filesystem::exists(dir + "/coordinator.db-wal"));
}

// Issue 19: memory grew with every task ever run (~47 KB each). Only the most recently finished
// tasks stay in memory; the others are read back from the store, whatever the API asks.
TEST(TaskManagerMemory, FinishedTasksInMemoryStayWithinTheBoundAndReadBackFromTheStore) {
  constexpr int kTasks = 3000;
  constexpr int kRobots = 4;
  constexpr int kCap = 100;
  constexpr int kOutstandingPerRobot = 8;  // submitted and not yet waited for, per robot
  const std::string dir = FreshDir("bounded");
  std::vector<std::shared_ptr<FakeWorld>> worlds;
  std::vector<RobotStages> robots;
  for (int r = 0; r < kRobots; ++r) {
    worlds.push_back(std::make_shared<FakeWorld>(std::vector<FakeObject>{Hammer()},
                                                 fakes::DefaultZones(), fakes::FakeLatencies{}));
    robots.push_back(worlds.back()->MakeStages(absl::StrCat("r", r)));
  }
  TaskManagerOptions o = Options(dir);
  o.worker_threads = kRobots;
  o.max_finished_tasks_in_memory = kCap;
  auto m = TaskManager::Create(o, std::move(robots));
  ASSERT_TRUE(m.ok()) << m.status();

  // Sampled all along: the largest footprint seen.
  std::atomic<bool> done{false};
  TaskManagerFootprint peak;
  std::thread sampler([&] {
    while (!done.load()) {
      const TaskManagerFootprint f = (*m)->Footprint();
      peak.tasks_in_memory = std::max(peak.tasks_in_memory, f.tasks_in_memory);
      peak.finished_tasks_in_memory =
          std::max(peak.finished_tasks_in_memory, f.finished_tasks_in_memory);
      peak.events_in_memory = std::max(peak.events_in_memory, f.events_in_memory);
      absl::SleepFor(absl::Milliseconds(1));
    }
  });
  // Every task carries an idempotency key, task i of robot r being the key "k-<i>".
  std::vector<std::string> ids(kTasks);
  std::vector<TaskRecord> ended(kTasks);
  std::atomic<int> failures{0};
  std::vector<std::thread> clients;
  for (int r = 0; r < kRobots; ++r) {
    clients.emplace_back([&, r] {
      std::deque<int> outstanding;
      const auto wait_oldest = [&] {
        const int i = outstanding.front();
        outstanding.pop_front();
        absl::StatusOr<TaskRecord> rec = (*m)->WaitUntilDone(ids[i], absl::Seconds(30));
        if (!rec.ok() || rec->state != TaskState::kSucceeded) ++failures;
        if (rec.ok()) ended[i] = *rec;
      };
      for (int i = r; i < kTasks; i += kRobots) {
        TaskSpec s = Spec(absl::StrCat("r", r), absl::StrCat("c", r));
        s.idempotency_key = absl::StrCat("k-", i);
        absl::StatusOr<std::string> id = (*m)->Submit(s);
        if (!id.ok()) {
          ++failures;
          continue;
        }
        ids[i] = *id;
        outstanding.push_back(i);
        if (static_cast<int>(outstanding.size()) >= kOutstandingPerRobot) wait_oldest();
      }
      while (!outstanding.empty()) wait_oldest();
    });
  }
  for (std::thread& t : clients) t.join();
  done.store(true);
  sampler.join();
  ASSERT_EQ(failures.load(), 0);

  // The bound held all along; everything else in memory was queued or running.
  const TaskManagerFootprint end = (*m)->Footprint();
  EXPECT_EQ(end.finished_tasks_in_memory, kCap);
  EXPECT_EQ(end.tasks_in_memory, kCap);
  EXPECT_LE(peak.finished_tasks_in_memory, kCap);
  EXPECT_LE(peak.tasks_in_memory, kCap + kRobots * kOutstandingPerRobot);
  const int64_t events_per_task = ended[0].last_sequence;
  ASSERT_GE(events_per_task, 10);
  EXPECT_LE(peak.events_in_memory, (kCap + kRobots * kOutstandingPerRobot) * events_per_task);

  // The first task left memory long ago: its final state comes from the store.
  absl::StatusOr<TaskRecord> first = (*m)->Get(ids[0]);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->state, TaskState::kSucceeded);
  EXPECT_EQ(first->reason, "placed hammer in the tools zone after 1 attempt(s)");
  EXPECT_EQ(first->reason, ended[0].reason);
  // (The store keeps whole microseconds.)
  EXPECT_EQ(absl::ToUnixMicros(first->finished), absl::ToUnixMicros(ended[0].finished));
  EXPECT_EQ(first->objects_placed, 1);
  EXPECT_EQ(first->last_sequence, events_per_task);
  // Its events replay from the store, in order, ending with the terminal state.
  std::vector<TaskEvent> events;
  ASSERT_THAT((*m)->Watch(ids[0], 0,
                          [&](const TaskEvent& e) {
                            events.push_back(e);
                            return true;
                          }),
              IsOk());
  ASSERT_THAT(events, SizeIs(events_per_task));
  for (size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].sequence, static_cast<int64_t>(i + 1));
    EXPECT_EQ(events[i].task_id, ids[0]);
  }
  EXPECT_EQ(events.front().stage, EventStage::kTaskStarted);
  EXPECT_EQ(events.back().stage, EventStage::kTaskFinished);
  EXPECT_EQ(events.back().task_state, TaskState::kSucceeded);
  std::vector<int64_t> tail;
  ASSERT_THAT((*m)->Watch(ids[0], events_per_task,
                          [&](const TaskEvent& e) {
                            tail.push_back(e.sequence);
                            return true;
                          }),
              IsOk());
  EXPECT_EQ(tail, std::vector<int64_t>{events_per_task});
  // The other calls know it too.
  absl::StatusOr<TaskRecord> waited = (*m)->WaitUntilDone(ids[0], absl::Milliseconds(1));
  ASSERT_TRUE(waited.ok()) << waited.status();
  EXPECT_EQ(waited->state, TaskState::kSucceeded);
  EXPECT_THAT((*m)->Cancel(ids[0]), StatusIs(absl::StatusCode::kFailedPrecondition,
                                             HasSubstr("already ended: SUCCEEDED")));
  EXPECT_THAT((*m)->Get("task-0000000000000000"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("task_id 'task-0000000000000000'")));
  EXPECT_THAT((*m)->Watch("task-0000000000000000", 0, [](const TaskEvent&) { return true; }),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("task_id")));
  // Its idempotency key still names it (the store's index), and still refuses another spec.
  TaskSpec again = Spec("r0", "c0");
  again.idempotency_key = "k-0";
  EXPECT_EQ((*m)->Submit(again).value_or(""), ids[0]);
  again.instruction = "put the hammer in the toys zone";
  EXPECT_THAT((*m)->Submit(again),
              StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("already names task")));

  // List: the newest kMaxListedTasks by default, in submission order; fewer on request.
  const std::vector<TaskRecord> listed = (*m)->List();
  ASSERT_THAT(listed, SizeIs(kMaxListedTasks));
  for (size_t i = 1; i < listed.size(); ++i) {
    EXPECT_LT(listed[i - 1].submit_order, listed[i].submit_order);
  }
  const std::vector<TaskRecord> last10 = (*m)->List(TaskState::kSucceeded, 10);
  ASSERT_THAT(last10, SizeIs(10));
  EXPECT_EQ(last10.back().id, listed.back().id);
  EXPECT_EQ(last10.front().id, listed[listed.size() - 10].id);
  EXPECT_THAT((*m)->List(TaskState::kSucceeded, 5000), SizeIs(kMaxListedTasks));
  EXPECT_THAT((*m)->List(TaskState::kFailed), SizeIs(0));

  // A restart loads only what it must act on: nothing here; the rest is read on demand.
  (*m)->Shutdown();
  m->reset();
  std::vector<RobotStages> again_robots;
  for (int r = 0; r < kRobots; ++r)
    again_robots.push_back(worlds[r]->MakeStages(absl::StrCat("r", r)));
  auto restarted = TaskManager::Create(o, std::move(again_robots));
  ASSERT_TRUE(restarted.ok()) << restarted.status();
  EXPECT_EQ((*restarted)->Footprint().tasks_in_memory, 0);
  EXPECT_EQ((*restarted)->Get(ids[0]).value_or(TaskRecord()).state, TaskState::kSucceeded);
  absl::StatusOr<std::string> next = (*restarted)->Submit(Spec("r0"));
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ((*restarted)->Get(*next)->submit_order, kTasks + 1);
  ASSERT_TRUE((*restarted)->WaitUntilDone(*next, absl::Seconds(10)).ok());
}

// The queues are bounded across clients, not only per client: client ids are the clients' to
// choose, so 3,000 of them could otherwise queue 16 tasks each.
TEST(TaskManagerMemory, QueuedTasksAreBoundedAcrossClients) {
  constexpr int kMaxQueued = 50;
  fakes::FakeLatencies l;
  l.transport = fakes::Fixed(absl::Seconds(20));
  auto world =
      std::make_shared<FakeWorld>(std::vector<FakeObject>{Hammer()}, fakes::DefaultZones(), l);
  TaskManagerOptions o = Options(FreshDir("queued"));
  o.max_queued_tasks = kMaxQueued;
  auto m = TaskManager::Create(o, {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  absl::StatusOr<std::string> running = (*m)->Submit(Spec());
  ASSERT_TRUE(running.ok());
  ASSERT_TRUE(WaitRunning(**m, *running));
  int accepted = 0;
  absl::Status refused;
  for (int i = 0; i < 3000; ++i) {
    absl::StatusOr<std::string> id = (*m)->Submit(Spec("r1", absl::StrCat("client-", i)));
    if (id.ok()) {
      ++accepted;
    } else {
      refused = id.status();
    }
  }
  EXPECT_EQ(accepted, kMaxQueued);
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kResourceExhausted,
                                HasSubstr("already has 50 queued tasks (max_queued_tasks 50)")));
  const TaskManagerFootprint f = (*m)->Footprint();
  EXPECT_EQ(f.queued_tasks, kMaxQueued);
  EXPECT_EQ(f.tasks_in_memory, kMaxQueued + 1);
  // Nothing refused was stored either.
  EXPECT_THAT((*m)->List(), SizeIs(kMaxQueued + 1));
  // A queued task that is cancelled makes room again.
  ASSERT_THAT((*m)->Cancel((*m)->List(TaskState::kQueued).front().id), IsOk());
  EXPECT_TRUE((*m)->Submit(Spec("r1", "late")).ok());
  EXPECT_EQ((*m)->Footprint().queued_tasks, kMaxQueued);
  EXPECT_THAT(TaskManager::Create(
                  [] {
                    TaskManagerOptions bad = Options(FreshDir("queued-bad"));
                    bad.max_finished_tasks_in_memory = -1;
                    return bad;
                  }(),
                  {world->MakeStages("r2")}),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("max_finished_tasks_in_memory must be >= 0, got -1")));
}

// With no finished task kept in memory at all, every finished task is answered by the store,
// including the one a client is waiting on as it ends.
TEST(TaskManagerMemory, ZeroFinishedTasksInMemoryStillAnswersEverything) {
  auto world = World();
  TaskManagerOptions o = Options(FreshDir("zero"));
  o.max_finished_tasks_in_memory = 0;
  auto m = TaskManager::Create(o, {world->MakeStages("r1")});
  ASSERT_TRUE(m.ok()) << m.status();
  std::vector<std::string> ids;
  for (int i = 0; i < 5; ++i) {
    absl::StatusOr<std::string> id = (*m)->Submit(Spec());
    ASSERT_TRUE(id.ok()) << id.status();
    ids.push_back(*id);
  }
  std::vector<TaskEvent> live;
  ASSERT_THAT((*m)->Watch(ids.back(), 0,
                          [&](const TaskEvent& e) {
                            live.push_back(e);
                            return true;
                          }),
              IsOk());
  ASSERT_FALSE(live.empty());
  EXPECT_EQ(live.back().stage, EventStage::kTaskFinished);
  for (const std::string& id : ids) {
    absl::StatusOr<TaskRecord> r = (*m)->WaitUntilDone(id, absl::Seconds(10));
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->state, TaskState::kSucceeded);
  }
  EXPECT_EQ((*m)->Footprint().tasks_in_memory, 0);
  EXPECT_EQ((*m)->Footprint().events_in_memory, 0);
  EXPECT_THAT((*m)->List(), SizeIs(5));
  std::vector<TaskEvent> replayed;
  ASSERT_THAT((*m)->Watch(ids.back(), 0,
                          [&](const TaskEvent& e) {
                            replayed.push_back(e);
                            return true;
                          }),
              IsOk());
  ASSERT_EQ(replayed.size(), live.size());
  EXPECT_EQ(replayed.back().task_state, TaskState::kSucceeded);
}

}  // namespace
}  // namespace clasp::coordinator
