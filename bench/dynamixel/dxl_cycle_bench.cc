// Control-cycle latency of DynamixelArm over the emulated pty bus: one SYNC_READ of the
// state block (Goal Position .. Present Position, 116..135: 9 servos × 20 bytes) plus one
// SYNC_WRITE of the arm goal (Profile Acceleration .. Goal Position, 108..119: 6 × 12 bytes),
// with the servos' Return Delay Time 0 (what Connect writes, as Interbotix) and 250 (500 µs,
// the factory value), each with the emulator at memory speed and with the replies' wire time
// at 1 Mbps modelled, against the wire-time minimum of those packets.
// A pty carries bytes at memory speed, so the memory-speed figure is software + scheduling
// latency; on a real bus the wire time and the adapter latency add to it.

#include <algorithm>
#include <array>
#include <cstdio>
#include <map>
#include <utility>
#include <vector>

#include "benchmark/benchmark.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dynamixel_arm.h"

namespace clasp::dynamixel {
namespace {

// The state SYNC_READ asks all nine servos (the shadows too, for their faults and load).
constexpr std::array<uint8_t, 9> kAllIds = {1, 2, 3, 4, 5, 6, 7, 8, 9};

struct CycleBytes {
  size_t sync_read_request, sync_read_replies, sync_write;
  size_t total() const { return sync_read_request + sync_read_replies + sync_write; }
};

// Sizes of the real packets of one control cycle.
CycleBytes MeasureCycleBytes() {
  CycleBytes b{};
  b.sync_read_request = EncodeInstruction(kBroadcastId, Instruction::kSyncRead,
                                          SyncReadParams(ct::kGoalPosition, 20, kAllIds))
                            ->size();
  const std::vector<uint8_t> state(20, 0);
  b.sync_read_replies = kAllIds.size() * EncodeStatus(1, 0, state)->size();
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> goals;
  for (uint8_t id : kJointServoIds) goals.push_back({id, std::vector<uint8_t>(12, 0)});
  b.sync_write = EncodeInstruction(kBroadcastId, Instruction::kSyncWrite,
                                   *SyncWriteParams(ct::kProfileAcceleration, 12, goals))
                     ->size();
  return b;
}

struct Rig {
  std::unique_ptr<EmulatorServer> server;
  std::unique_ptr<controller::DynamixelArm> arm;
};

// One emulator + arm per (Return Delay Time, wire time modelled) configuration.
Rig& SharedRig(int return_delay_units, bool wire) {
  static std::map<std::pair<int, bool>, Rig*> rigs;
  Rig*& r = rigs[{return_delay_units, wire}];
  if (r != nullptr) return *r;
  r = new Rig;
  EmulatorOptions e;
  e.return_delay_units = static_cast<uint8_t>(return_delay_units);
  e.wire_baud = wire ? 1'000'000 : 0;
  r->server = std::move(*EmulatorServer::CreatePty(e));
  r->server->Start();
  controller::DynamixelArmOptions o;
  o.device = r->server->device_path();
  o.return_delay_units = static_cast<uint8_t>(return_delay_units);
  r->arm = std::move(*controller::DynamixelArm::Open(o));
  if (absl::Status s = r->arm->Connect(); !s.ok()) {
    std::fprintf(stderr, "connect failed: %s\n", s.ToString().c_str());
    std::abort();
  }
  return *r;
}

Rig& SharedRig() { return SharedRig(0, false); }

// Args: Return Delay Time units (0 or 250 = 500 µs), wire time modelled (0/1).
void BM_ControlCycle(benchmark::State& state) {
  Rig& rig = SharedRig(static_cast<int>(state.range(0)), state.range(1) != 0);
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
BENCHMARK(BM_ControlCycle)
    ->ArgNames({"rdt_units", "wire"})
    ->Args({0, 0})
    ->Args({250, 0})
    ->Args({0, 1})
    ->Args({250, 1})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond)
    ->MinTime(2.0);

void BM_SyncReadState(benchmark::State& state) {
  Rig& rig = SharedRig();
  for (auto _ : state) {
    auto r = rig.arm->bus().SyncRead(ct::kGoalPosition, 20, kAllIds);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_SyncReadState)->UseRealTime()->Unit(benchmark::kMicrosecond)->MinTime(1.0);

void BM_PacketEncodeDecode(benchmark::State& state) {
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> goals;
  for (uint8_t id : kJointServoIds) goals.push_back({id, std::vector<uint8_t>(12, 0xFF)});
  const auto params = *SyncWriteParams(ct::kProfileAcceleration, 12, goals);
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
  // Each of the 9 replies waits its servo's Return Delay Time (factory 250 × 2 µs).
  const double rdt_us = 9 * 500.0;
  std::printf(
      "Theoretical bus minimum at 1 Mbps (10 bits/byte):\n"
      "  SYNC_READ request %zu B + 9 status replies %zu B + SYNC_WRITE %zu B = %zu B\n"
      "  Return Delay Time 0:      %.0f us per cycle -> at most %.0f cycles/s\n"
      "  Return Delay Time 500 us: %.0f us per cycle -> at most %.0f cycles/s\n"
      "  (+ 2 x the USB adapter's latency timer per transaction on real hardware: 2 ms at 1 ms, "
      "32 ms at the stock 16 ms)\n\n",
      b.sync_read_request, b.sync_read_replies, b.sync_write, b.total(), wire_us, 1e6 / wire_us,
      wire_us + rdt_us, 1e6 / (wire_us + rdt_us));
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
