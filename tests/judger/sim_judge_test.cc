// The judger on simulated pick-and-place attempts with perturbed grasps.
//
// Each attempt: a held-out clutter scene from the simulator's seeded generator (target class +
// 1-3 others), oracle perception of the 512x512 frame, the analytic reasoner's decision
// perturbed by a seeded draw (shift along the object / along the jaws, rotation, width scale),
// executed through ControllerService over a simulated arm (grasp, lift, carry to the zone of
// the target's category, release, retreat). The arm then sleeps out of view and the after
// frame is perceived the same way; the judger sees only the two perceived scenes, the
// executed decision and the controller's jaw opening after CLOSE.
//
// Ground-truth label, from the simulator after the attempt, with the judger's semantics:
//   OBJECT_REMOVED     the target is no longer on the table as the camera sees it: fallen off
//                      it, still held in the gripper, or its frame's origin outside the camera's
//                      image (rolled out of the observed part of the table: "not visible
//                      anywhere on the table" in the judger's contract);
//   SUCCESS            otherwise, when the simulator scores the target's footprint centre
//                      inside its category's zone (ScorePlacement.in_correct_zone);
//   ADJUSTMENT_NEEDED  otherwise: on the table outside its zone (missed, slipped in the jaws,
//                      dropped on the way, or landed beside / in a wrong zone).
// Bar (issue 6): the verdict equals the label in >= 97% of >= 300 attempts.
//
// Then the correction: for every attempt labelled and judged ADJUSTMENT_NEEDED whose
// correction has a shift, the same scene is rebuilt (same seed, deterministic generator and
// physics) and the same perturbed grasp is executed twice more, shifted once by the judger's
// shift_px and once by a shift of the same length in a uniformly random direction (rotation
// and width unchanged in both). Success = the target placed in its zone. Bar: the suggested
// shift succeeds more often than the random one.
//
// CLASP_SIM_JUDGE_ATTEMPTS overrides the number of attempts (default 300).

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <optional>
#include <random>
#include <thread>

#include "gtest/gtest.h"
#include "services/common/status_macros.h"
#include "services/judger/judger.h"
#include "services/reasoner/reasoner.h"
#include "tests/reasoner/sim_trial.h"

