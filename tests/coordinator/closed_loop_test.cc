#include "services/coordinator/closed_loop.h"

#include <memory>
#include <thread>

#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/coordinator/fake_stages.h"
#include "tests/coordinator/recording_sink.h"
#include "tests/status_matchers.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::StatusIs;
using fakes::FakeObject;
using fakes::FakeWorld;
using fakes::GraspScript;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr char kHammerTask[] = "put the hammer in the tools zone";

FakeObject Hammer(std::deque<GraspScript> script) {
  FakeObject o;
  o.id = 7;
  o.object_class = ObjectClass::kHammer;
  o.p_B = Eigen::Vector2d(0.30, -0.10);
  o.width_m = 0.03;
  o.script = std::move(script);
  return o;
}

FakeObject Duck() {
  FakeObject o;
  o.id = 3;
  o.object_class = ObjectClass::kDuck;
  o.p_B = Eigen::Vector2d(0.25, -0.05);
  return o;
}

std::shared_ptr<FakeWorld> MakeWorld(std::vector<FakeObject> objects,
                                     fakes::FakeLatencies lat = {}) {
  return std::make_shared<FakeWorld>(std::move(objects), fakes::DefaultZones(), lat);
}

LoopOptions Options(Policy policy, int max_attempts = 3) {
  LoopOptions o;
  o.policy = policy;
  o.max_attempts = max_attempts;
  o.retry.initial_backoff = absl::Milliseconds(1);
  o.task_id = "t-test";
  return o;
}

std::vector<std::string> Records(const LoopResult& r) {
  std::vector<std::string> out;
  for (const AttemptRecord& a : r.attempts) out.push_back(a.DebugString());
  return out;
}

// Every control-flow case runs under both policies.
class ClosedLoopTest : public ::testing::TestWithParam<Policy> {};

TEST_P(ClosedLoopTest, TargetNotFoundStopsBeforeReasoning) {
  auto world = MakeWorld({Duck()});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->succeeded);
  ASSERT_EQ(r->objects.size(), 1u);
  EXPECT_EQ(r->objects[0].outcome, ObjectOutcome::kTargetNotFound);
  EXPECT_THAT(r->summary, HasSubstr("target not found"));
  // It names what perception saw instead.
  EXPECT_THAT(r->summary, HasSubstr("perception saw 1 object (duck)"));
  EXPECT_TRUE(r->attempts.empty());
  const fakes::FakeStats st = world->stats();
  EXPECT_EQ(st.reasons, 0);
  EXPECT_EQ(st.executes, 0);
  EXPECT_EQ(st.sleeps, 1);  // ArmSleep after the loop
}

TEST_P(ClosedLoopTest, SuccessOnFirstTryPlacesInCategoryZone) {
  auto world = MakeWorld({Duck(), Hammer({GraspScript::kPlace})});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->succeeded);
  EXPECT_EQ(r->summary, "placed hammer in the tools zone after 1 attempt(s)");
  ASSERT_EQ(r->attempts.size(), 1u);
  const AttemptRecord& a = r->attempts[0];
  EXPECT_EQ(a.target_id, 7);
  EXPECT_EQ(a.zone, "tools");
  EXPECT_TRUE(a.placement_ok);
  EXPECT_FALSE(a.judged);  // PlacementOK ends the loop before GraspSuccess
  EXPECT_FALSE(a.reason_only);
  EXPECT_EQ(a.decision.target_class, ObjectClass::kHammer);
  // The hammer is now at the tools zone centre; the duck did not move.
  EXPECT_NEAR(world->object(7).p_B.x(), 0.45, 1e-12);
  EXPECT_NEAR(world->object(7).p_B.y(), 0.30, 1e-12);
  EXPECT_NEAR(world->object(3).p_B.x(), 0.25, 1e-12);
  const fakes::FakeStats st = world->stats();
  EXPECT_EQ(st.executes, 1);
  EXPECT_EQ(st.reasons, 1);
  EXPECT_EQ(st.sleeps, 1);
}

TEST_P(ClosedLoopTest, ExplicitDestinationOverridesCategoryZone) {
  auto world = MakeWorld({Hammer({})});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, "put the hammer into the toys zone", Options(GetParam()), nullptr,
                    nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->succeeded);
  EXPECT_EQ(r->attempts.at(0).zone, "toys");
  EXPECT_NEAR(world->object(7).p_B.x(), 0.15, 1e-12);
}

