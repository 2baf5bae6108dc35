// Where a stage RPC's time goes: transport or work. Starts the simulator, controller (simulated
// arm), perception, reasoner and judger services and a bare echo service in this process on
// one TCP port, then, with one client over loopback, calls Render, Perceive, Reason, Judge and
// the controller's GetJointState and MoveTo, and the echo with each stage's request and
// response sizes. Prints per RPC the client's p50/p99, the server's own compute time
// (server_compute_s, p50), the echo's p50 for the same bytes and the ratio
//   p50 / (compute p50 + echo p50)
// (1.0 = the RPC costs its work plus a bare transfer of its bytes). Then StreamPerceive's
// frames per second with the client pipelining frames, the process's RSS and the load.
//
//   grpc_bench [--px=512] [--calls=100] [--stream_frames=300] [--malloc=clasp|arena2|glibc]
//              [--rgb_encoding=raw|png] [--depth_encoding=raw|uint16|png]

#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "echo.grpc.pb.h"
#include "services/common/data_files.h"
#include "services/common/grpc/allocator.h"
#include "services/common/grpc/server.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/judger/grpc/judger_service.h"
#include "services/perception/grpc/perception_service.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "services/simulator/grpc/simulator_service.h"

ABSL_FLAG(int, px, 512, "Square frame size, pixels");
ABSL_FLAG(int, calls, 100, "Measured calls per RPC (after 5 warm-up calls)");
ABSL_FLAG(int, stream_frames, 300, "Frames sent through StreamPerceive");
ABSL_FLAG(std::string, malloc, "clasp",
          "clasp: ConfigureAllocator's settings (what every service starts with); arena2: only "
          "M_ARENA_MAX=2 (the settings before); glibc: glibc's defaults");
ABSL_FLAG(std::string, rgb_encoding, "raw", "Render's colour encoding: raw, png or jpeg");
ABSL_FLAG(std::string, depth_encoding, "raw", "Render's depth encoding: raw, uint16 or png");
ABSL_FLAG(bool, render_only, false, "Only Render and its echo (for profiling)");

namespace {

using namespace clasp;  // NOLINT

constexpr int kWarmUpCalls = 5;

class EchoService final : public bench::EchoBench::Service {
  grpc::Status Echo(grpc::ServerContext* /*context*/, const bench::EchoRequest* request,
                    bench::EchoResponse* response) override {
    response->mutable_payload()->assign(static_cast<size_t>(request->response_bytes()), 'x');
    return grpc::Status::OK;
  }
};

// One RPC's measurements: client-side latency and the server's own compute time per call.
struct Sample {
  std::vector<double> latency_s;
  std::vector<double> compute_s;
  size_t request_bytes = 0;
  size_t response_bytes = 0;
};

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5));
  return v[i];
}

// Calls `call` (returns the server's compute seconds) warm-up + `calls` times, timing each.
template <typename Call>
absl::StatusOr<Sample> Measure(int calls, Call&& call) {
  Sample s;
  for (int i = 0; i < kWarmUpCalls + calls; ++i) {
    const absl::Time start = absl::Now();
    ASSIGN_OR_RETURN(const double compute_s, call());
    const double latency_s = absl::ToDoubleSeconds(absl::Now() - start);
    if (i < kWarmUpCalls) continue;
    s.latency_s.push_back(latency_s);
    s.compute_s.push_back(compute_s);
  }
  return s;
}

absl::Status Check(const grpc::Status& s, const char* what) {
  if (s.ok()) return absl::OkStatus();
  return absl::Status(FromGrpcStatus(s).code(), absl::StrCat(what, ": ", s.error_message()));
}

template <typename Rpc>
absl::StatusOr<Sample> MeasureUnary(int calls, const char* what, Rpc&& rpc) {
  return Measure(calls, [&]() -> absl::StatusOr<double> {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    double compute_s = 0.0;
    RETURN_IF_ERROR(Check(rpc(ctx, compute_s), what));
    return compute_s;
  });
}