namespace clasp::judger {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr std::uint64_t kSeedBase = 7'300'000;  // disjoint from other tests' scenes
constexpr int kTargetId = 1;                    // the generator keeps the class order
constexpr int kThreads = 6;

int Attempts() {
  const char* env = std::getenv("CLASP_SIM_JUDGE_ATTEMPTS");
  return env != nullptr && std::atoi(env) > 0 ? std::atoi(env) : 300;
}

// Pixels per metre on the target's top, from the camera and the target's centroid.
double PixelsPerMetre(const Scene& s, const ObjectInstance& o) {
  const Eigen::Isometry3d X_CB = s.camera.X_BC.inverse();
  const auto a = ProjectToPixel(s.camera.intrinsics, X_CB * o.p_BCentroid);
  const auto b =
      ProjectToPixel(s.camera.intrinsics, X_CB * (o.p_BCentroid + Eigen::Vector3d(0.01, 0, 0)));
  return a && b ? 100.0 * (*b - *a).norm() : 0.0;
}

const ObjectInstance* FindObject(const Scene& s, int id) {
  for (const ObjectInstance& o : s.objects) {
    if (o.id == id) return &o;
  }
  return nullptr;
}

Verdict Label(const simtrial::ObjectTruth& t, const CameraModel& camera) {
  const auto uv = ProjectToPixel(camera.intrinsics,
                                 camera.X_BC.inverse() * Eigen::Vector3d(t.xy_m.x(), t.xy_m.y(), t.z_m));
  const bool in_view = uv && uv->x() >= 0 && uv->y() >= 0 && uv->x() < camera.intrinsics.width_px &&
                       uv->y() < camera.intrinsics.height_px;
  if (t.off_table || t.held || !in_view) return Verdict::kObjectRemoved;
  if (t.in_correct_zone) return Verdict::kSuccess;
  return Verdict::kAdjustmentNeeded;
}

struct Scenario {
  std::uint64_t seed = 0;
  std::vector<ObjectClass> classes;
  // Perturbation of the analytic grasp (image geometry): across the jaws (along the object),
  // along the jaws, rotation about the centre, width_m scale.
  double across_m = 0.0, along_m = 0.0, rotate_rad = 0.0, width_scale = 1.0;
};

Scenario DrawScenario(int i) {
  Scenario s;
  s.seed = kSeedBase + i;
  std::mt19937_64 rng(s.seed);
  const auto cls = static_cast<ObjectClass>(1 + i % kNumObjectClasses);
  s.classes = simtrial::ClutterClasses(cls, 1 + i % 3, s.seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> n(0.0, 1.0);
  s.across_m = 0.045 * u(rng);
  s.along_m = 0.006 * n(rng);
  s.rotate_rad = (45.0 * kPi / 180.0) * u(rng);
  s.width_scale = 1.0 + 0.25 * u(rng);
  return s;
}

struct Attempt {
  Scenario scenario;
  bool ran = false;  // the perturbed motion was carried out (else skipped, with why)
  std::string why;
  Verdict truth = Verdict::kUnspecified;
  Verdict judged = Verdict::kUnspecified;
  Judgement judgement;
  std::string truth_detail;
};

// Builds the scenario's scene and returns the session, its observation and the perturbed
// decision (analytic top-1 transformed). `extra_shift_px` is added to the grasp centre.
struct Prepared {
  std::string session;
  simtrial::Observation obs;
  GraspDecision decision;
};
absl::StatusOr<Prepared> Prepare(simtrial::SimTrialBench& bench,
                                 const reasoner::Reasoner& reasoner, const Scenario& sc,
                                 const Eigen::Vector2d& extra_shift_px) {
  Prepared p;
  ASSIGN_OR_RETURN(p.session, bench.NewClutterScene(sc.seed, sc.classes));
  auto obs = bench.Observe(p.session);
  if (!obs.ok()) {
    bench.Close(p.session);
    return obs.status();
  }
  p.obs = std::move(*obs);
  auto d = reasoner.Reason(p.obs.scene, kTargetId, "", reasoner::FeedbackMemory{});
  const ObjectInstance* target = FindObject(p.obs.scene, kTargetId);
  if (!d.ok() || target == nullptr) {
    bench.Close(p.session);
    return d.ok() ? absl::NotFoundError("target not perceived") : d.status();
  }
  const double ppm = PixelsPerMetre(p.obs.scene, *target);
  const ImageGrasp& g = d->grasp;
  const Eigen::Vector2d jaw = (g.p2_px - g.p1_px).normalized();
  const Eigen::Vector2d across(-jaw.y(), jaw.x());
  const Eigen::Vector2d shift = ppm * (sc.across_m * across + sc.along_m * jaw) + extra_shift_px;
  p.decision = *d;
  p.decision.grasp = simtrial::TransformGrasp(g, shift, sc.rotate_rad);
  // Within the jaws' travel: a width the controller refuses is no attempt.
  const reasoner::GripperConfig& jaws = reasoner.config().gripper;
  p.decision.width_m = std::clamp(d->width_m * sc.width_scale, jaws.min_object_width_m,
                                  jaws.max_object_width_m);
  p.decision.alternatives.clear();
  return p;
}

Attempt RunAttempt(simtrial::SimTrialBench& bench, const reasoner::Reasoner& reasoner, int i) {
  Attempt a;
  a.scenario = DrawScenario(i);
  auto p = Prepare(bench, reasoner, a.scenario, Eigen::Vector2d::Zero());
  if (!p.ok()) {
    a.why = std::string(p.status().message());
    return a;
  }
  auto outcome = bench.Execute(p->session, p->obs, p->decision);
  if (!outcome.ok() || !outcome->motion_ok) {
    a.why = outcome.ok() ? outcome->message : std::string(outcome.status().message());
    bench.Close(p->session);
    return a;
  }
  auto after = bench.Observe(p->session);
  bench.Close(p->session);
  if (!after.ok()) {
    a.why = std::string(after.status().message());
    return a;
  }
  a.ran = true;
  a.truth = Label(outcome->at_end, p->obs.scene.camera);
  JudgeInput in;
  in.before = &p->obs.scene;
  in.after = &after->scene;
  in.decision = p->decision;
  in.final_opening_m = outcome->final_opening_m;
  auto j = Judge(in);
  if (!j.ok()) {
    a.why = std::string(j.status().message());
    a.judged = Verdict::kUnspecified;
    return a;
  }
  a.judgement = *j;
  a.judged = j->verdict;
  char buf[200];
  std::snprintf(buf, sizeof buf, "held %d off %d dropped %d zone %d at (%.3f, %.3f) z %.3f",
                outcome->at_end.held, outcome->at_end.off_table, outcome->at_end.dropped,
                outcome->at_end.in_correct_zone, outcome->at_end.xy_m.x(),
                outcome->at_end.xy_m.y(), outcome->at_end.z_m);
  a.truth_detail = buf;
  return a;
}

// Replays the attempt's scenario with its grasp shifted by `shift_px`; true when the target
// ends in its zone. nullopt when the replay could not run.
std::optional<bool> Replay(simtrial::SimTrialBench& bench, const reasoner::Reasoner& reasoner,
                           const Attempt& a, const Eigen::Vector2d& shift_px) {
  auto p = Prepare(bench, reasoner, a.scenario, shift_px);
  if (!p.ok()) return std::nullopt;
  auto outcome = bench.Execute(p->session, p->obs, p->decision);
  bench.Close(p->session);
  if (!outcome.ok() || !outcome->motion_ok) return std::nullopt;
  return Label(outcome->at_end, p->obs.scene.camera) == Verdict::kSuccess;
}

// Runs f(0..n-1) on kThreads threads: a trial mostly waits on the simulator's step round trips, so
// more threads than cores still shorten it.
template <typename F>
void Parallel(int n, F f) {
  std::atomic<int> next{0};
  auto worker = [&] {
    for (int i; (i = next++) < n;) f(i);
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) threads.emplace_back(worker);
  for (std::thread& t : threads) t.join();
}

int Index(Verdict v) { return static_cast<int>(v); }

TEST(SimJudge, VerdictMatchesTheSimulatorAndTheShiftHelps) {
  auto bench = simtrial::SimTrialBench::Start(512);
  ASSERT_TRUE(bench.ok()) << bench.status();
  auto reasoner = reasoner::Reasoner::Create(reasoner::ReasonerConfig{});
  ASSERT_TRUE(reasoner.ok()) << reasoner.status();
  const int n = Attempts();

  std::vector<Attempt> attempts(n);
  const bool verbose = std::getenv("CLASP_SIM_VERBOSE") != nullptr;
  Parallel(n, [&](int i) {
    if (verbose) std::fprintf(stderr, "attempt %d start\n", i);
    attempts[i] = RunAttempt(**bench, **reasoner, i);
    if (verbose) std::fprintf(stderr, "attempt %d done\n", i);
  });

  // Confusion matrix [truth][judged] over UNSPECIFIED (judge error), SUCCESS, ADJUST, REMOVED.
  int confusion[4][4] = {};
  int ran = 0, correct = 0;
  for (const Attempt& a : attempts) {
    if (!a.ran) {
      std::printf("  attempt %llu skipped: %s\n", static_cast<unsigned long long>(a.scenario.seed),
                  a.why.c_str());
      continue;
    }
    ++ran;
    ++confusion[Index(a.truth)][Index(a.judged)];
    correct += a.truth == a.judged;
    if (a.truth != a.judged) {
      std::printf("  mismatch %s seed %llu: truth %s (%s), judged %s: %s\n",
                  ObjectClassName(a.scenario.classes[0]),
                  static_cast<unsigned long long>(a.scenario.seed), VerdictName(a.truth),
                  a.truth_detail.c_str(), VerdictName(a.judged),
                  a.judgement.rationale.c_str());
    }
  }
  std::printf("truth \\ judged     SUCCESS  ADJUST  REMOVED  error\n");
  for (Verdict t : {Verdict::kSuccess, Verdict::kAdjustmentNeeded, Verdict::kObjectRemoved}) {
    std::printf("%-18s %7d %7d %8d %6d\n", VerdictName(t), confusion[Index(t)][1],
                confusion[Index(t)][2], confusion[Index(t)][3], confusion[Index(t)][0]);
  }
  std::printf("verdict accuracy %d / %d (%.1f%%), %d attempts skipped\n", correct, ran,
              ran ? 100.0 * correct / ran : 0.0, n - ran);
  // Every attempt runs: a perturbed grasp that the servo-limited arm's guard stops (a pad
  // landing on the object, the palm touching it) is an attempt like any other: the arm rises
  // out of contact to sleep and the judger sees what it left. No address-space cap: the
  // world that used to diverge here (seed 7300141, a cylinder pressed rigidly against the
  // table by the gripper) no longer does, and a diverged world fails its calls with
  // FAILED_PRECONDITION instead of allocating.
  EXPECT_EQ(ran, n) << "every attempt must run";
  EXPECT_GE(correct, 0.975 * ran);  // measured 294 / 300 (98.0%)
  // A real mix of outcomes: each of success and adjustment is at least 15% of the attempts.
  const int successes = confusion[1][0] + confusion[1][1] + confusion[1][2] + confusion[1][3];
  const int adjusts = confusion[2][0] + confusion[2][1] + confusion[2][2] + confusion[2][3];
  EXPECT_GE(successes, 0.15 * ran);
  EXPECT_GE(adjusts, 0.15 * ran);

  // The suggested shift against a random shift of the same length, on the same failures.
  std::vector<int> failed;
  for (int i = 0; i < n; ++i) {
    const Attempt& a = attempts[i];
    if (a.ran && a.truth == Verdict::kAdjustmentNeeded && a.judged == a.truth &&
        a.judgement.correction.shift_px.norm() > 0.5) {
      failed.push_back(i);
    }
  }
  std::vector<std::optional<bool>> suggested(failed.size()), random(failed.size());
  Parallel(static_cast<int>(2 * failed.size()), [&](int r) {
    const Attempt& a = attempts[failed[r / 2]];
    const Eigen::Vector2d s = a.judgement.correction.shift_px;
    if (r % 2 == 0) {
      suggested[r / 2] = Replay(**bench, **reasoner, a, s);
    } else {
      std::mt19937_64 rng(a.scenario.seed ^ 0x5eedULL);
      const double phi = std::uniform_real_distribution<double>(-kPi, kPi)(rng);
      random[r / 2] = Replay(**bench, **reasoner, a, s.norm() * Eigen::Vector2d(std::cos(phi),
                                                                               std::sin(phi)));
    }
  });
  int pairs = 0, suggested_ok = 0, random_ok = 0;
  for (size_t k = 0; k < failed.size(); ++k) {
    if (!suggested[k].has_value() || !random[k].has_value()) continue;
    ++pairs;
    suggested_ok += *suggested[k];
    random_ok += *random[k];
  }
  std::printf("next grasp placed: suggested shift %d / %d (%.1f%%), random shift %d / %d "
              "(%.1f%%), over %zu failures\n",
              suggested_ok, pairs, pairs ? 100.0 * suggested_ok / pairs : 0.0, random_ok, pairs,
              pairs ? 100.0 * random_ok / pairs : 0.0, failed.size());
  EXPECT_GE(pairs, 20) << "too few failures to compare the shifts";
  EXPECT_GT(suggested_ok, random_ok);
}

}  // namespace
}  // namespace clasp::judger
