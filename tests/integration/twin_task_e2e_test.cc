// Issue 15, the last loop: a coordinator task on the digital twin, through the real driver.
// Every piece is its own process, as deployed on a real arm: the simulator holds the twin's
// world (one session); clasp-dxl-emulator --sim couples nine emulated Dynamixel servos to that
// session's arm; clasp-controller --arm=dynamixel drives them over the emulator's pty; the
// coordinator's robots file names a robot "twin" whose controller is that clasp-controller and
// whose camera is "sim:SESSION" (RGB-D renders of the session, with its calibrated camera).
// Success is the simulator's ground truth (ScorePlacement), never the coordinator's verdict.

#include <signal.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "google/protobuf/util/json_util.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/coordinator_client.h"
#include "tests/integration/sim_ground_truth.h"
#include "tests/integration/subprocess.h"
#include "tests/integration/test_channels.h"

namespace clasp {
namespace {

using ::clasp::testing::BinaryPath;
using ::clasp::testing::EventLog;
using ::clasp::testing::PickFreePort;
using ::clasp::testing::Place;
using ::clasp::testing::Subprocess;
using ::clasp::testing::TestChannel;
using ::clasp::testing::WaitForServing;
using ::testing::HasSubstr;

std::string Addr(int port) { return absl::StrCat("127.0.0.1:", port); }

// The twin's processes. The order matters: the session must exist before the emulator syncs
// to it, the pty before the controller opens it, and both before the coordinator reads the
// robots file that names them.
class TwinTaskStack {
 public:
  TwinTaskStack() = default;
  TwinTaskStack(const TwinTaskStack&) = delete;
  TwinTaskStack& operator=(const TwinTaskStack&) = delete;

  // Starts the seven processes on `scene` (fatal test failures on the way).
  void Start(const v1::SceneSpec& scene) {
    for (int* p : {&sim_port_, &ctl_port_, &per_port_, &rea_port_, &jud_port_, &coo_port_}) {
      *p = PickFreePort();
    }
    dir_ = absl::StrCat("/tmp/clasp-twin-e2e-", getpid(), "-", coo_port_);
    std::filesystem::create_directories(dir_);
    sim_ = Start({BinaryPath("clasp-simulator"), absl::StrCat("--port=", sim_port_)});
    per_ = Start({BinaryPath("clasp-perception"), absl::StrCat("--port=", per_port_)});
    rea_ = Start({BinaryPath("clasp-reasoner"), absl::StrCat("--port=", rea_port_)});
    jud_ = Start({BinaryPath("clasp-judger"), absl::StrCat("--port=", jud_port_)});
    ASSERT_TRUE(WaitForServing(sim_port_, "", absl::Seconds(30))) << Output();

    sim_stub_ = v1::SimulatorService::NewStub(TestChannel(sim_port_));
    v1::ResetRequest reset;
    *reset.mutable_spec() = scene;
    reset.set_episode_type(v1::EPISODE_TYPE_TASK);
    reset.mutable_camera()->set_width_px(kCameraPx);
    reset.mutable_camera()->set_height_px(kCameraPx);
    v1::ResetResponse reset_response;
    {
      grpc::ClientContext ctx;
      const grpc::Status s = sim_stub_->Reset(&ctx, reset, &reset_response);
      ASSERT_TRUE(s.ok()) << s.error_message();
    }
    session_ = reset_response.session_id();

    // The twin: the emulator follows nothing but drives the session's arm; it prints its pty.
    emu_ = Start({BinaryPath("clasp-dxl-emulator"), "--sim=" + Addr(sim_port_),
                  "--sim_session=" + session_, "--time_constant_s=0.02"});
    const absl::Time until = absl::Now() + absl::Seconds(20);
    while (pty_.empty() && absl::Now() < until) {
      for (absl::string_view line : absl::StrSplit(emu_->Output(), '\n')) {
        if (absl::StartsWith(line, "/dev/")) pty_ = std::string(line);
      }
      absl::SleepFor(absl::Milliseconds(50));
    }
    ASSERT_FALSE(pty_.empty()) << Output();
    ctl_ = Start({BinaryPath("clasp-controller"), absl::StrCat("--port=", ctl_port_),
                  "--arm=dynamixel", "--serial=" + pty_});
    ASSERT_TRUE(WaitForServing(ctl_port_, "", absl::Seconds(30))) << Output();

    // The robots file: the zones are the session's (its Reset answer), where ScorePlacement
    // scores.
    std::string zones = "[";
    for (int i = 0; i < reset_response.zones_size(); ++i) {
      std::string z;
      ASSERT_TRUE(google::protobuf::util::MessageToJsonString(reset_response.zones(i), &z).ok());
      absl::StrAppend(&zones, i > 0 ? "," : "", z);
    }
    zones += "]";
    const std::string robots_file = dir_ + "/robots.json";
    std::ofstream(robots_file) << absl::StrCat(
        R"({"robots": [{"name": "twin", "controller": ")", Addr(ctl_port_),
        R"(", "camera": {"source": "sim:)", session_, R"(", "width_px": )", kCameraPx,
        R"(, "height_px": )", kCameraPx, R"(}, "zones": )", zones, "}]}");
    coo_ = Start({BinaryPath("clasp-coordinator"), absl::StrCat("--port=", coo_port_),
                  "--simulator=" + Addr(sim_port_), "--controller=" + Addr(ctl_port_),
                  "--perception=" + Addr(per_port_), "--reasoner=" + Addr(rea_port_),
                  "--judger=" + Addr(jud_port_), "--data_dir=" + dir_ + "/data", "--sim_robots=0",
                  "--robots_file=" + robots_file});
    for (int p : {per_port_, rea_port_, jud_port_, coo_port_}) {
      ASSERT_TRUE(WaitForServing(p, "", absl::Seconds(30))) << Output();
    }
    coordinator_ = v1::CoordinatorService::NewStub(TestChannel(coo_port_));
    controller_ = v1::ControllerService::NewStub(TestChannel(ctl_port_));
    const absl::Time ready = absl::Now() + absl::Seconds(30);
    bool listed = false;
    while (!listed && absl::Now() < ready) {
      grpc::ClientContext ctx;
      v1::ListTasksResponse resp;
      listed = coordinator_->ListTasks(&ctx, {}, &resp).ok();
      if (!listed) absl::SleepFor(absl::Milliseconds(100));
    }
    ASSERT_TRUE(listed) << Output();
  }

