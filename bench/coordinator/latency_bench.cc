// The paper's latency benchmark (Table IV): sort-the-table over 15 objects, STREAMING vs ASYNC,
// on fake stages whose latencies model the real ones, scaled down in time by --time_scale.
// Prints total time, mean time per object and its variance (in model seconds, i.e. measured
// time divided by the scale), and the ratios. Paper: 1613.3 s / 107.6 s / 1353.3 s^2 streaming,
// 970.9 s / 64.7 s / 547.8 s^2 asynchronous (-39.8 % total).
//
// Latency model (model seconds, assumptions, not measurements of the real services): capture
// 0.2; perception U(1, 3); reasoner U(lo, hi) and judger U(lo, hi) with --reason_lo/--reason_hi
// (default 2-8 s, a VLM-sized call); arm phases approach 3, descend 1.5, close 1, lift 1.5,
// transport 4, place 1.5, release 0.5, retreat 3 (16 s a pick, a WidowX at moderate speed);
// sleep 3. Every third object misses its first grasp (judge → feedback → retry) and every
// fifth misses twice, so the judger sits on the critical path of the streaming policy.

#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "absl/time/clock.h"
#include "benchmark/benchmark.h"
#include "services/coordinator/closed_loop.h"
#include "tests/coordinator/fake_stages.h"

