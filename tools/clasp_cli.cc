// clasp: the command-line client of the coordinator.
//
//   clasp run "put the banana in the toys zone" --seed 3     submit and watch
//   clasp submit "sort the table" --seed 7 --objects 5       print the task id
//   clasp watch ID | get ID | list [--state=RUNNING] | cancel ID
//   clasp sim-state [SESSION] --addr=SIMULATOR     ground truth of a simulated robot's world
//
// --json prints one JSON object per line (events, tasks) for scripts. `run` exits 0 only if
// the task succeeded. `run ... --artifacts DIR` and `get ID --artifacts DIR` write the task's
// annotated before/after images and its episode summary into DIR/ID/.
//
// With TLS on the coordinator (docs/SECURITY.md): --tls_ca_file=ca.crt (plus --tls_cert_file
// and --tls_key_file under mutual TLS) and --token_file=FILE when it checks bearer tokens.

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/time/time.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "google/protobuf/util/json_util.h"
#include "google/protobuf/util/time_util.h"
#include "grpcpp/grpcpp.h"
#include "services/common/auth/bearer_tokens.h"
#include "services/common/grpc/tls.h"

ABSL_FLAG(std::string, addr, "127.0.0.1:50050", "Coordinator address (clasp-stack: port 50060)");
ABSL_FLAG(std::string, token_file, "",
          "File whose first token is sent as 'authorization: Bearer <token>' (the coordinator's "
          "--auth_tokens_file; docs/SECURITY.md); needs TLS (--tls_ca_file)");
ABSL_FLAG(bool, json, false, "Print JSON lines instead of a progress display");
ABSL_FLAG(int64_t, seed, -1, "Simulated robots: reset the world to a random scene of this seed");
ABSL_FLAG(int, objects, 0, "With --seed: number of objects (0 = random 1..10)");
ABSL_FLAG(std::string, labels, "",
          "With --seed: comma-separated classes, one object each (--objects is then ignored)");
ABSL_FLAG(std::string, robot, "", "Robot name (default sim-0)");
ABSL_FLAG(std::string, policy, "async", "async or streaming");
ABSL_FLAG(int, max_attempts, 3, "Attempts per object (Algorithm 1's M), 1..10");
ABSL_FLAG(std::string, key, "", "Idempotency key: resubmitting with it returns the same task");
ABSL_FLAG(std::string, client_id, "clasp-cli", "Client id (per-client queue limits)");
ABSL_FLAG(absl::Duration, deadline, absl::ZeroDuration(), "Task deadline (0 = server default)");
ABSL_FLAG(std::string, state, "", "list: only tasks in this state (QUEUED, RUNNING, ...)");
ABSL_FLAG(std::string, artifacts, "",
          "run, get: write the task's annotated images and episode summary into DIR/TASK_ID/");