// The bare echo of a stage's request and response sizes.
absl::StatusOr<Sample> MeasureEcho(bench::EchoBench::Stub& echo, size_t request_bytes,
                                   size_t response_bytes, int calls) {
  bench::EchoRequest req;
  req.set_payload(std::string(request_bytes, 'r'));
  req.set_response_bytes(static_cast<int64_t>(response_bytes));
  return MeasureUnary(calls, "echo", [&](grpc::ClientContext& ctx, double& compute_s) {
    bench::EchoResponse resp;
    compute_s = 0.0;
    return echo.Echo(&ctx, req, &resp);
  });
}

void PrintRow(const char* name, const Sample& stage, const Sample& echo) {
  const double p50 = Percentile(stage.latency_s, 0.5);
  const double compute = Percentile(stage.compute_s, 0.5);
  const double echo_p50 = Percentile(echo.latency_s, 0.5);
  std::printf("%-24s %9.1f %9.1f %8.2f %8.2f %11.2f %9.2f %7.2fx\n", name,
              stage.request_bytes / 1024.0, stage.response_bytes / 1024.0, 1e3 * p50,
              1e3 * Percentile(stage.latency_s, 0.99), 1e3 * compute, 1e3 * echo_p50,
              p50 / std::max(1e-9, compute + echo_p50));
}

v1::ImageEncoding EncodingFlag(const std::string& value) {
  if (value == "png") return v1::IMAGE_ENCODING_PNG;
  if (value == "jpeg") return v1::IMAGE_ENCODING_JPEG;
  if (value == "uint16") return v1::IMAGE_ENCODING_UINT16;
  return v1::IMAGE_ENCODING_UNSPECIFIED;
}

// The services under test, in this process, on one loopback port.
struct Stack {
  std::shared_ptr<grpc::Channel> self;
  std::unique_ptr<controller::ControllerServiceImpl> controller;
  sim::SimulatorServiceImpl simulator;
  std::unique_ptr<perception::PerceptionServiceImpl> perception;
  std::unique_ptr<reasoner::ReasonerServiceImpl> reasoner =
      reasoner::ReasonerServiceImpl::AnalyticOnly();
  judger::JudgerServiceImpl judger;
  EchoService echo;
  std::unique_ptr<GrpcServer> server;
};

absl::Status StartStack(Stack& stack) {
  ASSIGN_OR_RETURN(const std::string model, FindDataFile(CLASP_PERCEPTION_MODEL_NAME));
  ASSIGN_OR_RETURN(perception::Perceiver perceiver, perception::Perceiver::FromModelFile(model));
  stack.perception = std::make_unique<perception::PerceptionServiceImpl>(
      std::move(perceiver), perception::PerceptionBackend::kGeometric);
  stack.controller = std::make_unique<controller::ControllerServiceImpl>(
      [&stack](const std::string& session) -> absl::StatusOr<std::unique_ptr<controller::Arm>> {
        auto arm = std::make_unique<controller::SimArm>(stack.self, session);
        RETURN_IF_ERROR(arm->Connect());
        return arm;
      },
      controller::SimControllerOptions());
  ServerOptions options;  // plaintext on a free loopback port
  options.host = "127.0.0.1";
  options.port = 0;
  stack.server = std::make_unique<GrpcServer>(options);
  stack.server->AddService(&stack.simulator, "clasp.v1.SimulatorService");
  stack.server->AddService(stack.controller.get(), "clasp.v1.ControllerService");
  stack.server->AddService(stack.perception.get(), "clasp.v1.PerceptionService");
  stack.server->AddService(stack.reasoner.get(), "clasp.v1.ReasonerService");
  stack.server->AddService(&stack.judger, "clasp.v1.JudgerService");
  stack.server->AddService(&stack.echo, "clasp.bench.EchoBench");
  RETURN_IF_ERROR(stack.server->Start());
  stack.self = stack.server->InProcessChannel();
  return absl::OkStatus();
}

// The client's stubs (over TCP) and what one stage hands the next.
struct Client {
  std::unique_ptr<v1::SimulatorService::Stub> simulator;
  std::unique_ptr<v1::ControllerService::Stub> controller;
  std::unique_ptr<v1::PerceptionService::Stub> perception;
  std::unique_ptr<v1::ReasonerService::Stub> reasoner;
  std::unique_ptr<v1::JudgerService::Stub> judger;
  std::unique_ptr<bench::EchoBench::Stub> echo;
  std::string session;
  v1::ResetResponse reset;
  v1::Frame frame;
  v1::Scene scene;  // the perceived objects with the frame attached, as the coordinator sends
  v1::GraspDecision decision;
};