TEST_P(ClosedLoopTest, FailureFeedsJudgementIntoReasonOnly) {
  auto world = MakeWorld({Hammer({GraspScript::kMiss, GraspScript::kPlace})});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->succeeded);
  ASSERT_EQ(r->attempts.size(), 2u);
  const AttemptRecord& first = r->attempts[0];
  const AttemptRecord& second = r->attempts[1];
  EXPECT_TRUE(first.judged);
  EXPECT_EQ(first.verdict, Verdict::kAdjustmentNeeded);
  EXPECT_FALSE(first.placement_ok);
  EXPECT_TRUE(second.reason_only);
  EXPECT_EQ(second.memory_size, 1);
  EXPECT_TRUE(second.placement_ok);
  // The judge's correction (3, -2) px moved the grasp centre.
  const Eigen::Vector2d shift =
      second.decision.grasp.center_px() - first.decision.grasp.center_px();
  EXPECT_NEAR(shift.x(), 3.0, 1e-9);
  EXPECT_NEAR(shift.y(), -2.0, 1e-9);
  EXPECT_NEAR(second.decision.width_m - first.decision.width_m, 0.002, 1e-12);
  EXPECT_THAT(world->stats().reason_memory_sizes, ElementsAre(0, 1));
}

// Algorithm 1's "if not ExecuteGrasp: continue", with the failed grasp in F (no judgement: there
// is no placement to judge), so that the next decision is not the same grasp.
TEST_P(ClosedLoopTest, ExecutionFailureContinuesWithTheFailedGraspInMemory) {
  auto world = MakeWorld({Hammer({GraspScript::kExecFail, GraspScript::kPlace})});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->succeeded);
  ASSERT_EQ(r->attempts.size(), 2u);
  EXPECT_TRUE(r->attempts[0].executed);
  EXPECT_FALSE(r->attempts[0].execution_success);
  EXPECT_FALSE(r->attempts[0].judged);
  EXPECT_TRUE(r->attempts[1].reason_only);  // P was kept
  EXPECT_EQ(r->attempts[1].memory_size, 1);
  EXPECT_THAT(world->stats().reason_memory_sizes, ElementsAre(0, 1));
  // Neither policy judges a placement that succeeded.
  EXPECT_EQ(world->stats().judges, 0);
}

TEST_P(ClosedLoopTest, ObjectRemovedEndsTheLoop) {
  auto world = MakeWorld({Hammer({GraspScript::kKnockOff, GraspScript::kPlace})});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->succeeded);
  EXPECT_EQ(r->objects.at(0).outcome, ObjectOutcome::kObjectRemoved);
  EXPECT_EQ(r->objects.at(0).attempts, 1);
  EXPECT_THAT(r->summary, HasSubstr("removed"));
  EXPECT_EQ(world->stats().executes, 1);
}

TEST_P(ClosedLoopTest, JudgeSayingObjectRemovedEndsTheLoop) {
  auto world = MakeWorld({Hammer({GraspScript::kMiss, GraspScript::kPlace})});
  world->OverrideVerdicts({Verdict::kObjectRemoved});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->objects.at(0).outcome, ObjectOutcome::kObjectRemoved);
  EXPECT_EQ(world->stats().executes, 1);
}

TEST_P(ClosedLoopTest, AttemptsExhaustedAccumulatesMemory) {
  auto world = MakeWorld({Hammer({GraspScript::kMiss, GraspScript::kMiss, GraspScript::kMiss})});
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->succeeded);
  EXPECT_EQ(r->objects.at(0).outcome, ObjectOutcome::kAttemptsExhausted);
  EXPECT_EQ(r->summary, "hammer not placed after 3 attempt(s)");
  EXPECT_THAT(world->stats().reason_memory_sizes, ElementsAre(0, 1, 2));
  EXPECT_EQ(world->stats().executes, 3);
}

TEST_P(ClosedLoopTest, SortTablePlacesFiveObjects) {
  auto objects = fakes::RowOfObjects(5, /*first_class=*/3);  // lego..cylinder
  objects[1].script = {GraspScript::kMiss, GraspScript::kPlace};
  auto world = MakeWorld(objects);
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r = RunClosedLoop(
      stages, "put every object in its zone", Options(GetParam()), nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->kind, language::TaskKind::kSortTable);
  EXPECT_TRUE(r->succeeded);
  EXPECT_EQ(r->summary, "placed 5 of 5 object(s) (final observation: 5 tracked: 5 in zone)");
  ASSERT_EQ(r->objects.size(), 5u);
  EXPECT_EQ(r->attempts.size(), 6u);
  for (const FakeObject& o : world->objects()) {
    const Zone* z = PlaceTarget(o.object_class, std::nullopt, world->zones());
    ASSERT_NE(z, nullptr);
    EXPECT_NEAR((o.p_B - z->center_B).norm(), 0.0, 1e-12) << ObjectClassName(o.object_class);
  }
  EXPECT_EQ(r->objects[1].attempts, 2);
  EXPECT_EQ(world->stats().sleeps, 1);
}