namespace {

using clasp::v1::CoordinatorService;

std::string Json(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  if (!google::protobuf::util::MessageToJsonString(m, &out, options).ok()) return "{}";
  return out;
}

int Fail(const grpc::Status& s) {
  std::fprintf(stderr, "error: %s (%s)\n", s.error_message().c_str(),
               s.error_code() == grpc::StatusCode::UNAVAILABLE ? "is the coordinator running?"
                                                               : "rejected");
  return 2;
}

void PrintTask(const clasp::v1::Task& t) {
  if (absl::GetFlag(FLAGS_json)) {
    std::printf("%s\n", Json(t).c_str());
    return;
  }
  std::printf("%s  %-9s  attempts %d  placed %d/%d  %s%s%s\n", t.task_id().c_str(),
              clasp::v1::TaskState_Name(t.state()).substr(11).c_str(), t.attempts(),
              t.objects_placed(), t.objects_total(), t.instruction().c_str(),
              t.reason().empty() ? "" : "  — ", t.reason().c_str());
}

void PrintEvent(const clasp::v1::TaskEvent& e) {
  if (absl::GetFlag(FLAGS_json)) {
    std::printf("%s\n", Json(e).c_str());
    std::fflush(stdout);
    return;
  }
  using google::protobuf::util::TimeUtil;
  const double seconds =
      static_cast<double>(TimeUtil::DurationToMilliseconds(e.end_time() - e.start_time())) / 1e3;
  std::string line = absl::StrCat("[", e.sequence(), "] ");
  if (e.object_index() > 0) absl::StrAppend(&line, "object ", e.object_index(), " ");
  if (e.attempt() > 0) absl::StrAppend(&line, "attempt ", e.attempt(), " ");
  absl::StrAppend(&line, e.stage());
  if (seconds > 0) absl::StrAppend(&line, " (", absl::StrFormat("%.2f", seconds), " s)");
  if (!e.decision().empty()) absl::StrAppend(&line, ": ", e.decision());
  if (e.verdict() != clasp::v1::VERDICT_UNSPECIFIED) {
    absl::StrAppend(&line, " [", clasp::v1::Verdict_Name(e.verdict()).substr(8), "]");
  }
  if (!e.rationale().empty()) absl::StrAppend(&line, " — ", e.rationale());
  if (e.status_code() != 0) absl::StrAppend(&line, " !! ", e.message());
  if (e.speculative()) absl::StrAppend(&line, " (speculative)");
  std::printf("%s\n", line.c_str());
  std::fflush(stdout);
}

clasp::v1::SubmitTaskRequest BuildSubmit(const std::string& instruction) {
  clasp::v1::SubmitTaskRequest req;
  req.set_instruction(instruction);
  req.set_max_attempts(absl::GetFlag(FLAGS_max_attempts));
  req.set_policy(absl::GetFlag(FLAGS_policy) == "streaming" ? clasp::v1::POLICY_STREAMING
                                                            : clasp::v1::POLICY_ASYNC);
  req.mutable_robot()->set_name(absl::GetFlag(FLAGS_robot));
  if (absl::GetFlag(FLAGS_seed) >= 0) {
    auto* r = req.mutable_robot()->mutable_sim_random();
    r->set_seed(absl::GetFlag(FLAGS_seed));
    r->set_num_objects(absl::GetFlag(FLAGS_objects));
    for (absl::string_view l : absl::StrSplit(absl::GetFlag(FLAGS_labels), ',', absl::SkipEmpty())) {
      r->add_labels(std::string(l));
    }
  }
  req.set_idempotency_key(absl::GetFlag(FLAGS_key));
  req.set_client_id(absl::GetFlag(FLAGS_client_id));
  const absl::Duration d = absl::GetFlag(FLAGS_deadline);
  if (d > absl::ZeroDuration()) {
    *req.mutable_deadline() =
        google::protobuf::util::TimeUtil::MillisecondsToDuration(absl::ToInt64Milliseconds(d));
  }
  return req;
}

// Streams events until the task ends; returns the exit code from the final task state.
int Follow(CoordinatorService::Stub& stub, grpc::ClientReader<clasp::v1::TaskEvent>* reader,
           std::string* task_id) {
  clasp::v1::TaskEvent e;
  while (reader->Read(&e)) {
    *task_id = e.task_id();
    PrintEvent(e);
  }
  const grpc::Status s = reader->Finish();
  if (!s.ok()) return Fail(s);
  grpc::ClientContext ctx;
  clasp::v1::GetTaskRequest req;
  req.set_task_id(*task_id);
  clasp::v1::Task t;
  if (grpc::Status g = stub.GetTask(&ctx, req, &t); !g.ok()) return Fail(g);
  PrintTask(t);
  return t.state() == clasp::v1::TASK_STATE_SUCCEEDED ? 0 : 1;
}

// Fetches the task's artifacts and writes them into dir/task_id/. Returns 0, or 2 on error.
int SaveArtifacts(CoordinatorService::Stub& stub, const std::string& task_id,
                  const std::string& dir) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  clasp::v1::GetTaskArtifactsRequest req;
  req.set_task_id(task_id);
  clasp::v1::TaskArtifacts resp;
  if (grpc::Status s = stub.GetTaskArtifacts(&ctx, req, &resp); !s.ok()) return Fail(s);
  namespace fs = std::filesystem;
  // Names come from the server: keep every file inside dir/task_id/.
  const auto unsafe = [](const std::string& name) {
    return name.empty() || name.find('/') != std::string::npos || name[0] == '.';
  };
  if (unsafe(task_id)) {
    std::fprintf(stderr, "error: --artifacts: refusing task id '%s'\n", task_id.c_str());
    return 2;
  }
  const fs::path out_dir = fs::path(dir) / task_id;
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) {
    std::fprintf(stderr, "error: --artifacts: cannot create %s: %s\n", out_dir.c_str(),
                 ec.message().c_str());
    return 2;
  }
  int images = 0;
  int64_t bytes = 0;
  for (const clasp::v1::Artifact& a : resp.artifacts()) {
    if (unsafe(a.name())) {
      std::fprintf(stderr, "error: --artifacts: refusing artifact name '%s'\n", a.name().c_str());
      return 2;
    }
    std::ofstream f(out_dir / a.name(), std::ios::binary | std::ios::trunc);
    f.write(a.content().data(), static_cast<std::streamsize>(a.content().size()));
    if (!f) {
      std::fprintf(stderr, "error: --artifacts: cannot write %s\n",
                   (out_dir / a.name()).c_str());
      return 2;
    }
    images += a.media_type() == "image/png";
    bytes += static_cast<int64_t>(a.content().size());
  }
  if (absl::GetFlag(FLAGS_json)) {
    std::printf("{\"artifacts_dir\":\"%s\",\"files\":%d,\"images\":%d,\"bytes\":%ld}\n",
                out_dir.c_str(), resp.artifacts_size(), images, static_cast<long>(bytes));
  } else {
    std::printf("artifacts: %d file(s), %d annotated image(s) from %d attempt(s), %.1f KiB in %s "
                "(summary.md)\n",
                resp.artifacts_size(), images, resp.attempts_kept(), bytes / 1024.0,
                out_dir.c_str());
  }
  return 0;
}

