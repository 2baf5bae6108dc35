// Issue 16 (metrics): the six service binaries as processes, each with --metrics_port. The
// test makes a known set of RPCs, scrapes /metrics of every service over HTTP, checks each
// scrape is valid Prometheus text exposition, and that the per-RPC counters moved by exactly
// the RPCs made (per method and status code, and per message on a stream).

#include <array>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/judger.grpc.pb.h"
#include "clasp/v1/perception.grpc.pb.h"
#include "clasp/v1/reasoner.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/coordinator_client.h"
#include "tests/integration/prometheus_text.h"
#include "tests/integration/stack_processes.h"
#include "tests/integration/subprocess.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::EventLog;
using ::clasp::testing::Exposition;
using ::clasp::testing::PickFreePort;
using ::clasp::testing::RunToEnd;
using ::clasp::testing::Service;
using ::clasp::testing::StackProcesses;
using ::clasp::testing::TestChannel;

constexpr int kServices = 6;

// The RPCs the test made: service -> method path -> status code name -> calls.
using CallLog = std::map<int, std::map<std::string, std::map<std::string, int>>>;

const char* CodeName(grpc::StatusCode code) {
  static const char* const kNames[] = {"OK",
                                       "CANCELLED",
                                       "UNKNOWN",
                                       "INVALID_ARGUMENT",
                                       "DEADLINE_EXCEEDED",
                                       "NOT_FOUND",
                                       "ALREADY_EXISTS",
                                       "PERMISSION_DENIED",
                                       "RESOURCE_EXHAUSTED",
                                       "FAILED_PRECONDITION",
                                       "ABORTED",
                                       "OUT_OF_RANGE",
                                       "UNIMPLEMENTED",
                                       "INTERNAL",
                                       "UNAVAILABLE",
                                       "DATA_LOSS",
                                       "UNAUTHENTICATED"};
  const int i = static_cast<int>(code);
  return i >= 0 && i < 17 ? kNames[i] : "?";
}

class Calls {
 public:
  explicit Calls(const StackProcesses& stack) : stack_(stack) {}

  std::shared_ptr<grpc::Channel> Channel(Service s) { return TestChannel(stack_.port(s)); }

  // Records one finished call of `method` on service `s`.
  void Record(Service s, const std::string& method, const grpc::Status& status) {
    ++log_[static_cast<int>(s)][method][CodeName(status.error_code())];
  }

  const CallLog& log() const { return log_; }

 private:
  const StackProcesses& stack_;
  CallLog log_;
};

std::unique_ptr<grpc::ClientContext> Context() {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  return ctx;
}

// Malformed or unknown-id requests to the stage services and the coordinator (nothing they
// do reaches another service), and one health check each.
void CallEveryService(Calls& calls) {
  for (int i = 0; i < 3; ++i) {
    auto stub = v1::JudgerService::NewStub(calls.Channel(Service::kJudger));
    v1::JudgeResponse resp;
    calls.Record(Service::kJudger, "/clasp.v1.JudgerService/Judge",
                 stub->Judge(Context().get(), v1::JudgeRequest(), &resp));
  }
  for (int i = 0; i < 2; ++i) {
    auto stub = v1::ReasonerService::NewStub(calls.Channel(Service::kReasoner));
    v1::ReasonResponse resp;
    calls.Record(Service::kReasoner, "/clasp.v1.ReasonerService/Reason",
                 stub->Reason(Context().get(), v1::ReasonRequest(), &resp));
  }
  for (int i = 0; i < 2; ++i) {
    auto stub = v1::PerceptionService::NewStub(calls.Channel(Service::kPerception));
    v1::PerceiveResponse resp;
    calls.Record(Service::kPerception, "/clasp.v1.PerceptionService/Perceive",
                 stub->Perceive(Context().get(), v1::PerceiveRequest(), &resp));
  }
  for (int i = 0; i < 2; ++i) {
    // Validated before any arm (or simulator session) is touched.
    auto stub = v1::ControllerService::NewStub(calls.Channel(Service::kController));
    auto ctx = Context();
    auto reader = stub->ExecuteGrasp(ctx.get(), v1::ExecuteGraspRequest());
    v1::ExecuteGraspEvent event;
    while (reader->Read(&event)) {
    }
    calls.Record(Service::kController, "/clasp.v1.ControllerService/ExecuteGrasp",
                 reader->Finish());
  }
  for (int i = 0; i < 2; ++i) {
    auto stub = v1::CoordinatorService::NewStub(calls.Channel(Service::kCoordinator));
    v1::GetTaskRequest req;
    req.set_task_id("no-such-task");
    v1::Task resp;
    calls.Record(Service::kCoordinator, "/clasp.v1.CoordinatorService/GetTask",
                 stub->GetTask(Context().get(), req, &resp));
  }
  for (int s = 0; s < kServices; ++s) {
    auto stub = grpc::health::v1::Health::NewStub(calls.Channel(static_cast<Service>(s)));
    grpc::health::v1::HealthCheckResponse resp;
    calls.Record(static_cast<Service>(s), "/grpc.health.v1.Health/Check",
                 stub->Check(Context().get(), grpc::health::v1::HealthCheckRequest(), &resp));
  }
}

