// Control-cycle latency of DynamixelArm over the emulated pty bus: one SYNC_READ of the
// state block (7 servos × 10 bytes) plus one SYNC_WRITE of the goal block (7 × 20 bytes),
// compared with the wire-time minimum of those packets at 1 Mbps (10 bits per byte).
// The pty carries bytes at memory speed, so the measured figure is software + scheduling
// latency; on a real bus the wire time adds to it.

#include <algorithm>
#include <cstdio>
#include <vector>

#include "benchmark/benchmark.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dynamixel_arm.h"

namespace clasp::dynamixel {
namespace {

struct CycleBytes {
  size_t sync_read_request, sync_read_replies, sync_write;
  size_t total() const { return sync_read_request + sync_read_replies + sync_write; }
};

// Sizes of the real packets of one control cycle.
CycleBytes MeasureCycleBytes() {
  CycleBytes b{};
  b.sync_read_request = EncodeInstruction(kBroadcastId, Instruction::kSyncRead,
                                          SyncReadParams(ct::kPresentCurrent, 10, kPrimaryIds))
                            ->size();
  const std::vector<uint8_t> state(10, 0);
  b.sync_read_replies = kPrimaryIds.size() * EncodeStatus(1, 0, state)->size();
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> goals;
  for (uint8_t id : kPrimaryIds) goals.push_back({id, std::vector<uint8_t>(20, 0)});
  b.sync_write = EncodeInstruction(kBroadcastId, Instruction::kSyncWrite,
                                   *SyncWriteParams(ct::kGoalPwm, 20, goals))
                     ->size();
  return b;
}

struct Rig {
  std::unique_ptr<EmulatorServer> server;
  std::unique_ptr<controller::DynamixelArm> arm;
};

Rig& SharedRig() {
  static Rig* rig = [] {
    auto* r = new Rig;
    r->server = std::move(*EmulatorServer::CreatePty({}));
    r->server->Start();
    controller::DynamixelArmOptions o;
    o.device = r->server->device_path();
    r->arm = std::move(*controller::DynamixelArm::Open(o));
    if (absl::Status s = r->arm->Connect(); !s.ok()) {
      std::fprintf(stderr, "connect failed: %s\n", s.ToString().c_str());
      std::abort();
    }
    return r;
  }();
  return *rig;
}

void BM_ControlCycle(benchmark::State& state) {
  Rig& rig = SharedRig();
  controller::ArmGoal goal;
  goal.position_rad << 0, -1.80, 1.55, 0, 0.8, 0;
  int64_t errors = 0;
  std::vector<double> cycle_us;
  cycle_us.reserve(1 << 16);
  for (auto _ : state) {
    const absl::Time t0 = absl::Now();
    absl::Status s = rig.arm->ReadState().status();
    if (s.ok()) s = rig.arm->WriteGoal(goal);
    if (!s.ok()) {
      // Report and reconnect so one failure does not spoil the measurement.
      if (errors++ == 0) std::fprintf(stderr, "cycle failed: %s\n", s.ToString().c_str());
      rig.arm->Connect().IgnoreError();
    }
    cycle_us.push_back(absl::ToDoubleMicroseconds(absl::Now() - t0));
  }
  std::sort(cycle_us.begin(), cycle_us.end());
  const auto pct = [&](double p) {
    return cycle_us.empty() ? 0.0 : cycle_us[static_cast<size_t>(p * (cycle_us.size() - 1))];
  };
  state.counters["p50_us"] = pct(0.50);
  state.counters["p99_us"] = pct(0.99);
  state.counters["max_us"] = pct(1.0);
  state.counters["cycles_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["errors"] = static_cast<double>(errors);
  state.counters["retries"] = static_cast<double>(rig.arm->bus().stats().retries);
}
BENCHMARK(BM_ControlCycle)->UseRealTime()->Unit(benchmark::kMicrosecond)->MinTime(2.0);

void BM_SyncReadState(benchmark::State& state) {
  Rig& rig = SharedRig();
  for (auto _ : state) {
    auto r = rig.arm->bus().SyncRead(ct::kPresentCurrent, 10, kPrimaryIds);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_SyncReadState)->UseRealTime()->Unit(benchmark::kMicrosecond)->MinTime(1.0);

void BM_PacketEncodeDecode(benchmark::State& state) {
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> goals;
  for (uint8_t id : kPrimaryIds) goals.push_back({id, std::vector<uint8_t>(20, 0xFF)});
  const auto params = *SyncWriteParams(ct::kGoalPwm, 20, goals);
  PacketParser parser;
  for (auto _ : state) {
    auto bytes = EncodeInstruction(kBroadcastId, Instruction::kSyncWrite, params);
    parser.Feed(*bytes);
    auto p = parser.Next();
    benchmark::DoNotOptimize(p);
  }
}
BENCHMARK(BM_PacketEncodeDecode)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace clasp::dynamixel

int main(int argc, char** argv) {
  using clasp::dynamixel::MeasureCycleBytes;
  const auto b = MeasureCycleBytes();
  const double wire_us = b.total() * 10.0 / 1e6 * 1e6;  // 10 bits per byte at 1 Mbps
  std::printf(
      "Theoretical bus minimum at 1 Mbps (10 bits/byte, Return Delay Time 0):\n"
      "  SYNC_READ request %zu B + 7 status replies %zu B + SYNC_WRITE %zu B = %zu B\n"
      "  = %.0f us per cycle -> at most %.0f cycles/s\n\n",
      b.sync_read_request, b.sync_read_replies, b.sync_write, b.total(), wire_us, 1e6 / wire_us);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