Client Connect(const std::string& address) {
  const std::shared_ptr<grpc::Channel> tcp = MakeChannel(address);
  Client c;
  c.simulator = v1::SimulatorService::NewStub(tcp);
  c.controller = v1::ControllerService::NewStub(tcp);
  c.perception = v1::PerceptionService::NewStub(tcp);
  c.reasoner = v1::ReasonerService::NewStub(tcp);
  c.judger = v1::JudgerService::NewStub(tcp);
  c.echo = bench::EchoBench::NewStub(tcp);
  return c;
}

absl::Status ResetScene(Client& c, int px) {
  v1::ResetRequest req;
  req.mutable_random()->set_seed(3);
  req.mutable_random()->set_num_objects(5);
  req.set_episode_type(v1::EPISODE_TYPE_TASK);
  req.mutable_camera()->set_width_px(px);
  req.mutable_camera()->set_height_px(px);
  grpc::ClientContext ctx;
  RETURN_IF_ERROR(Check(c.simulator->Reset(&ctx, req, &c.reset), "Reset"));
  c.session = c.reset.session_id();
  return absl::OkStatus();
}

absl::StatusOr<Sample> BenchRender(Client& c, int px, int calls) {
  v1::RenderRequest req;
  req.set_session_id(c.session);
  req.set_width_px(px);
  req.set_height_px(px);
  req.set_rgb_encoding(EncodingFlag(absl::GetFlag(FLAGS_rgb_encoding)));
  req.set_depth_encoding(EncodingFlag(absl::GetFlag(FLAGS_depth_encoding)));
  v1::RenderResponse last;
  ASSIGN_OR_RETURN(Sample s,
                   MeasureUnary(calls, "Render", [&](grpc::ClientContext& ctx, double& compute_s) {
                     v1::RenderResponse resp;
                     const grpc::Status status = c.simulator->Render(&ctx, req, &resp);
                     compute_s = resp.server_compute_s();
                     last = std::move(resp);
                     return status;
                   }));
  s.request_bytes = req.ByteSizeLong();
  s.response_bytes = last.ByteSizeLong();
  // Later stages get the raw frame, as the coordinator's capture does.
  v1::RenderRequest raw = req;
  raw.clear_rgb_encoding();
  raw.clear_depth_encoding();
  v1::RenderResponse frame;
  grpc::ClientContext ctx;
  RETURN_IF_ERROR(Check(c.simulator->Render(&ctx, raw, &frame), "Render"));
  c.frame = frame.frame();
  return s;
}

v1::PerceiveRequest PerceiveRequestOf(const Client& c) {
  v1::PerceiveRequest req;
  *req.mutable_frame() = c.frame;
  for (const v1::Zone& z : c.reset.zones()) *req.add_zones() = z;
  return req;
}

absl::StatusOr<Sample> BenchPerceive(Client& c, int calls) {
  const v1::PerceiveRequest req = PerceiveRequestOf(c);
  v1::PerceiveResponse last;
  ASSIGN_OR_RETURN(
      Sample s, MeasureUnary(calls, "Perceive", [&](grpc::ClientContext& ctx, double& compute_s) {
        v1::PerceiveResponse resp;
        const grpc::Status status = c.perception->Perceive(&ctx, req, &resp);
        compute_s = resp.server_compute_s();
        last = std::move(resp);
        return status;
      }));
  s.request_bytes = req.ByteSizeLong();
  s.response_bytes = last.ByteSizeLong();
  c.scene = last.scene();
  *c.scene.mutable_frame() = c.frame;  // the coordinator attaches the frame it holds
  return s;
}

