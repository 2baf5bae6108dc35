// The paper's Table IV against the real services: sort-the-table on one seeded simulated
// scene, once under STREAMING and once under ASYNC, through a running coordinator (clasp-stack
// or the six processes). Prints, per policy, the total time, the mean time per object and its
// variance, the arm's motion time and the loop's overhead (total minus motion), then the
// ASYNC/STREAMING ratios and whether both policies made the same decisions. Run it through
// bench/coordinator/table4_stack.sh, which starts clasp-stack with a wall-time-paced arm and,
// optionally, a modelled VLM latency on the reasoner and judger.
//
//   stack_latency --addr=HOST:PORT [--seed=5] [--objects=10]

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "grpcpp/grpcpp.h"

namespace {

using namespace clasp;  // NOLINT

absl::Time FromProto(const google::protobuf::Timestamp& t) {
  return absl::FromUnixSeconds(t.seconds()) + absl::Nanoseconds(t.nanos());
}

struct PolicyFigures {
  bool ok = false;
  std::string state;
  int objects = 0;
  int placed = 0;
  double total_s = 0.0;
  double mean_s = 0.0;
  double variance_s2 = 0.0;
  double motion_s = 0.0;
  // Issue 18: capture and perceive events (speculative ones included), wall time and the
  // services' own compute time (TaskEvent.server_compute_s; 0 from an older stack).
  int capture_perceive_calls = 0;
  double capture_perceive_s = 0.0;
  double capture_perceive_compute_s = 0.0;
  std::vector<std::string> decisions;  // what must not depend on the policy
};

PolicyFigures RunPolicy(v1::CoordinatorService::Stub& stub, v1::Policy policy, int64_t seed,
                        int objects) {
  v1::SubmitTaskRequest req;
  req.set_instruction("put every object in its zone");
  req.set_policy(policy);
  req.set_max_attempts(3);
  req.mutable_deadline()->set_seconds(3600);
  req.set_client_id(absl::StrCat("stack-latency-", policy));
  auto* scene = req.mutable_robot()->mutable_sim_random();
  scene->set_seed(seed);
  scene->set_num_objects(objects);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::hours(1));
  auto reader = stub.RunTask(&ctx, req);
  v1::TaskEvent e;
  PolicyFigures f;
  absl::Time start = absl::InfinitePast(), end = absl::InfinitePast();
  std::map<int, absl::Time> object_start;
  std::vector<double> per_object_s;
  while (reader->Read(&e)) {
    const absl::Time s = FromProto(e.start_time()), t = FromProto(e.end_time());
    if (e.stage() == "task_started") start = s;
    if (e.stage() == "task_finished") {
      end = t;
      f.state = e.decision() + ": " + e.message();
    }
    if (e.stage() == "motion_phase") f.motion_s += absl::ToDoubleSeconds(t - s);
    if (e.stage() == "capture" || e.stage() == "perceive") {
      ++f.capture_perceive_calls;
      f.capture_perceive_s += absl::ToDoubleSeconds(t - s);
      f.capture_perceive_compute_s += e.server_compute_s();
    }
    if (e.speculative()) continue;
    if (e.stage() == "object_finished") {
      per_object_s.push_back(absl::ToDoubleSeconds(t - s));
      f.placed += e.decision().rfind("placed", 0) == 0 ? 1 : 0;
    }
    if (e.stage() == "execute") {
      f.decisions.push_back(absl::StrCat(e.object_index(), ".", e.attempt(), " ", e.inputs()));
    } else if (e.stage() == "placement_check" || e.stage() == "object_finished") {
      f.decisions.push_back(absl::StrCat(e.object_index(), ".", e.attempt(), " ", e.decision()));
    }
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok() || start == absl::InfinitePast() || end == absl::InfinitePast()) {
    std::fprintf(stderr, "RunTask failed: %s\n", status.error_message().c_str());
    return f;
  }
  f.ok = true;
  f.objects = static_cast<int>(per_object_s.size());
  f.total_s = absl::ToDoubleSeconds(end - start);
  for (double x : per_object_s) f.mean_s += x / std::max(1, f.objects);
  for (double x : per_object_s) f.variance_s2 += (x - f.mean_s) * (x - f.mean_s) / std::max(1, f.objects);
  return f;
}

double Change(double async, double streaming) {
  return streaming > 0.0 ? 100.0 * (async - streaming) / streaming : 0.0;
}

}  // namespace

int main(int argc, char** argv) {
  std::string addr;
  int64_t seed = 5;
  int objects = 10;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--addr=", 7) == 0) addr = argv[i] + 7;
    else if (std::strncmp(argv[i], "--seed=", 7) == 0) seed = std::atoll(argv[i] + 7);
    else if (std::strncmp(argv[i], "--objects=", 10) == 0) objects = std::atoi(argv[i] + 10);
    else {
      std::fprintf(stderr, "usage: stack_latency --addr=HOST:PORT [--seed=N] [--objects=1..10]\n");
      return 2;
    }
  }
  if (addr.empty() || objects < 1 || objects > 10) {
    std::fprintf(stderr, "usage: stack_latency --addr=HOST:PORT [--seed=N] [--objects=1..10]\n");
    return 2;
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  auto stub = v1::CoordinatorService::NewStub(
      grpc::CreateCustomChannel(addr, grpc::InsecureChannelCredentials(), args));
  const PolicyFigures streaming = RunPolicy(*stub, v1::POLICY_STREAMING, seed, objects);
  const PolicyFigures async = RunPolicy(*stub, v1::POLICY_ASYNC, seed, objects);
  if (!streaming.ok || !async.ok) return 1;
  std::printf("sort-the-table, seed %lld, %d objects requested, real services\n",
              static_cast<long long>(seed), objects);
  std::printf("%-20s %10s %16s %15s %11s %13s %7s\n", "policy", "total (s)", "mean/object (s)",
              "variance (s^2)", "motion (s)", "overhead (s)", "placed");
  for (const auto& [name, f] : {std::pair{"streaming", &streaming}, std::pair{"async", &async}}) {
    std::printf("%-20s %10.1f %16.1f %15.1f %11.1f %13.1f %4d/%d\n", name, f->total_s, f->mean_s,
                f->variance_s2, f->motion_s, f->total_s - f->motion_s, f->placed, f->objects);
  }
  std::printf("%-20s %9.1f%% %15.1f%% %14.1f%%\n", "async vs streaming",
              Change(async.total_s, streaming.total_s), Change(async.mean_s, streaming.mean_s),
              Change(async.variance_s2, streaming.variance_s2));
  for (const auto& [name, f] : {std::pair{"streaming", &streaming}, std::pair{"async", &async}}) {
    const int n = std::max(1, f->capture_perceive_calls);
    std::printf(
        "%-9s capture+perceive: %d calls, %.2f s (%.1f ms a call, of which the services "
        "computed %.1f ms)\n",
        name, f->capture_perceive_calls, f->capture_perceive_s, 1e3 * f->capture_perceive_s / n,
        1e3 * f->capture_perceive_compute_s / n);
  }
  std::printf("streaming: %s\nasync:     %s\n", streaming.state.c_str(), async.state.c_str());
  std::printf("same decisions under both policies: %s\n",
              streaming.decisions == async.decisions ? "yes" : "no");
  return 0;
}
