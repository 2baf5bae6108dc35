#include "tools/eval/eval_experiments.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <mutex>
#include <random>
#include <thread>

#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "services/coordinator/closed_loop.h"
#include "tests/coordinator/fake_stages.h"

namespace clasp::eval {
namespace {

std::vector<ObjectClass> AllClasses() {
  std::vector<ObjectClass> out;
  for (int i = 1; i <= kNumObjectClasses; ++i) out.push_back(static_cast<ObjectClass>(i));
  return out;
}

std::vector<ObjectClass> Targets(const ExperimentOptions& o) {
  return o.objects.empty() ? AllClasses() : o.objects;
}

// Seed of trial `i` on `target`: the same across configurations and methods (paired).
uint64_t TrialSeed(const ExperimentOptions& o, ObjectClass target, int i) {
  return o.seed * 100000 + static_cast<uint64_t>(target) * 1000 + static_cast<uint64_t>(i);
}

TrialSpec PickSpec(const ExperimentOptions& o, ObjectClass target, int i) {
  TrialSpec s;
  s.seed = TrialSeed(o, target, i);
  s.scene_classes = ClutterScene(target, s.seed);
  s.profile = o.profile;
  s.max_attempts = 3;
  s.keep_images = i < o.keep_images_per_config;
  return s;
}

}  // namespace

std::vector<ObjectClass> ClutterScene(ObjectClass target, uint64_t seed) {
  // std::mt19937_64's sequence is fixed by the standard (distributions are not): draw by
  // modulo so the scenes are the same with any standard library.
  std::mt19937_64 rng(seed);
  std::vector<ObjectClass> others;
  for (ObjectClass c : AllClasses()) {
    if (c != target) others.push_back(c);
  }
  const int k = 2 + static_cast<int>(rng() % 3);
  std::vector<ObjectClass> scene = {target};
  for (int i = 0; i < k; ++i) {
    const size_t j = rng() % others.size();
    scene.push_back(others[j]);
    others.erase(others.begin() + static_cast<long>(j));
  }
  return scene;
}

std::vector<TrialSpec> AblationTrials(const ExperimentOptions& o) {
  std::vector<TrialSpec> out;
  for (const std::string& config : o.ablation_configs) {
    for (ObjectClass target : Targets(o)) {
      for (int i = 0; i < o.trials_per_object; ++i) {
        TrialSpec s = PickSpec(o, target, i);
        s.experiment = "ablation";
        s.config = config;
        s.perception_prior = config.find('P') != std::string::npos;
        s.judger = config.find('J') != std::string::npos;
        s.heuristic = config.find('H') != std::string::npos;
        out.push_back(s);
      }
    }
  }
  return out;
}

std::vector<TrialSpec> MethodTrials(const ExperimentOptions& o) {
  struct M {
    const char* name;
    Method method;
    bool oracle;
  };
  std::vector<M> methods = {{"clasp", Method::kClasp, false},
                            {"clasp + oracle perception", Method::kClasp, true},
                            {"centroid + principal axis", Method::kCentroidAxis, false},
                            {"geometry-only antipodal", Method::kGeometryOnly, false}};
  if (o.include_vlm) methods.push_back({"clasp (VLM reasoner)", Method::kVlm, false});
  std::vector<TrialSpec> out;
  for (const M& m : methods) {
    for (ObjectClass target : Targets(o)) {
      for (int i = 0; i < o.method_trials_per_object; ++i) {
        TrialSpec s = PickSpec(o, target, i);
        s.experiment = "methods";
        s.config = m.name;
        s.method = m.method;
        s.oracle_perception = m.oracle;
        s.keep_images = false;
        out.push_back(s);
      }
    }
  }
  return out;
}

std::vector<TrialSpec> SortTrials(const ExperimentOptions& o) {
  std::vector<TrialSpec> out;
  for (int i = 0; i < o.sort_tasks; ++i) {
    TrialSpec s;
    s.experiment = "sort";
    s.config = "P+R+H+J";
    s.sort = true;
    s.seed = o.seed * 100000 + 90000 + static_cast<uint64_t>(i);
    std::mt19937_64 rng(s.seed);
    std::vector<ObjectClass> pool = AllClasses();
    for (int k = 0; k < o.sort_objects && !pool.empty(); ++k) {
      const size_t j = rng() % pool.size();
      s.scene_classes.push_back(pool[j]);
      pool.erase(pool.begin() + static_cast<long>(j));
    }
    s.profile = o.profile;
    s.max_attempts = 3;
    s.keep_images = i < o.keep_images_per_config;
    out.push_back(s);
  }
  return out;
}

std::vector<TrialResult> RunTrials(EvalHarness& harness, const std::vector<TrialSpec>& specs,
                                   int jobs, bool progress) {
  std::vector<TrialResult> results(specs.size());
  std::atomic<size_t> next{0};
  std::mutex print_mu;
  int done = 0;
  const absl::Time start = absl::Now();
  const bool tty = ::isatty(2) != 0;
  const auto work = [&] {
    for (size_t i = next++; i < specs.size(); i = next++) {
      absl::StatusOr<TrialResult> r = harness.Run(specs[i]);
      if (r.ok()) {
        results[i] = *std::move(r);
      } else {
        results[i].spec = specs[i];
        results[i].error = std::string(r.status().message());
      }
      std::lock_guard<std::mutex> lock(print_mu);
      ++done;
      if (progress) {
        const double elapsed = absl::ToDoubleSeconds(absl::Now() - start);
        const double eta = elapsed / done * static_cast<double>(specs.size() - done);
        // A terminal gets one line redrawn in place; a log gets a line per trial.
        std::fprintf(stderr, "%s[%4d/%zu] %-10s %-26s %-13s %s  %5.1f s/trial  ETA %3dm%02ds  %s",
                     tty ? "\r" : "", done, specs.size(), specs[i].experiment.c_str(),
                     specs[i].config.c_str(), ObjectClassName(specs[i].scene_classes.front()),
                     results[i].truth_success ? "ok  " : "fail", elapsed / done,
                     static_cast<int>(eta) / 60, static_cast<int>(eta) % 60, tty ? "" : "\n");
        std::fflush(stderr);
      }
    }
  };
  std::vector<std::thread> threads;
  for (int j = 0; j < std::max(1, jobs); ++j) threads.emplace_back(work);
  for (std::thread& t : threads) t.join();
  if (progress && tty && !specs.empty()) std::fprintf(stderr, "\n");
  return results;
}

namespace {

struct PolicyFigures {
  double total_s = 0.0, mean_s = 0.0, var_s2 = 0.0;
  std::string records;
};

// One sort-the-table run of the benchmark's model (latency_bench.cc's RunOnce).
PolicyFigures RunModel(coordinator::Policy policy, double delay_s, double scale, uint64_t seed) {
  namespace fk = coordinator::fakes;
  const auto model = [scale](double s) { return absl::Seconds(s * scale); };
  fk::FakeLatencies l;
  l.capture = fk::Fixed(model(0.2));
  l.perceive = {model(1.0), model(3.0)};
  l.reason = fk::Fixed(model(delay_s));
  l.judge = fk::Fixed(model(delay_s));
  l.approach = fk::Fixed(model(3.0));
  l.descend = fk::Fixed(model(1.5));
  l.close = fk::Fixed(model(1.0));
  l.lift = fk::Fixed(model(1.5));
  l.transport = fk::Fixed(model(4.0));
  l.place = fk::Fixed(model(1.5));
  l.release = fk::Fixed(model(0.5));
  l.retreat = fk::Fixed(model(3.0));
  l.sleep = fk::Fixed(model(3.0));
  std::vector<fk::FakeObject> objects = fk::RowOfObjects(15);
  for (size_t i = 0; i < objects.size(); ++i) {
    if (i % 5 == 4) {
      objects[i].script = {fk::GraspScript::kMiss, fk::GraspScript::kMiss};
    } else if (i % 3 == 2) {
      objects[i].script = {fk::GraspScript::kMiss};
    }
  }
  auto world = std::make_shared<fk::FakeWorld>(objects, fk::DefaultZones(), l, seed);
  coordinator::RobotStages stages = world->MakeStages("latency");
  coordinator::LoopOptions options;
  options.policy = policy;
  options.max_attempts = 3;
  coordinator::WorkerPool pool(3);
  absl::StatusOr<coordinator::LoopResult> r = coordinator::RunClosedLoop(
      stages, "put every object in its zone", options, nullptr, &pool, coordinator::CancelToken());
  PolicyFigures f;
  if (!r.ok()) return f;
  f.total_s = absl::ToDoubleSeconds(r->elapsed) / scale;
  const double n = static_cast<double>(r->objects.size());
  for (const coordinator::ObjectResult& o : r->objects) {
    f.mean_s += absl::ToDoubleSeconds(o.elapsed) / scale / n;
  }
  for (const coordinator::ObjectResult& o : r->objects) {
    const double d = absl::ToDoubleSeconds(o.elapsed) / scale - f.mean_s;
    f.var_s2 += d * d / (n > 1 ? n - 1 : 1);
  }
  for (const coordinator::AttemptRecord& a : r->attempts) f.records += a.DebugString() + "\n";
  return f;
}

}  // namespace

std::vector<LatencyPoint> LatencySweep(const std::vector<double>& delays_s, double time_scale,
                                       uint64_t seed) {
  std::vector<LatencyPoint> out;
  for (double d : delays_s) {
    const PolicyFigures s = RunModel(coordinator::Policy::kStreaming, d, time_scale, seed);
    const PolicyFigures a = RunModel(coordinator::Policy::kAsync, d, time_scale, seed);
    LatencyPoint p;
    p.vlm_delay_s = d;
    p.streaming_total_s = s.total_s;
    p.streaming_mean_s = s.mean_s;
    p.streaming_var_s2 = s.var_s2;
    p.async_total_s = a.total_s;
    p.async_mean_s = a.mean_s;
    p.async_var_s2 = a.var_s2;
    p.same_decisions = !s.records.empty() && s.records == a.records;
    out.push_back(p);
  }
  return out;
}

}  // namespace clasp::eval