absl::StatusOr<Sample> BenchReason(Client& c, int calls) {
  v1::ReasonRequest req;
  *req.mutable_scene() = c.scene;
  req.set_target_id(c.scene.objects(0).id());
  v1::ReasonResponse last;
  ASSIGN_OR_RETURN(Sample s,
                   MeasureUnary(calls, "Reason", [&](grpc::ClientContext& ctx, double& compute_s) {
                     v1::ReasonResponse resp;
                     const grpc::Status status = c.reasoner->Reason(&ctx, req, &resp);
                     compute_s = resp.server_compute_s();
                     last = std::move(resp);
                     return status;
                   }));
  s.request_bytes = req.ByteSizeLong();
  s.response_bytes = last.ByteSizeLong();
  c.decision = last.decision();
  return s;
}

absl::StatusOr<Sample> BenchJudge(Client& c, int calls) {
  v1::JudgeRequest req;
  *req.mutable_before() = c.scene;
  *req.mutable_after() = c.scene;
  *req.mutable_decision() = c.decision;
  v1::JudgeResponse last;
  ASSIGN_OR_RETURN(Sample s,
                   MeasureUnary(calls, "Judge", [&](grpc::ClientContext& ctx, double& compute_s) {
                     v1::JudgeResponse resp;
                     const grpc::Status status = c.judger->Judge(&ctx, req, &resp);
                     compute_s = resp.server_compute_s();
                     last = std::move(resp);
                     return status;
                   }));
  s.request_bytes = req.ByteSizeLong();
  s.response_bytes = last.ByteSizeLong();
  return s;
}

// GetJointState, then MoveTo the joints it reported (a motion of zero length).
absl::StatusOr<std::pair<Sample, Sample>> BenchController(Client& c, int calls) {
  v1::GetJointStateRequest state_req;
  state_req.set_sim_session_id(c.session);
  v1::GetJointStateResponse state;
  ASSIGN_OR_RETURN(
      Sample get,
      MeasureUnary(calls, "GetJointState", [&](grpc::ClientContext& ctx, double& compute_s) {
        const grpc::Status status = c.controller->GetJointState(&ctx, state_req, &state);
        compute_s = state.server_compute_s();
        return status;
      }));
  get.request_bytes = state_req.ByteSizeLong();
  get.response_bytes = state.ByteSizeLong();
  v1::MoveToRequest move_req;
  move_req.set_sim_session_id(c.session);
  *move_req.mutable_joints()->mutable_position_rad() = state.joint_state().position_rad();
  v1::MoveToResponse moved;
  ASSIGN_OR_RETURN(Sample move,
                   MeasureUnary(calls, "MoveTo", [&](grpc::ClientContext& ctx, double& compute_s) {
                     const grpc::Status status = c.controller->MoveTo(&ctx, move_req, &moved);
                     compute_s = moved.server_compute_s();
                     return status;
                   }));
  move.request_bytes = move_req.ByteSizeLong();
  move.response_bytes = moved.ByteSizeLong();
  return std::pair{std::move(get), std::move(move)};
}

// StreamPerceive with the client writing frames as fast as the stream takes them while it
// reads the answers: frames per second end to end, and the server's compute p50.
absl::StatusOr<std::pair<double, double>> BenchStream(Client& c, int frames) {
  const v1::PerceiveRequest req = PerceiveRequestOf(c);
  grpc::ClientContext ctx;
  auto stream = c.perception->StreamPerceive(&ctx);
  const absl::Time start = absl::Now();
  std::thread writer([&] {
    for (int i = 0; i < frames; ++i) {
      if (!stream->Write(req)) break;
    }
    stream->WritesDone();
  });
  std::vector<double> compute_s;
  v1::PerceiveResponse resp;
  while (stream->Read(&resp)) compute_s.push_back(resp.server_compute_s());
  const double elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);
  writer.join();
  RETURN_IF_ERROR(Check(stream->Finish(), "StreamPerceive"));
  if (static_cast<int>(compute_s.size()) != frames) {
    return absl::InternalError(
        absl::StrCat("StreamPerceive answered ", compute_s.size(), " of ", frames, " frames"));
  }
  return std::pair{frames / elapsed_s, Percentile(compute_s, 0.5)};
}

std::string ProcStatusLine(const std::string& key) {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind(key, 0) == 0) return line;
  }
  return key + " ?";
}