TEST_P(ClosedLoopTest, SortTableGivesUpOnUnplaceableObject) {
  auto objects = fakes::RowOfObjects(5);
  objects[2].script = {GraspScript::kMiss, GraspScript::kMiss};
  auto world = MakeWorld(objects);
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r = RunClosedLoop(stages, "sort the table", Options(GetParam(), 2),
                                               nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->succeeded);
  EXPECT_EQ(r->summary,
            "placed 4 of 5 object(s); 1 could not be placed (final observation: 5 tracked: 4 in "
            "zone, 1 given_up (lego))");
  EXPECT_EQ(r->objects[2].outcome, ObjectOutcome::kAttemptsExhausted);
  EXPECT_EQ(world->stats().executes, 6);
}

TEST_P(ClosedLoopTest, SortTableStopsAtObjectBound) {
  auto world = MakeWorld(fakes::RowOfObjects(4));
  RobotStages stages = world->MakeStages("r1");
  LoopOptions opts = Options(GetParam());
  opts.max_objects = 2;
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, "sort the table", opts, nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->succeeded);
  EXPECT_THAT(r->summary, HasSubstr("bound of 2"));
  EXPECT_EQ(world->stats().executes, 2);
}

// Perception reads "tidy up" as every object; the coordinator reads the same parse, so the
// loop sorts the table instead of placing one object.
TEST_P(ClosedLoopTest, TidyUpTheTableRunsAsASort) {
  auto world = MakeWorld(fakes::RowOfObjects(4, /*first_class=*/9));  // ball..scissors
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r = RunClosedLoop(stages, "tidy up the table", Options(GetParam()),
                                               nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->kind, language::TaskKind::kSortTable);
  EXPECT_TRUE(r->succeeded);
  EXPECT_EQ(r->summary, "placed 4 of 4 object(s) (final observation: 4 tracked: 4 in zone)");
  ASSERT_EQ(r->objects.size(), 4u);
  for (const FakeObject& o : world->objects()) {
    const Zone* z = PlaceTarget(o.object_class, std::nullopt, world->zones());
    ASSERT_NE(z, nullptr);
    EXPECT_NEAR((o.p_B - z->center_B).norm(), 0.0, 1e-12) << ObjectClassName(o.object_class);
  }
  EXPECT_EQ(world->stats().sleeps, 1);
}

INSTANTIATE_TEST_SUITE_P(Policies, ClosedLoopTest,
                         ::testing::Values(Policy::kStreaming, Policy::kAsync),
                         [](const auto& info) { return std::string(PolicyName(info.param)); });

fakes::FakeLatencies ScaledLatencies() {
  fakes::FakeLatencies l;
  l.capture = fakes::Fixed(absl::Milliseconds(1));
  l.perceive = {absl::Milliseconds(4), absl::Milliseconds(8)};
  l.reason = {absl::Milliseconds(20), absl::Milliseconds(40)};
  l.judge = {absl::Milliseconds(20), absl::Milliseconds(40)};
  l.approach = l.descend = l.close = l.lift = fakes::Fixed(absl::Milliseconds(4));
  l.transport = l.place = fakes::Fixed(absl::Milliseconds(15));
  l.release = l.retreat = fakes::Fixed(absl::Milliseconds(4));
  return l;
}

absl::StatusOr<LoopResult> RunSort(Policy policy, fakes::RecordingSink* sink) {
  auto objects = fakes::RowOfObjects(5, 9);  // ball .. pliers wrap-around
  objects[0].script = {GraspScript::kMiss, GraspScript::kPlace};
  objects[3].script = {GraspScript::kExecFail, GraspScript::kMiss, GraspScript::kPlace};
  objects[4].script = {GraspScript::kKnockOff};
  auto world = std::make_shared<FakeWorld>(objects, fakes::DefaultZones(), ScaledLatencies(), 42);
  RobotStages stages = world->MakeStages("r1");
  return RunClosedLoop(stages, "put every object in its zone", Options(policy), sink, nullptr,
                       CancelToken());
}

