// Per-frame latency of the default (geometric) pathway, RGB only and the oracle backend at
// 128x128 and 512x512 on one core (cv::setNumThreads(1)), on synthetic scenes of 8 objects
// with zone markings, with a classifier trained on synthetic scenes at start-up. Also the
// instruction parser and the resolver. BM_PerceiveSim*: the committed classifier on frames the
// simulator renders (16 cluttered scenes of 6..10 objects, the folded arm in view, cycled),
// the input the 5 ms target at 512x512 is about.

#include <cstdio>
#include <map>
#include <thread>
#include <vector>

#include "absl/time/clock.h"
#include "benchmark/benchmark.h"
#include "clasp/v1/perception.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/perception/grpc/perception_service.h"
#include "opencv2/core.hpp"
#include "services/perception/perceiver.h"
#include "services/perception/synthetic_scene.h"
#include "services/perception/training_data.h"
#include "services/simulator/world.h"
#include "services/simulator/world_render.h"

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

#ifdef CLASP_PERCEPTION_MODEL
struct SimFrames {
  CameraModel camera;
  std::vector<render::RenderedFrame> frames;
};

const SimFrames& SimFramesOfSize(int size_px) {
  static std::map<int, SimFrames>* cache = new std::map<int, SimFrames>();
  auto it = cache->find(size_px);
  if (it != cache->end()) return it->second;
  SimFrames f;
  f.camera = sim::DefaultCamera(size_px, size_px, 0.0).value();
  sim::World world;
  for (std::uint64_t seed = 1; f.frames.size() < 16; ++seed) {
    sim::ResetRequest reset;
    reset.seed = seed;
    reset.num_objects = 6 + static_cast<int>(seed % 5);
    if (!world.Reset(reset).ok()) continue;
    f.frames.push_back(sim::RenderWorld(world, f.camera).value());
  }
  return cache->emplace(size_px, std::move(f)).first->second;
}

const Perceiver& CommittedPerceiver() {
  static const Perceiver* p =
      new Perceiver(Perceiver::FromModelFile(CLASP_PERCEPTION_MODEL).value());
  return *p;
}

void BM_PerceiveSimRgbd(benchmark::State& state) {
  cv::setNumThreads(1);
  const SimFrames& f = SimFramesOfSize(static_cast<int>(state.range(0)));
  const Perceiver& p = CommittedPerceiver();
  size_t i = 0, objects = 0;
  for (auto _ : state) {
    const render::RenderedFrame& frame = f.frames[i++ % f.frames.size()];
    auto r = p.Perceive(frame.rgb, frame.depth, f.camera, "pick up the biggest ball");
    objects += r->scene.objects.size();
    benchmark::DoNotOptimize(r);
  }
  state.counters["objects_per_frame"] = static_cast<double>(objects) / std::max<size_t>(1, i);
}
BENCHMARK(BM_PerceiveSimRgbd)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

void BM_PerceiveSimRgbOnly(benchmark::State& state) {
  cv::setNumThreads(1);
  const SimFrames& f = SimFramesOfSize(static_cast<int>(state.range(0)));
  const Perceiver& p = CommittedPerceiver();
  PerceptionStream stream(&p, PerceiveOptions{});
  size_t i = 0;
  for (auto _ : state) {
    const render::RenderedFrame& frame = f.frames[i++ % f.frames.size()];
    auto r = stream.Next(frame.rgb, cv::Mat(), f.camera, "");
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_PerceiveSimRgbOnly)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

// StreamPerceive throughput over a localhost TCP channel: the client writes frames (PNG rgb,
// FLOAT32 depth, as the coordinator sends them) on one thread while it reads the scenes on
// another, so encoding, transport, decoding and perception overlap as in a live stream.
// Reported: frames per second of wall time and the mean latency from write to scene.
void BM_StreamPerceive(benchmark::State& state) {
  const int size_px = static_cast<int>(state.range(0));
  const SimFrames& f = SimFramesOfSize(size_px);
  std::vector<v1::PerceiveRequest> requests;
  for (const render::RenderedFrame& frame : f.frames) {
    v1::PerceiveRequest req;
    *req.mutable_frame() = ToProtoFrame(frame.rgb, frame.depth, f.camera).value();
    requests.push_back(std::move(req));  // no instruction: a target not in view ends a stream
  }
  perception::PerceptionServiceImpl service(CommittedPerceiver(),
                                            perception::PerceptionBackend::kGeometric);
  GrpcServer server(ServerOptions{});
  server.AddService(&service, "clasp.v1.PerceptionService");
  if (!server.Start().ok()) {
    state.SkipWithError("cannot start the perception server");
    return;
  }
  auto stub = v1::PerceptionService::NewStub(MakeChannel(server.address()));
  constexpr int kFramesPerIteration = 32;
  double latency_s = 0.0;
  int64_t frames = 0;
  for (auto _ : state) {
    grpc::ClientContext ctx;
    auto stream = stub->StreamPerceive(&ctx);
    std::vector<absl::Time> sent(kFramesPerIteration);
    const absl::Time start = absl::Now();
    std::thread writer([&] {
      for (int i = 0; i < kFramesPerIteration; ++i) {
        sent[i] = absl::Now();
        if (!stream->Write(requests[i % requests.size()])) break;
      }
      stream->WritesDone();
    });
    v1::PerceiveResponse resp;
    int received = 0;
    while (received < kFramesPerIteration && stream->Read(&resp)) {
      latency_s += absl::ToDoubleSeconds(absl::Now() - sent[received]);
      ++received;
    }
    writer.join();
    const grpc::Status status = stream->Finish();
    state.SetIterationTime(absl::ToDoubleSeconds(absl::Now() - start));
    if (!status.ok() || received != kFramesPerIteration) {
      state.SkipWithError(("the stream ended early: " + status.error_message()).c_str());
      break;
    }
    frames += received;
  }
  server.Shutdown();
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
  state.counters["mean_latency_ms"] = frames > 0 ? 1e3 * latency_s / frames : 0.0;
}
// What a StreamPerceive frame costs besides perception: the frame's encoding (PNG rgb, FLOAT32
// depth) and decoding, each done once per request; the response's scene carries the frame too.
void BM_FrameEncodeDecode(benchmark::State& state) {
  const SimFrames& f = SimFramesOfSize(static_cast<int>(state.range(0)));
  const render::RenderedFrame& frame = f.frames.front();
  for (auto _ : state) {
    v1::Frame encoded = ToProtoFrame(frame.rgb, frame.depth, f.camera).value();
    auto decoded = FromProtoFrame(encoded, "frame");
    benchmark::DoNotOptimize(decoded);
  }
}
BENCHMARK(BM_FrameEncodeDecode)->Arg(128)->Arg(512)->Unit(benchmark::kMillisecond);

BENCHMARK(BM_StreamPerceive)->Arg(128)->Arg(512)->UseManualTime()->Unit(benchmark::kMillisecond);
#endif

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