std::string LoadAverage() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return absl::StrCat(a, " ", b, " ", c);
}

void ApplyMallocFlag(const std::string& mode) {
  if (mode == "clasp") {
    ConfigureAllocator();
  } else if (mode == "arena2") {
    mallopt(M_ARENA_MAX, 2);
  }
}

absl::Status RunStages(Client& c, int px, int calls) {
  std::printf("%-24s %9s %9s %8s %8s %11s %9s %8s\n", "rpc", "req KiB", "resp KiB", "p50 ms",
              "p99 ms", "compute ms", "echo ms", "ratio");
  ASSIGN_OR_RETURN(const Sample render, BenchRender(c, px, calls));
  if (absl::GetFlag(FLAGS_render_only)) {
    ASSIGN_OR_RETURN(const Sample echo,
                     MeasureEcho(*c.echo, render.request_bytes, render.response_bytes, calls));
    PrintRow("Render", render, echo);
    return absl::OkStatus();
  }
  ASSIGN_OR_RETURN(const Sample perceive, BenchPerceive(c, calls));
  if (c.scene.objects_size() == 0) return absl::InternalError("perception saw no objects");
  ASSIGN_OR_RETURN(const Sample reason, BenchReason(c, calls));
  ASSIGN_OR_RETURN(const Sample judge, BenchJudge(c, calls));
  ASSIGN_OR_RETURN(const auto controller, BenchController(c, calls));
  const std::vector<std::pair<const char*, const Sample*>> rows = {
      {"Render", &render},
      {"Perceive", &perceive},
      {"Reason", &reason},
      {"Judge", &judge},
      {"GetJointState", &controller.first},
      {"MoveTo (no motion)", &controller.second}};
  for (const auto& [name, sample] : rows) {
    ASSIGN_OR_RETURN(const Sample echo,
                     MeasureEcho(*c.echo, sample->request_bytes, sample->response_bytes, calls));
    PrintRow(name, *sample, echo);
  }
  return absl::OkStatus();
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "grpc_bench: each stage RPC against a bare echo of the same bytes (docs/PERFORMANCE.md)");
  absl::ParseCommandLine(argc, argv);
  const std::string malloc_mode = absl::GetFlag(FLAGS_malloc);
  if (malloc_mode != "clasp" && malloc_mode != "arena2" && malloc_mode != "glibc") {
    std::fprintf(stderr, "error: --malloc must be clasp, arena2 or glibc\n");
    return 2;
  }
  ApplyMallocFlag(malloc_mode);
  const int px = absl::GetFlag(FLAGS_px);
  const int calls = absl::GetFlag(FLAGS_calls);
  Stack stack;
  if (absl::Status s = StartStack(stack); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", s.ToString().c_str());
    return 1;
  }
  Client client = Connect(stack.server->address());
  std::printf("grpc_bench: %dx%d, %d calls per rpc, malloc %s, render rgb %s depth %s, load %s\n",
              px, px, calls, malloc_mode.c_str(), absl::GetFlag(FLAGS_rgb_encoding).c_str(),
              absl::GetFlag(FLAGS_depth_encoding).c_str(), LoadAverage().c_str());
  absl::Status s = ResetScene(client, px);
  if (s.ok()) s = RunStages(client, px, calls);
  if (!s.ok()) {
    std::fprintf(stderr, "error: %s\n", s.ToString().c_str());
    return 1;
  }
  const absl::StatusOr<std::pair<double, double>> stream =
      BenchStream(client, absl::GetFlag(FLAGS_stream_frames));
  if (!stream.ok()) {
    std::fprintf(stderr, "error: %s\n", stream.status().ToString().c_str());
    return 1;
  }
  std::printf("StreamPerceive %dx%d: %.1f frames/s over %d frames (server compute p50 %.2f ms)\n",
              px, px, stream->first, absl::GetFlag(FLAGS_stream_frames), 1e3 * stream->second);
  std::printf("%s, %s, load %s\n", ProcStatusLine("VmRSS").c_str(), ProcStatusLine("VmHWM").c_str(),
              LoadAverage().c_str());
  return 0;
}