TEST(ClosedLoopPolicies, StreamingAndAsyncDecideTheSameAndAsyncIsFaster) {
  fakes::RecordingSink streaming_events, async_events;
  absl::StatusOr<LoopResult> streaming = RunSort(Policy::kStreaming, &streaming_events);
  absl::StatusOr<LoopResult> async = RunSort(Policy::kAsync, &async_events);
  ASSERT_TRUE(streaming.ok()) << streaming.status();
  ASSERT_TRUE(async.ok()) << async.status();
  EXPECT_EQ(Records(*streaming), Records(*async));
  EXPECT_EQ(streaming->summary, async->summary);
  EXPECT_THAT(streaming->summary, HasSubstr("placed 4 of 5 object(s); 1 could not be placed"));
  EXPECT_EQ(streaming->attempts.size(), 8u);  // 2 + 1 + 1 + 3 + 1
  // ASYNC hides the 4 next-object reasonings behind the carry: with 20-40 ms per call about
  // 120 ms. Asserted generously (less than half of that).
  EXPECT_LT(async->elapsed, streaming->elapsed - absl::Milliseconds(50))
      << "streaming " << streaming->elapsed << " async " << async->elapsed;

  // Speculative work shows up in the ASYNC event stream only.
  int speculative = 0, discarded = 0;
  for (const TaskEvent& e : async_events.events()) {
    speculative += e.speculative && e.stage == EventStage::kReason;
    discarded += e.stage == EventStage::kSpeculationDiscarded;
  }
  EXPECT_GT(speculative, 0);
  EXPECT_GT(discarded, 0);
  for (const TaskEvent& e : streaming_events.events()) EXPECT_FALSE(e.speculative);
}

// An object the reasoner finds no feasible grasp for (FAILED_PRECONDITION) does not end
// sort-the-table: the loop makes room by handling the others first and comes back to it
// (issue 11), and says so; with the older bookkeeping it is given up. A single
// pick-and-place ends with the error.
TEST(ClosedLoopSort, ObjectThatCannotBeGraspedIsDeferredThenSorted) {
  for (bool table_model : {true, false}) {
    for (Policy policy : {Policy::kStreaming, Policy::kAsync}) {
      auto world = std::make_shared<FakeWorld>(fakes::RowOfObjects(3, 9), fakes::DefaultZones(),
                                               ScaledLatencies(), 42);
      world->InjectFailures(fakes::FakeStage::kReason, 1, absl::StatusCode::kFailedPrecondition);
      RobotStages stages = world->MakeStages("r1");
      LoopOptions options = Options(policy);
      options.use_table_model = table_model;
      fakes::RecordingSink sink;
      absl::StatusOr<LoopResult> r = RunClosedLoop(stages, "put every object in its zone", options,
                                                   &sink, nullptr, CancelToken());
      ASSERT_TRUE(r.ok()) << r.status();
      int placed = 0;
      for (const ObjectResult& o : r->objects) placed += o.outcome == ObjectOutcome::kPlaced;
      int deferred = 0;
      for (const TaskEvent& e : sink.events()) {
        deferred += e.stage == EventStage::kObjectFinished &&
                    e.decision.find("deferred: making room") != std::string::npos;
      }
      EXPECT_EQ(placed, table_model ? 3 : 2) << r->summary;
      EXPECT_EQ(r->succeeded, table_model) << r->summary;
      EXPECT_EQ(deferred, table_model ? 1 : 0);
      EXPECT_EQ(r->objects.size(), 3u);
    }
  }
  auto world = MakeWorld({Hammer({})});
  world->InjectFailures(fakes::FakeStage::kReason, 1, absl::StatusCode::kFailedPrecondition);
  RobotStages stages = world->MakeStages("r1");
  EXPECT_THAT(RunClosedLoop(stages, kHammerTask, Options(Policy::kStreaming), nullptr, nullptr,
                            CancelToken()),
              StatusIs(absl::StatusCode::kFailedPrecondition, ::testing::_));
}