namespace clasp::coordinator {
namespace {

struct Config {
  double time_scale = 0.01;
  int objects = 15;
  double reason_lo_s = 2.0;
  double reason_hi_s = 8.0;
  uint64_t seed = 7;
};
Config g_config;

struct RunFigures {
  bool done = false;
  double total_s = 0.0;  // model seconds
  double mean_s = 0.0;
  double variance_s2 = 0.0;
  int attempts = 0;
  int placed = 0;
  std::string records;
};
RunFigures g_figures[2];

absl::Duration Model(double seconds) { return absl::Seconds(seconds * g_config.time_scale); }
fakes::Latency Uniform(double lo, double hi) { return {Model(lo), Model(hi)}; }

fakes::FakeLatencies ModelLatencies() {
  fakes::FakeLatencies l;
  l.capture = fakes::Fixed(Model(0.2));
  l.perceive = Uniform(1.0, 3.0);
  l.reason = Uniform(g_config.reason_lo_s, g_config.reason_hi_s);
  l.judge = Uniform(g_config.reason_lo_s, g_config.reason_hi_s);
  l.approach = fakes::Fixed(Model(3.0));
  l.descend = fakes::Fixed(Model(1.5));
  l.close = fakes::Fixed(Model(1.0));
  l.lift = fakes::Fixed(Model(1.5));
  l.transport = fakes::Fixed(Model(4.0));
  l.place = fakes::Fixed(Model(1.5));
  l.release = fakes::Fixed(Model(0.5));
  l.retreat = fakes::Fixed(Model(3.0));
  l.sleep = fakes::Fixed(Model(3.0));
  return l;
}

RunFigures RunOnce(Policy policy) {
  std::vector<fakes::FakeObject> objects = fakes::RowOfObjects(g_config.objects);
  for (size_t i = 0; i < objects.size(); ++i) {
    if (i % 5 == 4) {
      objects[i].script = {fakes::GraspScript::kMiss, fakes::GraspScript::kMiss};
    } else if (i % 3 == 2) {
      objects[i].script = {fakes::GraspScript::kMiss};
    }
  }
  auto world = std::make_shared<fakes::FakeWorld>(objects, fakes::DefaultZones(), ModelLatencies(),
                                                  g_config.seed);
  RobotStages stages = world->MakeStages("bench");
  LoopOptions options;
  options.policy = policy;
  options.max_attempts = 3;
  WorkerPool pool(3);
  absl::StatusOr<LoopResult> r =
      RunClosedLoop(stages, "put every object in its zone", options, nullptr, &pool, CancelToken());
  RunFigures f;
  if (!r.ok()) {
    std::fprintf(stderr, "run failed: %s\n", std::string(r.status().message()).c_str());
    return f;
  }
  f.done = true;
  f.total_s = absl::ToDoubleSeconds(r->elapsed) / g_config.time_scale;
  const double n = static_cast<double>(r->objects.size());
  for (const ObjectResult& o : r->objects) {
    f.mean_s += absl::ToDoubleSeconds(o.elapsed) / g_config.time_scale / n;
    f.placed += o.outcome == ObjectOutcome::kPlaced;
  }
  for (const ObjectResult& o : r->objects) {
    const double d = absl::ToDoubleSeconds(o.elapsed) / g_config.time_scale - f.mean_s;
    f.variance_s2 += d * d / (n > 1 ? n - 1 : 1);  // sample variance
  }
  f.attempts = static_cast<int>(r->attempts.size());
  for (const AttemptRecord& a : r->attempts) f.records += a.DebugString() + "\n";
  return f;
}

void BM_SortTable(benchmark::State& state) {
  const Policy policy = static_cast<Policy>(state.range(0));
  RunFigures f;
  for (auto _ : state) {
    const absl::Time start = absl::Now();
    f = RunOnce(policy);
    state.SetIterationTime(absl::ToDoubleSeconds(absl::Now() - start));
  }
  state.counters["total_model_s"] = f.total_s;
  state.counters["mean_per_object_model_s"] = f.mean_s;
  state.counters["variance_model_s2"] = f.variance_s2;
  state.counters["attempts"] = f.attempts;
  state.counters["placed"] = f.placed;
  g_figures[state.range(0)] = f;
}
BENCHMARK(BM_SortTable)
    ->Arg(static_cast<int>(Policy::kStreaming))
    ->Arg(static_cast<int>(Policy::kAsync))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

double Change(double streaming, double async) { return 100.0 * (async - streaming) / streaming; }

void PrintTable() {
  const RunFigures& s = g_figures[0];
  const RunFigures& a = g_figures[1];
  if (!s.done || !a.done) return;
  std::printf(
      "\nTable IV (model seconds; time scale %.4g, %d objects, reasoner/judger U(%.1f, %.1f) s)\n",
      g_config.time_scale, g_config.objects, g_config.reason_lo_s, g_config.reason_hi_s);
  std::printf("%-22s %14s %14s %14s %9s %7s\n", "policy", "total (s)", "mean/object (s)",
              "variance (s^2)", "attempts", "placed");
  std::printf("%-22s %14.1f %14.1f %14.1f %9d %7d\n", "streaming", s.total_s, s.mean_s,
              s.variance_s2, s.attempts, s.placed);
  std::printf("%-22s %14.1f %14.1f %14.1f %9d %7d\n", "async", a.total_s, a.mean_s, a.variance_s2,
              a.attempts, a.placed);
  std::printf("%-22s %13.1f%% %13.1f%% %13.1f%%\n", "async vs streaming",
              Change(s.total_s, a.total_s), Change(s.mean_s, a.mean_s),
              Change(s.variance_s2, a.variance_s2));
  std::printf("%-22s %13.1f%% %13.1f%% %13.1f%%\n", "paper (Table IV)", Change(1613.3, 970.9),
              Change(107.6, 64.7), Change(1353.3, 547.8));
  std::printf("same decisions under both policies: %s\n", s.records == a.records ? "yes" : "NO");
}

// Strips --time_scale=, --objects=, --reason_lo=, --reason_hi=, --seed= before Google Benchmark.
void ParseFlags(int* argc, char** argv) {
  int out = 1;
  for (int i = 1; i < *argc; ++i) {
    const char* a = argv[i];
    const auto value = [a](const char* name) -> const char* {
      const size_t n = std::strlen(name);
      return std::strncmp(a, name, n) == 0 ? a + n : nullptr;
    };
    if (const char* v = value("--time_scale=")) {
      g_config.time_scale = std::atof(v);
    } else if (const char* v2 = value("--objects=")) {
      g_config.objects = std::atoi(v2);
    } else if (const char* v3 = value("--reason_lo=")) {
      g_config.reason_lo_s = std::atof(v3);
    } else if (const char* v4 = value("--reason_hi=")) {
      g_config.reason_hi_s = std::atof(v4);
    } else if (const char* v5 = value("--seed=")) {
      g_config.seed = std::strtoull(v5, nullptr, 10);
    } else {
      argv[out++] = argv[i];
    }
  }
  *argc = out;
  if (g_config.time_scale <= 0.0) g_config.time_scale = 0.01;
  if (g_config.objects < 1 || g_config.objects > 15) g_config.objects = 15;
}

}  // namespace
}  // namespace clasp::coordinator

int main(int argc, char** argv) {
  clasp::coordinator::ParseFlags(&argc, argv);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  clasp::coordinator::PrintTable();
  return 0;
}