  ~TwinTaskStack() {
    // The coordinator and the controller first (the controller lowers the arm on SIGTERM
    // while the emulator still answers), then the rest.
    for (Subprocess* p : {coo_.get(), ctl_.get()}) {
      if (p != nullptr) p->Signal(SIGTERM);
    }
    for (Subprocess* p : {coo_.get(), ctl_.get()}) {
      if (p != nullptr) p->Wait(absl::Seconds(15));
    }
    for (Subprocess* p : {emu_.get(), sim_.get(), per_.get(), rea_.get(), jud_.get()}) {
      if (p != nullptr) p->Signal(SIGTERM);
    }
    for (Subprocess* p : {emu_.get(), sim_.get(), per_.get(), rea_.get(), jud_.get()}) {
      if (p != nullptr) p->Wait(absl::Seconds(10));
    }
    std::error_code ignored;
    std::filesystem::remove_all(dir_, ignored);
  }

  v1::CoordinatorService::Stub& coordinator() { return *coordinator_; }
  v1::ControllerService::Stub& controller() { return *controller_; }
  Subprocess& emulator() { return *emu_; }

  std::string Output() const {
    std::string out;
    for (const Subprocess* p :
         {sim_.get(), emu_.get(), ctl_.get(), per_.get(), rea_.get(), jud_.get(), coo_.get()}) {
      if (p != nullptr) out += p->Output();
    }
    return out;
  }

  v1::ScorePlacementResponse Score(int object_id) {
    grpc::ClientContext ctx;
    v1::ScorePlacementRequest req;
    req.set_session_id(session_);
    req.set_object_id(object_id);
    v1::ScorePlacementResponse score;
    const grpc::Status s = sim_stub_->ScorePlacement(&ctx, req, &score);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return score;
  }

  v1::GetGroundTruthResponse GroundTruth() {
    grpc::ClientContext ctx;
    v1::GetGroundTruthRequest req;
    req.set_session_id(session_);
    v1::GetGroundTruthResponse gt;
    const grpc::Status s = sim_stub_->GetGroundTruth(&ctx, req, &gt);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return gt;
  }

 private:
  static constexpr int kCameraPx = 512;