// A robot that breaks while moving (a diverged simulator session answers FAILED_PRECONDITION
// to every call) fails the task with that reason at once: it is not an object that cannot be
// handled, and it is not retried.
TEST(ClosedLoopSort, ABrokenRobotFailsTheTaskWithItsReason) {
  for (Policy policy : {Policy::kStreaming, Policy::kAsync}) {
    std::vector<FakeObject> objects = fakes::RowOfObjects(3, 9);
    for (FakeObject& o : objects) o.script = {GraspScript::kArmBroken};
    auto world = std::make_shared<FakeWorld>(std::move(objects), fakes::DefaultZones(),
                                             ScaledLatencies(), 42);
    RobotStages stages = world->MakeStages("r1");
    EXPECT_THAT(RunClosedLoop(stages, "put every object in its zone", Options(policy), nullptr,
                              nullptr, CancelToken()),
                StatusIs(absl::StatusCode::kFailedPrecondition,
                         HasSubstr("controller: DESCEND: sim arm step: the world diverged "
                                   "at control step 12")));
    EXPECT_EQ(world->stats().executes, 1);
  }
  auto world = MakeWorld({Hammer({GraspScript::kArmBroken, GraspScript::kPlace})});
  RobotStages stages = world->MakeStages("r1");
  EXPECT_THAT(RunClosedLoop(stages, kHammerTask, Options(Policy::kStreaming), nullptr, nullptr,
                            CancelToken()),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("the world diverged")));
  EXPECT_EQ(world->stats().executes, 1);
}

TEST(ClosedLoopEvents, StreamingEventOrderFollowsAlgorithmOne) {
  auto world = MakeWorld({Hammer({})});
  RobotStages stages = world->MakeStages("r1");
  fakes::RecordingSink sink;
  ASSERT_TRUE(
      RunClosedLoop(stages, kHammerTask, Options(Policy::kStreaming), &sink, nullptr, CancelToken())
          .ok());
  std::vector<std::string> names;
  for (const TaskEvent& e : sink.events()) {
    EXPECT_EQ(e.task_id, "t-test");
    EXPECT_LE(e.start, e.end);
    if (e.stage != EventStage::kMotionPhase) names.push_back(EventStageName(e.stage));
  }
  EXPECT_THAT(names, ElementsAre("task_started", "object_started", "capture", "perceive", "reason",
                                 "place_target", "execute", "capture", "perceive",
                                 "placement_check", "object_finished", "sleep", "task_finished"));
  const std::vector<TaskEvent> events = sink.events();
  int phases = 0;
  for (const TaskEvent& e : events) phases += e.stage == EventStage::kMotionPhase;
  EXPECT_EQ(phases, 8);
  // The reason event carries the decision and its input image.
  for (const TaskEvent& e : events) {
    if (e.stage != EventStage::kReason) continue;
    EXPECT_THAT(e.decision, HasSubstr("class=hammer"));
    EXPECT_THAT(e.image_ids, ElementsAre("img-1"));
    EXPECT_EQ(e.rationale, "centre grasp with 0 correction(s)");
  }
}

TEST(ClosedLoopResilience, RetriesUnavailableThenSucceeds) {
  auto world = MakeWorld({Hammer({})});
  world->InjectFailures(fakes::FakeStage::kPerceive, 2, absl::StatusCode::kUnavailable);
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r = RunClosedLoop(stages, kHammerTask, Options(Policy::kStreaming),
                                               nullptr, nullptr, CancelToken());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->succeeded);
}

TEST(ClosedLoopResilience, PersistentUnavailableFailsWithStageName) {
  auto world = MakeWorld({Hammer({})});
  world->InjectFailures(fakes::FakeStage::kReason, 100, absl::StatusCode::kUnavailable);
  RobotStages stages = world->MakeStages("r1");
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(Policy::kAsync), nullptr, nullptr, CancelToken());
  EXPECT_THAT(r, StatusIs(absl::StatusCode::kUnavailable,
                          HasSubstr("reasoner: unavailable after 6 tries")));
  EXPECT_EQ(world->stats().sleeps, 1);  // the arm still goes to sleep
}

TEST(ClosedLoopResilience, HungStageFailsAtItsDeadline) {
  fakes::FakeLatencies lat;
  lat.perceive = fakes::Fixed(absl::Hours(1));
  auto world = MakeWorld({Hammer({})}, lat);
  RobotStages stages = world->MakeStages("r1");
  LoopOptions opts = Options(Policy::kStreaming);
  opts.timeouts.perceive = absl::Milliseconds(30);
  const absl::Time start = absl::Now();
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, opts, nullptr, nullptr, CancelToken());
  EXPECT_THAT(r, StatusIs(absl::StatusCode::kDeadlineExceeded,
                          HasSubstr("perception: no answer within 30ms")));
  EXPECT_LT(absl::Now() - start, absl::Seconds(5));
}