// A new simulator session and three control steps on one bidirectional stream. Returns the
// simulated time one step advanced (s).
double StreamThreeSteps(Calls& calls) {
  auto stub = v1::SimulatorService::NewStub(calls.Channel(Service::kSimulator));
  v1::ResetRequest reset;
  reset.mutable_random()->set_seed(3);
  reset.mutable_random()->set_num_objects(2);
  v1::ResetResponse reset_resp;
  const grpc::Status reset_status = stub->Reset(Context().get(), reset, &reset_resp);
  calls.Record(Service::kSimulator, "/clasp.v1.SimulatorService/Reset", reset_status);
  EXPECT_TRUE(reset_status.ok()) << reset_status.error_message();

  auto ctx = Context();
  auto stream = stub->StreamSteps(ctx.get());
  std::vector<double> sim_time_s;
  for (int i = 0; i < 3; ++i) {
    v1::StepRequest req;
    req.set_session_id(reset_resp.session_id());
    for (int j = 0; j < 6; ++j) req.mutable_command()->add_position_rad(0.0);
    EXPECT_TRUE(stream->Write(req));
    v1::StepResponse resp;
    EXPECT_TRUE(stream->Read(&resp));
    sim_time_s.push_back(resp.sim_time_s());
  }
  stream->WritesDone();
  const grpc::Status status = stream->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  calls.Record(Service::kSimulator, "/clasp.v1.SimulatorService/StreamSteps", status);
  return sim_time_s[2] - sim_time_s[1];
}

// A method no CLASP service has: UNIMPLEMENTED, and its path never becomes a label value.
grpc::Status CallUnknownMethod(Calls& calls) {
  grpc::GenericStub stub(calls.Channel(Service::kJudger));
  // An empty message; a default ByteBuffer is no message at all (an API misuse).
  grpc::Slice empty("");
  grpc::ByteBuffer request(&empty, 1);
  grpc::ByteBuffer response;
  grpc::Status result;
  std::mutex mu;
  std::condition_variable cv;
  bool done = false;
  auto ctx = Context();
  stub.UnaryCall(ctx.get(), "/clasp.v1.JudgerService/NoSuchMethod", grpc::StubOptions(), &request,
                 &response, [&](grpc::Status s) {
                   std::lock_guard<std::mutex> lock(mu);
                   result = s;
                   done = true;
                   cv.notify_all();
                 });
  std::unique_lock<std::mutex> lock(mu);
  cv.wait(lock, [&] { return done; });
  return result;
}

std::array<Exposition, kServices> ScrapeAll(const std::array<int, kServices>& ports) {
  std::array<Exposition, kServices> out;
  for (int s = 0; s < kServices; ++s) {
    absl::StatusOr<std::string> body = clasp::testing::HttpGetMetrics(ports[s]);
    EXPECT_TRUE(body.ok()) << "service " << s << ": " << body.status();
    if (!body.ok()) continue;
    absl::StatusOr<Exposition> parsed = clasp::testing::ParseExposition(*body);
    EXPECT_TRUE(parsed.ok()) << "service " << s << ": " << parsed.status();
    if (parsed.ok()) out[s] = *std::move(parsed);
  }
  return out;
}

// A free metrics port for every service, and the flags that give it to each.
StackProcesses::ExtraFlags MetricsFlags(std::array<int, kServices>* metrics_ports) {
  StackProcesses::ExtraFlags flags;
  for (int s = 0; s < kServices; ++s) {
    (*metrics_ports)[s] = PickFreePort();
    flags[static_cast<Service>(s)] = {absl::StrCat("--metrics_port=", (*metrics_ports)[s])};
  }
  return flags;
}