  std::unique_ptr<Subprocess> Start(std::vector<std::string> argv) {
    return std::make_unique<Subprocess>(std::move(argv));
  }

  int sim_port_ = 0, ctl_port_ = 0, per_port_ = 0, rea_port_ = 0, jud_port_ = 0, coo_port_ = 0;
  std::string dir_;
  std::string session_;
  std::string pty_;
  std::unique_ptr<Subprocess> sim_, emu_, ctl_, per_, rea_, jud_, coo_;
  std::unique_ptr<v1::SimulatorService::Stub> sim_stub_;
  std::unique_ptr<v1::CoordinatorService::Stub> coordinator_;
  std::unique_ptr<v1::ControllerService::Stub> controller_;
};

v1::SubmitTaskRequest TwinTask(const std::string& instruction) {
  v1::SubmitTaskRequest req;
  req.set_instruction(instruction);
  req.set_max_attempts(1);
  req.mutable_robot()->set_name("twin");
  return req;
}

// The cuboid (object 1, a block) and the duck (object 2, a toy): each has a zone to itself, and
// neither rolls once put down.
v1::SceneSpec TwoObjects() {
  v1::SceneSpec scene;
  *scene.add_objects() = Place("cuboid", 0.28, 0.02, 0.3);
  *scene.add_objects() = Place("duck", 0.24, -0.12, 0.0);
  return scene;
}

// Runs `instruction` on the twin, sends the emulator `signal` once the arm is under way (its
// first motion phase done) and returns the task as it ended, after checking that the simulated
// arm then stays still (the servos that still answer hold their goals).
std::optional<v1::Task> FaultMidTask(TwinTaskStack& stack, int signal,
                                     const std::string& instruction) {
  auto& coordinator = stack.coordinator();
  const std::optional<std::string> id = testing::Submit(coordinator, TwinTask(instruction));
  EXPECT_TRUE(id.has_value());
  if (!id) return std::nullopt;
  std::vector<v1::TaskEvent> events;
  const bool moving = testing::WatchUntil(
      coordinator, *id, [](const v1::TaskEvent& e) { return e.stage() == "motion_phase"; },
      absl::Seconds(90), &events);
  EXPECT_TRUE(moving) << EventLog(events) << stack.Output();
  if (!moving) return std::nullopt;
  const absl::Time faulted_at = absl::Now();
  stack.emulator().Signal(signal);
  std::optional<v1::Task> task = testing::WaitForEnd(coordinator, *id, absl::Seconds(60));
  EXPECT_TRUE(task.has_value()) << stack.Output();
  if (!task) return std::nullopt;
  std::cout << "fault -> task end " << absl::Now() - faulted_at << ": "
            << v1::TaskState_Name(task->state()) << ": " << task->reason() << std::endl;
  // Stopped: the simulated arm does not move any more.
  absl::SleepFor(absl::Milliseconds(600));
  const v1::GetGroundTruthResponse a = stack.GroundTruth();
  absl::SleepFor(absl::Milliseconds(600));
  const v1::GetGroundTruthResponse b = stack.GroundTruth();
  EXPECT_EQ(a.joint_state().position_rad_size(), 6);
  EXPECT_EQ(b.joint_state().position_rad_size(), 6);
  for (int j = 0; j < std::min(a.joint_state().position_rad_size(), 6) &&
                  j < b.joint_state().position_rad_size();
       ++j) {
    EXPECT_NEAR(a.joint_state().position_rad(j), b.joint_state().position_rad(j), 0.01) << j;
  }
  return task;
}

// A task on the twin that must succeed, and the simulator's ground truth for `object_id`.
void SucceedsByGroundTruth(TwinTaskStack& stack, const std::string& instruction, int object_id) {
  const absl::Time start = absl::Now();
  std::vector<v1::TaskEvent> events;
  const std::optional<v1::Task> task =
      testing::RunToEnd(stack.coordinator(), TwinTask(instruction), &events);
  ASSERT_TRUE(task.has_value()) << stack.Output();
  EXPECT_EQ(task->state(), v1::TASK_STATE_SUCCEEDED) << task->reason() << "\n"
                                                     << EventLog(events) << stack.Output();
  const v1::ScorePlacementResponse score = stack.Score(object_id);
  EXPECT_TRUE(score.in_correct_zone()) << "IoU " << score.iou() << " zone " << score.zone() << "\n"
                                       << stack.GroundTruth().DebugString() << "\n"
                                       << EventLog(events);
  std::cout << "'" << instruction << "': " << v1::TaskState_Name(task->state()) << " in "
            << absl::Now() - start << ", object " << object_id << " IoU " << score.iou()
            << std::endl;
}

// Bars (1)-(3) of issue 15 on one stack: a task through the real driver succeeds by ground
// truth; a servo's hardware error mid-task ends the next task FAILED naming the servo, with the
// arm stopped; RebootServo + ReconnectArm recover it in the same processes and the task after
// that succeeds.
TEST(TwinTaskE2eTest, AServoFaultMidTaskAndRecoveryThroughTheRealDriver) {
  TwinTaskStack stack;
  ASSERT_NO_FATAL_FAILURE(stack.Start(TwoObjects()));

  // (1) The cuboid into the blocks zone, through clasp-controller --arm=dynamixel.
  ASSERT_NO_FATAL_FAILURE(SucceedsByGroundTruth(stack, "put the cuboid in the blocks zone", 1));

  // (2) The duck; the shoulder's servo (ID 2) raises an overload hardware error mid-task.
  const std::optional<v1::Task> faulted =
      FaultMidTask(stack, SIGUSR1, "put the duck in the toys zone");
  ASSERT_TRUE(faulted.has_value());
  EXPECT_EQ(faulted->state(), v1::TASK_STATE_FAILED) << faulted->reason();
  EXPECT_THAT(faulted->reason(), HasSubstr("servo 2 (shoulder)"));
  {
    grpc::ClientContext ctx;
    v1::GetArmFaultsResponse faults;
    ASSERT_TRUE(stack.controller().GetArmFaults(&ctx, {}, &faults).ok());
    EXPECT_FALSE(faults.connected());
    ASSERT_GE(faults.faults_size(), 1);
    EXPECT_EQ(faults.faults(0).servo_id(), 2);
    EXPECT_EQ(faults.faults(0).description(), "overload");
  }

  // (3) Recovery over the controller's API, no process restarted, then the duck again.
  {
    grpc::ClientContext ctx;
    v1::RebootServoResponse rebooted;
    const grpc::Status s = stack.controller().RebootServo(&ctx, {}, &rebooted);
    ASSERT_TRUE(s.ok()) << s.error_message();
    ASSERT_GE(rebooted.rebooted_servo_ids_size(), 1);
    EXPECT_EQ(rebooted.rebooted_servo_ids(0), 2);
  }
  {
    grpc::ClientContext ctx;
    v1::ReconnectArmResponse reconnected;
    const grpc::Status s = stack.controller().ReconnectArm(&ctx, {}, &reconnected);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  SucceedsByGroundTruth(stack, "put the duck in the toys zone", 2);
}

// The other fault of bar (2): the bus goes silent for 2 s mid-task (a cable pulled and
// plugged back, the emulator's SIGUSR2). The task fails naming it; once the bus answers again,
// ReconnectArm alone brings the arm back and the same task succeeds.
TEST(TwinTaskE2eTest, ASilentBusMidTaskAndReconnect) {
  TwinTaskStack stack;
  v1::SceneSpec scene;
  *scene.add_objects() = Place("cuboid", 0.28, 0.02, 0.3);
  ASSERT_NO_FATAL_FAILURE(stack.Start(scene));
  const std::optional<v1::Task> faulted =
      FaultMidTask(stack, SIGUSR2, "put the cuboid in the blocks zone");
  ASSERT_TRUE(faulted.has_value());
  EXPECT_EQ(faulted->state(), v1::TASK_STATE_FAILED) << faulted->reason();
  EXPECT_THAT(faulted->reason(), HasSubstr("no reply"));
  // ReconnectArm: UNAVAILABLE while the bus is still silent, then OK.
  grpc::Status s;
  const absl::Time until = absl::Now() + absl::Seconds(10);
  do {
    grpc::ClientContext ctx;
    v1::ReconnectArmResponse reconnected;
    s = stack.controller().ReconnectArm(&ctx, {}, &reconnected);
    if (!s.ok()) absl::SleepFor(absl::Milliseconds(250));
  } while (!s.ok() && absl::Now() < until);
  ASSERT_TRUE(s.ok()) << s.error_message();
  SucceedsByGroundTruth(stack, "put the cuboid in the blocks zone", 1);
}

}  // namespace
}  // namespace clasp