TEST(ClosedLoopResilience, TaskDeadlineStopsTheLoop) {
  fakes::FakeLatencies lat;
  lat.reason = fakes::Fixed(absl::Milliseconds(200));
  auto world = MakeWorld({Hammer({})}, lat);
  RobotStages stages = world->MakeStages("r1");
  LoopOptions opts = Options(Policy::kStreaming);
  opts.deadline = absl::Now() + absl::Milliseconds(50);
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, opts, nullptr, nullptr, CancelToken());
  EXPECT_THAT(r, StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("reasoner")));
}

TEST(ClosedLoopCancel, CancelDuringMotionStopsWithoutSleeping) {
  fakes::FakeLatencies lat;
  lat.transport = fakes::Fixed(absl::Seconds(10));
  auto world = MakeWorld({Hammer({})}, lat);
  RobotStages stages = world->MakeStages("r1");
  CancelToken cancel;
  // Cancel once the motion is under way (not after a fixed time: a loaded machine may not
  // have reached it yet).
  std::thread canceller([&] {
    const absl::Time give_up = absl::Now() + absl::Seconds(5);
    while (world->stats().executes == 0 && absl::Now() < give_up) {
      absl::SleepFor(absl::Milliseconds(5));
    }
    absl::SleepFor(absl::Milliseconds(20));
    cancel.Cancel();
  });
  const absl::Time start = absl::Now();
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, kHammerTask, Options(Policy::kAsync), nullptr, nullptr, cancel);
  canceller.join();
  EXPECT_THAT(r, StatusIs(absl::StatusCode::kCancelled, HasSubstr("controller")));
  EXPECT_LT(absl::Now() - start, absl::Seconds(5));
  EXPECT_EQ(world->stats().sleeps, 0);
}

TEST(ClosedLoopValidation, RejectsBadOptionsAndStages) {
  auto world = MakeWorld({Hammer({})});
  RobotStages stages = world->MakeStages("r1");
  EXPECT_THAT(RunClosedLoop(stages, kHammerTask, Options(Policy::kAsync, 0), nullptr, nullptr,
                            CancelToken()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_attempts")));
  stages.judger.reset();
  EXPECT_THAT(
      RunClosedLoop(stages, kHammerTask, Options(Policy::kAsync), nullptr, nullptr, CancelToken()),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("judger")));
}

TEST(Placement, InsideZoneHonoursYaw) {
  Zone z;
  z.center_B = Eigen::Vector2d(0.3, 0.3);
  z.size_m = Eigen::Vector2d(0.2, 0.02);
  ObjectInstance o;
  o.p_BCentroid = Eigen::Vector3d(0.3, 0.38, 0);
  EXPECT_FALSE(InsideZone(o, z));
  z.yaw_rad = M_PI / 2;  // long side now along base y
  EXPECT_TRUE(InsideZone(o, z));
}

}  // namespace
}  // namespace clasp::coordinator

namespace clasp::coordinator {
namespace {

// Issue 11: a motion's outcome is named from the arm's own signals, never just "success".
TEST(ExecutionOutcomeTest, NamesWhatTheArmReported) {
  ExecutionResult r;
  r.success = true;
  r.final_finger_opening_m = 0.03;
  r.phases = {PhaseReport{MotionPhase::kClose}, PhaseReport{MotionPhase::kRelease}};
  EXPECT_STREQ(ExecutionOutcomeName(r), "completed");
  r.phases[1].ok = false;  // the fingers stalled instead of opening
  EXPECT_STREQ(ExecutionOutcomeName(r), "release_blocked");
  r.message = "PHASE_CLOSE: closed on nothing: fingers at 0.0150 m";
  EXPECT_STREQ(ExecutionOutcomeName(r), "closed_on_nothing");
  r.message.clear();
  r.final_finger_opening_m = 0.0;
  EXPECT_STREQ(ExecutionOutcomeName(r), "closed_on_nothing");
  r.success = false;
  r.message = "unexpected contact: forearm_roll touched banana (id 3) with 4.2 N during TRANSPORT";
  EXPECT_STREQ(ExecutionOutcomeName(r), "motion_stopped");
  r.message = "PHASE_DESCEND: no IK solution";
  EXPECT_STREQ(ExecutionOutcomeName(r), "motion_failed");
}

}  // namespace
}  // namespace clasp::coordinator