// `list`: the tasks (in --state, if set), one per line.
int List(CoordinatorService::Stub& stub) {
  grpc::ClientContext ctx;
  clasp::v1::ListTasksRequest req;
  if (const std::string st = absl::GetFlag(FLAGS_state); !st.empty()) {
    clasp::v1::TaskState state;
    if (!clasp::v1::TaskState_Parse("TASK_STATE_" + st, &state)) {
      std::fprintf(stderr, "error: --state: unknown state '%s'\n", st.c_str());
      return 2;
    }
    req.set_state(state);
  }
  clasp::v1::ListTasksResponse resp;
  if (grpc::Status s = stub.ListTasks(&ctx, req, &resp); !s.ok()) return Fail(s);
  for (const auto& t : resp.tasks()) PrintTask(t);
  return 0;
}

// `sim-state`: the ground truth of a simulator session (the address is the simulator's or
// the stack's), one object per line with its placement score.
int SimState(const std::shared_ptr<grpc::Channel>& channel, const std::string& session) {
  auto sim = clasp::v1::SimulatorService::NewStub(channel);
  grpc::ClientContext ctx;
  clasp::v1::GetGroundTruthRequest req;
  req.set_session_id(session);
  clasp::v1::GetGroundTruthResponse gt;
  if (grpc::Status s = sim->GetGroundTruth(&ctx, req, &gt); !s.ok()) return Fail(s);
  if (absl::GetFlag(FLAGS_json)) {
    std::printf("%s\n", Json(gt).c_str());
    return 0;
  }
  for (const auto& o : gt.objects()) {
    grpc::ClientContext sctx;
    clasp::v1::ScorePlacementRequest sreq;
    sreq.set_session_id(req.session_id());
    sreq.set_object_id(o.id());
    clasp::v1::ScorePlacementResponse score;
    const bool scored = sim->ScorePlacement(&sctx, sreq, &score).ok();
    std::printf("%2d %-13s at (%.3f, %.3f, %.3f)%s%s%s  %s zone IoU %.2f%s\n", o.id(),
                o.label().c_str(), o.x_base_object().position_m().x(),
                o.x_base_object().position_m().y(), o.x_base_object().position_m().z(),
                o.held() ? " held" : "", o.dropped() ? " dropped" : "",
                o.off_table() ? " off-table" : "", score.zone().c_str(), scored ? score.iou() : 0.0,
                score.in_correct_zone() ? " (placed)" : "");
  }
  return 0;
}