TEST(MetricsE2eTest, EveryServiceCountsExactlyTheRpcsMade) {
  std::array<int, kServices> metrics_ports;
  StackProcesses stack(MetricsFlags(&metrics_ports));
  ASSERT_TRUE(stack.AllServing(absl::Seconds(45))) << stack.Output();

  const std::array<Exposition, kServices> before = ScrapeAll(metrics_ports);
  Calls calls(stack);
  CallEveryService(calls);
  const double step_dt_s = StreamThreeSteps(calls);
  const grpc::Status unknown = CallUnknownMethod(calls);
  EXPECT_EQ(unknown.error_code(), grpc::StatusCode::UNIMPLEMENTED);
  const std::array<Exposition, kServices> after = ScrapeAll(metrics_ports);

  // Per method and code, the handled counter and the latency histogram's count moved by the
  // calls made; per method, the started counter by their sum.
  for (const auto& [s, methods] : calls.log()) {
    for (const auto& [method, codes] : methods) {
      int total = 0;
      for (const auto& [code, n] : codes) {
        total += n;
        const std::map<std::string, std::string> labels = {{"method", method}, {"code", code}};
        EXPECT_EQ(after[s].Sum("clasp_grpc_server_handled_total", labels) -
                      before[s].Sum("clasp_grpc_server_handled_total", labels),
                  n)
            << "service " << s << " " << method << " " << code;
        EXPECT_EQ(after[s].Sum("clasp_grpc_server_handling_seconds_count", labels) -
                      before[s].Sum("clasp_grpc_server_handling_seconds_count", labels),
                  n)
            << "service " << s << " " << method << " " << code;
        std::map<std::string, std::string> inf = labels;
        inf["le"] = "+Inf";
        EXPECT_EQ(after[s].Sum("clasp_grpc_server_handling_seconds_bucket", inf),
                  after[s].Sum("clasp_grpc_server_handling_seconds_count", labels));
      }
      EXPECT_EQ(after[s].Sum("clasp_grpc_server_started_total", {{"method", method}}) -
                    before[s].Sum("clasp_grpc_server_started_total", {{"method", method}}),
                total)
          << "service " << s << " " << method;
    }
  }

  // The calls ended as expected (so the counts above are of the right codes).
  const CallLog& log = calls.log();
  EXPECT_EQ(log.at(static_cast<int>(Service::kJudger))
                .at("/clasp.v1.JudgerService/Judge")
                .count("INVALID_ARGUMENT"),
            1u);
  EXPECT_EQ(log.at(static_cast<int>(Service::kCoordinator))
                .at("/clasp.v1.CoordinatorService/GetTask")
                .count("NOT_FOUND"),
            1u);

  // The stream: three requests in, three responses out, one OK.
  const int sim = static_cast<int>(Service::kSimulator);
  const std::map<std::string, std::string> stream = {
      {"method", "/clasp.v1.SimulatorService/StreamSteps"}};
  EXPECT_EQ(after[sim].Sum("clasp_grpc_server_msg_received_total", stream) -
                before[sim].Sum("clasp_grpc_server_msg_received_total", stream),
            3);
  EXPECT_EQ(after[sim].Sum("clasp_grpc_server_msg_sent_total", stream) -
                before[sim].Sum("clasp_grpc_server_msg_sent_total", stream),
            3);
  // Domain metrics of the simulator: three control steps, their simulated time, one session
  // more.
  EXPECT_EQ(after[sim].Sum("clasp_simulator_control_steps_total") -
                before[sim].Sum("clasp_simulator_control_steps_total"),
            3);
  EXPECT_GT(step_dt_s, 0.0);
  EXPECT_NEAR(after[sim].Sum("clasp_simulator_stepped_sim_seconds_total") -
                  before[sim].Sum("clasp_simulator_stepped_sim_seconds_total"),
              3 * step_dt_s, 1e-9);
  EXPECT_EQ(after[sim].Sum("clasp_simulator_sessions"),
            before[sim].Sum("clasp_simulator_sessions") + 1);

  // The unknown path is no label value anywhere; it counts under "unknown".
  const int judger = static_cast<int>(Service::kJudger);
  EXPECT_FALSE(after[judger].HasLabelValue("method", "/clasp.v1.JudgerService/NoSuchMethod"));
  const std::map<std::string, std::string> unknown_labels = {{"method", "unknown"},
                                                             {"code", "UNIMPLEMENTED"}};
  EXPECT_EQ(after[judger].Sum("clasp_grpc_server_handled_total", unknown_labels) -
                before[judger].Sum("clasp_grpc_server_handled_total", unknown_labels),
            1);

  // Every family is typed as its name says.
  for (int s = 0; s < kServices; ++s) {
    EXPECT_EQ(after[s].types.at("clasp_grpc_server_handled_total"), "counter") << s;
    EXPECT_EQ(after[s].types.at("clasp_grpc_server_handling_seconds"), "histogram") << s;
  }
}

