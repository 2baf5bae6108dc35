// End to end over localhost with every service as its own process: a grasp task submitted
// in plain language runs the closed loop in the simulator and ends with the object in its
// zone, as the simulator's ground truth scores it.

#include <signal.h>

#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/subprocess.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::BinaryPath;
using ::clasp::testing::PickFreePort;
using ::clasp::testing::Subprocess;
using ::clasp::testing::TestChannel;
using ::clasp::testing::WaitForServing;
using ::testing::HasSubstr;

// The five services and the coordinator, each its own process.
class StackProcesses {
 public:
  StackProcesses() {
    for (int& p : ports_) p = PickFreePort();
    data_dir_ = absl::StrCat("/tmp/clasp-e2e-", getpid(), "-", ports_[5]);
    auto port = [](int p) { return absl::StrCat("--port=", p); };
    auto addr = [](int p) { return absl::StrCat("127.0.0.1:", p); };
    procs_.push_back(std::make_unique<Subprocess>(
        std::vector<std::string>{BinaryPath("clasp-simulator"), port(ports_[0])}));
    procs_.push_back(std::make_unique<Subprocess>(std::vector<std::string>{
        BinaryPath("clasp-controller"), port(ports_[1]), "--arm=sim",
        "--sim=" + addr(ports_[0])}));
    procs_.push_back(std::make_unique<Subprocess>(
        std::vector<std::string>{BinaryPath("clasp-perception"), port(ports_[2])}));
    procs_.push_back(std::make_unique<Subprocess>(
        std::vector<std::string>{BinaryPath("clasp-reasoner"), port(ports_[3])}));
    procs_.push_back(std::make_unique<Subprocess>(
        std::vector<std::string>{BinaryPath("clasp-judger"), port(ports_[4])}));
    procs_.push_back(std::make_unique<Subprocess>(std::vector<std::string>{
        BinaryPath("clasp-coordinator"), port(ports_[5]), "--simulator=" + addr(ports_[0]),
        "--controller=" + addr(ports_[1]), "--perception=" + addr(ports_[2]),
        "--reasoner=" + addr(ports_[3]), "--judger=" + addr(ports_[4]),
        "--data_dir=" + data_dir_}));
  }
  ~StackProcesses() {
    for (auto& p : procs_) p->Signal(SIGTERM);
    for (auto& p : procs_) p->Wait(absl::Seconds(10));
    std::system(("rm -rf " + data_dir_).c_str());
  }
  // Every service SERVING and the coordinator past its start (its robots set up).
  bool AllServing() {
    for (int p : ports_) {
      if (!WaitForServing(p, "", absl::Seconds(30))) return false;
    }
    auto stub = v1::CoordinatorService::NewStub(TestChannel(ports_[5]));
    const absl::Time deadline = absl::Now() + absl::Seconds(30);
    while (absl::Now() < deadline) {
      grpc::ClientContext ctx;
      v1::ListTasksRequest req;
      v1::ListTasksResponse resp;
      if (stub->ListTasks(&ctx, req, &resp).ok()) return true;
      absl::SleepFor(absl::Milliseconds(100));
    }
    return false;
  }
  std::string Output() const {
    std::string out;
    for (const auto& p : procs_) out += p->Output();
    return out;
  }
  int simulator_port() const { return ports_[0]; }
  int coordinator_port() const { return ports_[5]; }

 private:
  int ports_[6];
  std::string data_dir_;
  std::vector<std::unique_ptr<Subprocess>> procs_;
};

// Submits through RunTask, follows the events, and returns the final task.
v1::Task RunToEnd(v1::CoordinatorService::Stub& stub, const v1::SubmitTaskRequest& req,
                  std::vector<v1::TaskEvent>* events) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(5));
  auto reader = stub.RunTask(&ctx, req);
  v1::TaskEvent e;
  std::string task_id;
  while (reader->Read(&e)) {
    task_id = e.task_id();
    events->push_back(e);
  }
  EXPECT_TRUE(reader->Finish().ok());
  v1::Task task;
  grpc::ClientContext get_ctx;
  v1::GetTaskRequest get;
  get.set_task_id(task_id);
  EXPECT_TRUE(stub.GetTask(&get_ctx, get, &task).ok());
  return task;
}

