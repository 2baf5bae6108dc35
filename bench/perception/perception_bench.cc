// Per-frame latency of the default (geometric) pathway, RGB only and the oracle backend at
// 128x128 and 512x512 on one core (cv::setNumThreads(1)), on synthetic scenes of 8 objects
// with zone markings, with a classifier trained on synthetic scenes at start-up. Also the
// instruction parser and the resolver.

#include <cstdio>
#include <map>

#include "benchmark/benchmark.h"
#include "opencv2/core.hpp"
#include "services/perception/perceiver.h"
#include "services/perception/synthetic_scene.h"
#include "services/perception/training_data.h"

namespace clasp::perception {
namespace {

const Perceiver& TrainedPerceiver() {
  static const Perceiver* p = [] {
    auto samples = CollectSamples(SyntheticFrameSource(40, 3, {512, 128}), HarvestOptions{});
    auto model = ObjectClassifier::Train(samples.value());
    return new Perceiver(std::move(model).value());
  }();
  return *p;
}

struct Fixture {
  synthetic::SyntheticScene scene;
  synthetic::SyntheticFrame frame;
  OracleInput oracle;
};

const Fixture& SceneOfSize(int size_px) {
  static std::map<int, Fixture>* cache = new std::map<int, Fixture>();
  auto it = cache->find(size_px);
  if (it != cache->end()) return it->second;
  Fixture f;
  f.scene = synthetic::RandomScene(8, 42, synthetic::TopDownCamera(size_px), true).value();
  f.frame = synthetic::Render(f.scene, 0.0005, 1);
  f.oracle.instance_ids = f.frame.instance_ids;
  for (const auto& o : f.scene.objects) f.oracle.classes.push_back(o.object_class);
  return cache->emplace(size_px, std::move(f)).first->second;
}

void BM_PerceiveRgbd(benchmark::State& state) {
  cv::setNumThreads(1);
  const Fixture& f = SceneOfSize(static_cast<int>(state.range(0)));
  const Perceiver& p = TrainedPerceiver();
  size_t objects = 0;
  for (auto _ : state) {
    auto r = p.Perceive(f.frame.rgb, f.frame.depth, f.scene.camera, "pick up the biggest ball");
    objects = r->scene.objects.size();
    benchmark::DoNotOptimize(r);
  }
  state.counters["objects"] = static_cast<double>(objects);
}
BENCHMARK(BM_PerceiveRgbd)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

void BM_PerceiveRgbOnly(benchmark::State& state) {
  cv::setNumThreads(1);
  const Fixture& f = SceneOfSize(static_cast<int>(state.range(0)));
  const Perceiver& p = TrainedPerceiver();
  PerceptionStream stream(&p, PerceiveOptions{});  // colour model learnt once, then reused
  size_t objects = 0;
  for (auto _ : state) {
    auto r = stream.Next(f.frame.rgb, cv::Mat(), f.scene.camera, "");
    objects = r->scene.objects.size();
    benchmark::DoNotOptimize(r);
  }
  state.counters["objects"] = static_cast<double>(objects);
}
BENCHMARK(BM_PerceiveRgbOnly)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

void BM_PerceiveOracle(benchmark::State& state) {
  cv::setNumThreads(1);
  const Fixture& f = SceneOfSize(static_cast<int>(state.range(0)));
  PerceiveOptions options;
  options.backend = PerceptionBackend::kOracle;
  options.oracle = &f.oracle;
  const Perceiver p;
  for (auto _ : state) {
    auto r = p.Perceive(f.frame.rgb, f.frame.depth, f.scene.camera, "", options);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_PerceiveOracle)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

void BM_ParseInstruction(benchmark::State& state) {
  for (auto _ : state) {
    auto r = ParseInstruction(
        "please put the biggest red bal left of the teddy bear into the toys zone");
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_ParseInstruction)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace clasp::perception

BENCHMARK_MAIN();