// One pick-and-place task through the whole stack: the coordinator's stage histogram counts
// one observation per stage event the task reported, its outcome counter the task's end; the
// controller, simulator and perception count the work the task made them do.
TEST(MetricsE2eTest, DomainMetricsFollowOneTask) {
  std::array<int, kServices> metrics_ports;
  StackProcesses stack(MetricsFlags(&metrics_ports));
  ASSERT_TRUE(stack.AllServing(absl::Seconds(45))) << stack.Output();
  const std::array<Exposition, kServices> before = ScrapeAll(metrics_ports);

  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.port(Service::kCoordinator)));
  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  req.set_max_attempts(3);
  v1::ObjectPlacement* cuboid = req.mutable_robot()->mutable_sim_spec()->add_objects();
  cuboid->set_label("cuboid");
  cuboid->set_x_m(0.30);
  cuboid->set_y_m(0.05);
  cuboid->set_yaw_rad(0.4);
  std::vector<v1::TaskEvent> events;
  const std::optional<v1::Task> task = RunToEnd(*stub, req, &events);
  ASSERT_TRUE(task.has_value()) << stack.Output();
  ASSERT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n" << EventLog(events);
  const std::array<Exposition, kServices> after = ScrapeAll(metrics_ports);

  const auto delta = [&](Service s, const std::string& name,
                         const std::map<std::string, std::string>& labels = {}) {
    const int i = static_cast<int>(s);
    return after[i].Sum(name, labels) - before[i].Sum(name, labels);
  };
  std::map<std::string, int> stage_events;
  for (const v1::TaskEvent& e : events) ++stage_events[e.stage()];
  for (const char* stage : {"capture", "perceive", "reason", "execute", "judge"}) {
    // A placed object is not judged (PlacementOK held first).
    if (std::string(stage) != "judge") {
      EXPECT_GE(stage_events[stage], 1) << stage << "\n" << EventLog(events);
    }
    EXPECT_EQ(
        delta(Service::kCoordinator, "clasp_coordinator_stage_seconds_count", {{"stage", stage}}),
        stage_events[stage])
        << stage;
  }
  EXPECT_EQ(delta(Service::kCoordinator, "clasp_coordinator_tasks_finished_total",
                  {{"state", "SUCCEEDED"}, {"reason", "succeeded"}, {"code", "OK"}}),
            1);
  EXPECT_EQ(after[static_cast<int>(Service::kCoordinator)].Sum("clasp_coordinator_running_tasks"),
            0);
  EXPECT_EQ(after[static_cast<int>(Service::kCoordinator)].Sum("clasp_coordinator_queued_tasks"),
            0);
  // Each execute event is one ExecuteGrasp that reached the arm, each sleep event one Sleep.
  EXPECT_EQ(delta(Service::kController, "clasp_controller_executions_total"),
            stage_events["execute"] + stage_events["sleep"]);
  EXPECT_EQ(
      delta(Service::kController, "clasp_controller_executions_total", {{"outcome", "completed"}}),
      delta(Service::kController, "clasp_controller_executions_total"));
  // The arm moved (the first test pins the simulated time per step against the wire).
  EXPECT_GT(delta(Service::kSimulator, "clasp_simulator_control_steps_total"), 10);
  EXPECT_GT(delta(Service::kSimulator, "clasp_simulator_stepped_sim_seconds_total"), 1.0);
  // Every perceive event is at least one frame perceived (more when a call was retried).
  EXPECT_GE(delta(Service::kPerception, "clasp_perception_frames_total"), stage_events["perceive"]);
  EXPECT_EQ(delta(Service::kPerception, "clasp_perception_frame_seconds_count"),
            delta(Service::kPerception, "clasp_perception_frames_total"));
}

}  // namespace
}  // namespace clasp