TEST(ClosedLoopE2eTest, PutsTheNamedObjectInItsZone) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.coordinator_port()));

  v1::SubmitTaskRequest req;
  req.set_instruction("put the cuboid in the blocks zone");
  req.set_max_attempts(3);
  auto* spec = req.mutable_robot()->mutable_sim_spec();
  auto* cuboid = spec->add_objects();
  cuboid->set_label("cuboid");
  cuboid->set_x_m(0.30);
  cuboid->set_y_m(0.05);
  cuboid->set_yaw_rad(0.4);
  auto* ball = spec->add_objects();
  ball->set_label("ball");
  ball->set_x_m(0.25);
  ball->set_y_m(-0.10);
  std::vector<v1::TaskEvent> events;
  const v1::Task task = RunToEnd(*stub, req, &events);
  std::string log;
  for (const auto& e : events) {
    log += absl::StrCat(e.sequence(), " ", e.stage(), " ", e.decision(), " ", e.message(), "\n");
  }
  EXPECT_EQ(task.state(), v1::TASK_STATE_SUCCEEDED) << task.reason() << "\n" << log;
  EXPECT_GE(events.size(), 6u);

  // The simulator's ground truth agrees: the cuboid (object 1) is in the blocks zone.
  auto sim = v1::SimulatorService::NewStub(TestChannel(stack.simulator_port()));
  grpc::ClientContext ctx;
  v1::ScorePlacementRequest score_req;
  score_req.set_session_id("session-1");
  score_req.set_object_id(1);
  v1::ScorePlacementResponse score;
  // The coordinator's robot owns the simulator's first session.
  ASSERT_TRUE(sim->ScorePlacement(&ctx, score_req, &score).ok());
  EXPECT_TRUE(score.in_correct_zone()) << "IoU " << score.iou() << "\n" << log;
  EXPECT_GT(score.iou(), 0.0);
}

TEST(ClosedLoopE2eTest, BadSubmissionsAreRejectedNamingTheField) {
  StackProcesses stack;
  ASSERT_TRUE(stack.AllServing()) << stack.Output();
  auto stub = v1::CoordinatorService::NewStub(TestChannel(stack.coordinator_port()));
  auto submit = [&](const v1::SubmitTaskRequest& req) {
    grpc::ClientContext ctx;
    v1::SubmitTaskResponse resp;
    return stub->SubmitTask(&ctx, req, &resp);
  };
  v1::SubmitTaskRequest empty;
  grpc::Status s = submit(empty);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("instruction"));

  v1::SubmitTaskRequest unknown_robot;
  unknown_robot.set_instruction("put the duck in the toys zone");
  unknown_robot.mutable_robot()->set_name("no-such-robot");
  s = submit(unknown_robot);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("robot"));

  v1::SubmitTaskRequest bad_label;
  bad_label.set_instruction("put the duck in the toys zone");
  bad_label.mutable_robot()->mutable_sim_spec()->add_objects()->set_label("unicorn");
  s = submit(bad_label);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("robot.sim_spec.objects[0].label"));

  v1::SubmitTaskRequest too_many;
  too_many.set_instruction("put the duck in the toys zone");
  too_many.set_max_attempts(11);
  s = submit(too_many);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("max_attempts"));

  grpc::ClientContext ctx;
  v1::GetTaskRequest get;
  get.set_task_id("no-such-task");
  v1::Task t;
  EXPECT_EQ(stub->GetTask(&ctx, get, &t).error_code(), grpc::StatusCode::NOT_FOUND);
}

}  // namespace
}  // namespace clasp
