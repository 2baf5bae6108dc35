// The analytic reasoner's top-1 grasp executed in the simulator: held-out clutter scenes from
// the simulator's seeded generator (the target class plus 2-4 other classes), oracle
// perception of the rendered 512x512 frame, the decision executed through ControllerService
// over a simulated arm (Pix2Base, motion plan, executor). A trial counts as lifted when, at the
// end of the LIFT phase, the simulator reports the target held (both fingers on it, off the
// table) and its frame at least 1 cm above where it rested. Ground truth only scores.
//
// Bar (issue 6): lifted in >= 90% of the trials over the 15 classes. Per-class figures are
// printed. CLASP_SIM_GRASP_TRIALS overrides the trials per class (default 10).

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <thread>

#include "gtest/gtest.h"
#include "services/reasoner/reasoner.h"
#include "tests/reasoner/sim_trial.h"

namespace clasp::reasoner {
namespace {

// Seeds of these scenes are disjoint from every other test's and bench's.
constexpr std::uint64_t kHeldOutSeedBase = 6'100'000;

int TrialsPerClass() {
  const char* env = std::getenv("CLASP_SIM_GRASP_TRIALS");
  return env != nullptr && std::atoi(env) > 0 ? std::atoi(env) : 10;
}

struct TrialResult {
  bool decided = false;
  bool lifted = false;
  std::string why;  // for a failure
};

TrialResult RunTrial(simtrial::SimTrialBench& bench, const Reasoner& reasoner, ObjectClass cls,
                     int k) {
  TrialResult r;
  const std::uint64_t seed = kHeldOutSeedBase + 1000 * static_cast<int>(cls) + k;
  const int clutter = 2 + k % 3;
  auto session = bench.NewClutterScene(seed, simtrial::ClutterClasses(cls, clutter, seed));
  if (!session.ok()) {
    r.why = std::string(session.status().message());
    return r;
  }
  // The generator keeps the order of the class list: the target is object 1.
  constexpr int kTargetId = 1;
  auto obs = bench.Observe(*session);
  auto rest = bench.Truth(*session, kTargetId);
  if (!obs.ok() || !rest.ok()) {
    r.why = std::string((!obs.ok() ? obs.status() : rest.status()).message());
    bench.Close(*session);
    return r;
  }
  auto decision = reasoner.Reason(obs->scene, kTargetId, "", FeedbackMemory{});
  if (!decision.ok()) {
    r.why = std::string(decision.status().message());
    bench.Close(*session);
    return r;
  }
  r.decided = true;
  auto outcome = bench.Execute(*session, *obs, *decision);
  bench.Close(*session);
  if (!outcome.ok()) {
    r.why = std::string(outcome.status().message());
    return r;
  }
  r.lifted = outcome->lift_reached && outcome->at_lift.held &&
             outcome->at_lift.z_m > rest->z_m + 0.01;
  if (!r.lifted) {
    char buf[256];
    std::snprintf(buf, sizeof buf, "grasped %d opening %.1f mm held %d dz %.1f mm %s",
                  outcome->object_grasped, 1000 * outcome->final_opening_m, outcome->at_lift.held,
                  1000 * (outcome->at_lift.z_m - rest->z_m), outcome->message.c_str());
    r.why = buf;
  }
  return r;
}

TEST(SimGrasp, TopOneAnalyticGraspLiftsTheTargetOverTheFifteenClasses) {
  auto bench = simtrial::SimTrialBench::Start(512);
  ASSERT_TRUE(bench.ok()) << bench.status();
  auto reasoner = Reasoner::Create(ReasonerConfig{});
  ASSERT_TRUE(reasoner.ok()) << reasoner.status();
  const int trials = TrialsPerClass();

  // Trials in four threads, each in its own session (a trial mostly waits on step round trips).
  struct Job {
    ObjectClass cls;
    int k;
  };
  std::vector<Job> jobs;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    for (int k = 0; k < trials; ++k) jobs.push_back({static_cast<ObjectClass>(c), k});
  }
  std::vector<TrialResult> results(jobs.size());
  std::atomic<size_t> next{0};
  auto worker = [&] {
    for (size_t i; (i = next++) < jobs.size();) {
      results[i] = RunTrial(**bench, **reasoner, jobs[i].cls, jobs[i].k);
    }
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) threads.emplace_back(worker);
  for (std::thread& t : threads) t.join();

  int lifted = 0;
  std::printf("%-15s lifted / trials\n", "class");
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    int ok = 0;
    for (size_t i = 0; i < jobs.size(); ++i) {
      if (static_cast<int>(jobs[i].cls) != c) continue;
      ok += results[i].lifted;
      if (!results[i].lifted) {
        std::printf("  %s #%d failed: %s\n", ObjectClassName(jobs[i].cls), jobs[i].k,
                    results[i].why.c_str());
      }
    }
    std::printf("%-15s %d / %d\n", ObjectClassName(static_cast<ObjectClass>(c)), ok, trials);
    lifted += ok;
  }
  const int total = static_cast<int>(jobs.size());
  std::printf("all             %d / %d (%.1f%%)\n", lifted, total, 100.0 * lifted / total);
  // Just below the measured 148 / 150 (2026-12-18, with the cell's pads sweeping in from fully
  // open and the controller's top-surface estimate): one more failure fails the test.
  EXPECT_GE(lifted, total - 3) << lifted << " / " << total << " lifted";
}

}  // namespace
}  // namespace clasp::reasoner