// A channel to --addr secured by the --tls_* flags, carrying --token_file's token when
// `with_token`. Prints the error (naming the flag) and returns null when they are unusable.
std::shared_ptr<grpc::Channel> ChannelFromFlags(bool with_token) {
  absl::StatusOr<clasp::TlsConfig> tls =
      clasp::LoadTls(clasp::TlsFilesFromFlags(), clasp::TlsRole::kClient);
  if (!tls.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(tls.status().message()).c_str());
    return nullptr;
  }
  clasp::ChannelSecurity security{*std::move(tls), ""};
  if (const std::string path = absl::GetFlag(FLAGS_token_file); with_token && !path.empty()) {
    absl::StatusOr<std::vector<std::string>> tokens = clasp::auth::ReadTokenFile(path);
    if (!tokens.ok()) {
      std::fprintf(stderr, "error: --token_file: %s\n",
                   std::string(tokens.status().message()).c_str());
      return nullptr;
    }
    security.bearer_token = tokens->front();
  }
  // Artifacts of a long sort-the-table task exceed gRPC's default 4 MiB message limit.
  grpc::ChannelArguments channel_args;
  channel_args.SetMaxReceiveMessageSize(64 << 20);
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      clasp::MakeSecuredChannel(absl::GetFlag(FLAGS_addr), security, channel_args);
  if (!channel.ok()) {
    std::fprintf(stderr, "error: --token_file: %s\n",
                 std::string(channel.status().message()).c_str());
    return nullptr;
  }
  return *std::move(channel);
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "clasp run|submit INSTRUCTION [--seed N] [--artifacts DIR] | watch ID | "
      "get ID [--artifacts DIR] | list | cancel ID");
  std::vector<char*> args = absl::ParseCommandLine(argc, argv);
  if (args.size() < 2) {
    std::fprintf(stderr, "usage: clasp run|submit|watch|get|list|cancel ... (--help)\n");
    return 2;
  }
  const std::string command = args[1];
  const std::string arg = args.size() > 2 ? args[2] : "";
  // The simulator (sim-state) takes no token; the coordinator may want one.
  const std::shared_ptr<grpc::Channel> channel = ChannelFromFlags(command != "sim-state");
  if (channel == nullptr) return 2;
  auto stub = CoordinatorService::NewStub(channel);
  const std::string artifacts_dir = absl::GetFlag(FLAGS_artifacts);

  if (command == "run" || command == "submit") {
    if (arg.empty()) {
      std::fprintf(stderr, "usage: clasp %s \"INSTRUCTION\"\n", command.c_str());
      return 2;
    }
    const clasp::v1::SubmitTaskRequest req = BuildSubmit(arg);
    grpc::ClientContext ctx;
    if (command == "submit") {
      clasp::v1::SubmitTaskResponse resp;
      if (grpc::Status s = stub->SubmitTask(&ctx, req, &resp); !s.ok()) return Fail(s);
      std::printf("%s\n", absl::GetFlag(FLAGS_json) ? Json(resp).c_str() : resp.task_id().c_str());
      return 0;
    }
    std::string task_id;
    auto reader = stub->RunTask(&ctx, req);
    const int code = Follow(*stub, reader.get(), &task_id);
    if (!artifacts_dir.empty() && !task_id.empty()) {
      if (const int saved = SaveArtifacts(*stub, task_id, artifacts_dir); saved != 0) return saved;
    }
    return code;
  }
  if (command == "watch") {
    grpc::ClientContext ctx;
    clasp::v1::WatchTaskRequest req;
    req.set_task_id(arg);
    std::string task_id = arg;
    auto reader = stub->WatchTask(&ctx, req);
    return Follow(*stub, reader.get(), &task_id);
  }
  if (command == "get" || command == "cancel") {
    grpc::ClientContext ctx;
    clasp::v1::Task t;
    grpc::Status s;
    if (command == "get") {
      clasp::v1::GetTaskRequest req;
      req.set_task_id(arg);
      s = stub->GetTask(&ctx, req, &t);
    } else {
      clasp::v1::CancelTaskRequest req;
      req.set_task_id(arg);
      s = stub->CancelTask(&ctx, req, &t);
    }
    if (!s.ok()) return Fail(s);
    PrintTask(t);
    if (command == "get" && !artifacts_dir.empty()) {
      return SaveArtifacts(*stub, t.task_id(), artifacts_dir);
    }
    return 0;
  }
  if (command == "list") return List(*stub);
  if (command == "sim-state") return SimState(channel, arg.empty() ? "session-1" : arg);
  std::fprintf(stderr, "error: unknown command '%s' (run, submit, watch, get, list, cancel)\n",
               command.c_str());
  return 2;
}
