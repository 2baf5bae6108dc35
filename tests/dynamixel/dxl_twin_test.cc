// Issue 15's digital twin, first part: the servo emulator coupled to a simulator session
// (DxlTwin over SimArm), and the real driver (DynamixelArm over a pty) behind
// clasp.v1.ControllerService. A MoveTo through the controller moves the emulated servos, and
// the simulated arm follows them: the simulator's ground truth ends at the commanded pose.

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <memory>
#include <string>

#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/camera.h"
#include "services/common/grasp.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dxl_twin.h"
#include "services/controller/dynamixel/dynamixel_arm.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/serialized_arm.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/simulator/grpc/simulator_service.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "tests/status_matchers.h"
#include "tests/test_server_options.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
namespace dxl = ::clasp::dynamixel;

// The twin stack: an in-process simulator with one session, the emulator coupled to that
// session's arm, and the controller service on the real driver over the emulator's pty.
struct TwinStack {
  sim::SimulatorServiceImpl simulator;
  std::unique_ptr<GrpcServer> sim_server;
  std::shared_ptr<grpc::Channel> sim_channel;
  std::unique_ptr<v1::SimulatorService::Stub> sim_stub;
  std::string session;
  v1::ResetResponse reset;
  std::unique_ptr<dxl::EmulatorServer> emulator;
  std::unique_ptr<SimArm> follower;
  std::unique_ptr<dxl::DxlTwin> twin;
  std::unique_ptr<ControllerServiceImpl> controller;
  std::unique_ptr<GrpcServer> ctl_server;
  std::unique_ptr<v1::ControllerService::Stub> ctl_stub;

  ~TwinStack() {
    if (twin) twin->Stop();
    if (ctl_server) ctl_server->Shutdown();
    if (sim_server) sim_server->Shutdown();
  }

  // `scene` is the Reset request (objects, camera).
  void Start(v1::ResetRequest scene, dxl::EmulatorOptions emulator_options = {}) {
    sim_server = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
    sim_server->AddService(&simulator, "clasp.v1.SimulatorService");
    ASSERT_THAT(sim_server->Start(), IsOk());
    sim_channel = sim_server->InProcessChannel();
    sim_stub = v1::SimulatorService::NewStub(sim_channel);
    scene.set_episode_type(v1::EPISODE_TYPE_TASK);
    {
      grpc::ClientContext ctx;
      const grpc::Status s = sim_stub->Reset(&ctx, scene, &reset);
      ASSERT_TRUE(s.ok()) << s.error_message();
    }
    session = reset.session_id();

    // The twin: the emulator drives the session's arm.
    emulator_options.time_constant = absl::Milliseconds(20);
    auto created = dxl::EmulatorServer::CreatePty(emulator_options);
    ASSERT_THAT(created, IsOk());
    emulator = std::move(*created);
    emulator->Start();
    follower = std::make_unique<SimArm>(sim_channel, session);
    twin = std::make_unique<dxl::DxlTwin>(emulator.get(), follower.get());
    ASSERT_THAT(twin->Sync(), IsOk());
    twin->Start();

    // The real driver behind the controller service, as clasp-controller --arm=dynamixel.
    DynamixelArmOptions arm_options;
    arm_options.device = emulator->device_path();
    arm_options.bus.timeout_margin = absl::Milliseconds(50);
    arm_options.bus.max_attempts = 5;
    auto opened = DynamixelArm::Open(arm_options);
    ASSERT_THAT(opened, IsOk());
    auto arm =
        std::make_shared<std::unique_ptr<Arm>>(std::make_unique<SerializedArm>(std::move(*opened)));
    ASSERT_THAT((*arm)->Connect(), IsOk());
    ControllerServiceOptions options;
    options.planner.control_period = arm_options.control_period;
    options.executor.pacing = ExecutorOptions::Pacing::kRealTime;
    options.ignore_session_ids = true;  // as clasp-controller --arm=dynamixel
    controller = std::make_unique<ControllerServiceImpl>(
        ArmFactory([arm](const std::string&) -> absl::StatusOr<std::unique_ptr<Arm>> {
          if (*arm == nullptr) return absl::FailedPreconditionError("the real arm is in use");
          return std::move(*arm);
        }),
        options);
    ctl_server = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
    ctl_server->AddService(controller.get(), "clasp.v1.ControllerService");
    ASSERT_THAT(ctl_server->Start(), IsOk());
    ctl_stub = v1::ControllerService::NewStub(ctl_server->InProcessChannel());
  }

  v1::GetGroundTruthResponse GroundTruth() {
    v1::GetGroundTruthRequest request;
    request.set_session_id(session);
    v1::GetGroundTruthResponse gt;
    grpc::ClientContext ctx;
    const grpc::Status s = sim_stub->GetGroundTruth(&ctx, request, &gt);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return gt;
  }
};

TEST(DxlTwin, TheSimulatedArmFollowsTheRealDriverThroughTheEmulator) {
  TwinStack st;
  v1::ResetRequest scene;
  scene.mutable_spec();
  ASSERT_NO_FATAL_FAILURE(st.Start(scene));
  auto& ctl_stub = st.ctl_stub;
  auto& twin = st.twin;
  const std::array<double, 6> target = {0.3, -0.5, 0.5, 0.0, 0.5, 0.0};
  v1::MoveToRequest move;
  for (double q : target) move.mutable_joints()->add_position_rad(q);
  move.set_speed_scale(1.0);
  v1::MoveToResponse moved;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    const grpc::Status s = ctl_stub->MoveTo(&ctx, move, &moved);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  // The driver's view (the emulated servos) is at the target...
  for (int j = 0; j < 6; ++j) EXPECT_NEAR(moved.joint_state().position_rad(j), target[j], 0.02);
  // ...and, a few twin periods later, so is the simulated arm (the simulator's ground truth).
  absl::SleepFor(absl::Seconds(1.5));
  const v1::GetGroundTruthResponse gt = st.GroundTruth();
  ASSERT_EQ(gt.joint_state().position_rad_size(), 6);
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(gt.joint_state().position_rad(j), target[j], 0.03) << "joint " << j;
  }
  EXPECT_GT(twin->steps(), 5);
  EXPECT_THAT(twin->last_error(), IsOk());
}

double Yaw(const Eigen::Isometry3d& X) { return std::atan2(X.linear()(1, 0), X.linear()(0, 0)); }

// The catalogue's grasp on object 1 as the reasoner would send it (image contacts in the
// rendered camera), as in tests/controller/sim_pick_place_trial.cc.
void GraspRequest(TwinStack& st, ObjectClass cls, v1::ExecuteGraspRequest* request) {
  auto X_BO = FromProtoPose(st.reset.objects(0).x_base_object(), "x_base_object");
  ASSERT_THAT(X_BO, IsOk());
  v1::RenderRequest rr;
  rr.set_session_id(st.session);
  v1::RenderResponse frame;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(st.sim_stub->Render(&ctx, rr, &frame).ok());
  }
  auto camera = FromProtoCamera(frame.frame().camera(), "camera");
  ASSERT_THAT(camera, IsOk());
  const sim::ObjectModel& model = sim::CatalogModel(cls);
  const Eigen::Vector3d p_BF = *X_BO * model.grasp.p_OF;
  const double yaw_B = Yaw(*X_BO) + model.grasp.jaw_yaw_O_rad;
  const Eigen::Vector3d jaw(-std::sin(yaw_B), std::cos(yaw_B), 0.0);
  const double half = 0.5 * model.grasp.width_m;
  Eigen::Vector3d top = p_BF;
  top.z() = model.height_m;
  const auto project = [&](const Eigen::Vector3d& p_B) {
    return ProjectToPixel(camera->intrinsics, camera->X_BC.inverse() * p_B).value();
  };
  GraspDecision d;
  d.target_id = 1;
  d.target_class = cls;
  d.grasp.p1_px = project(top - half * jaw);
  d.grasp.p2_px = project(top + half * jaw);
  d.width_m = model.grasp.width_m;
  d.category = CategoryOf(cls);
  d.zone = CategoryName(d.category);
  Zone zone;
  for (const Zone& z : sim::DefaultZones()) {
    if (z.category == d.category) zone = z;
  }
  request->set_sim_session_id(st.session);
  *request->mutable_decision() = ToProtoDecision(d);
  *request->mutable_camera() = frame.frame().camera();
  *request->mutable_depth() = frame.frame().depth();
  *request->mutable_place_zone() = ToProtoZone(zone);
}

// A scene with one `cls` object on the table in front of the arm.
v1::ResetRequest OneObjectScene(ObjectClass cls) {
  v1::ResetRequest scene;
  auto* o = scene.mutable_spec()->add_objects();
  o->set_label(ObjectClassName(cls));
  o->set_x_m(0.28);
  o->set_y_m(0.02);
  o->set_yaw_rad(0.3);
  scene.mutable_camera()->set_width_px(512);
  scene.mutable_camera()->set_height_px(512);
  return scene;
}

// The bar: a pick-and-place through the real driver on the digital twin succeeds by the
// simulator's ground truth. The grasp decision is the catalogue's grasp on the object as the
// reasoner would send it (image contacts in the rendered camera), as in
// tests/controller/sim_pick_place_trial.cc; the object is scored where it lands.
TEST(DxlTwin, PickAndPlaceSucceedsByGroundTruthThroughTheRealDriver) {
  const ObjectClass cls = ObjectClass::kCuboid;
  TwinStack st;
  ASSERT_NO_FATAL_FAILURE(st.Start(OneObjectScene(cls)));

  v1::ExecuteGraspRequest request;
  ASSERT_NO_FATAL_FAILURE(GraspRequest(st, cls, &request));
  bool grasped = false;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(90));
    auto reader = st.ctl_stub->ExecuteGrasp(&ctx, request);
    v1::ExecuteGraspEvent e;
    while (reader->Read(&e)) {
      if (e.phase() == v1::PHASE_CLOSE && e.status() != v1::PHASE_STATUS_STARTED) {
        grasped = e.object_grasped();
      }
    }
    const grpc::Status s = reader->Finish();
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  EXPECT_TRUE(grasped);
  absl::SleepFor(absl::Seconds(1));  // the simulated arm finishes the last twin period
  v1::ScorePlacementRequest score_request;
  score_request.set_session_id(st.session);
  score_request.set_object_id(1);
  v1::ScorePlacementResponse score;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(st.sim_stub->ScorePlacement(&ctx, score_request, &score).ok());
  }
  EXPECT_TRUE(score.in_correct_zone()) << "iou " << score.iou();
  EXPECT_THAT(st.twin->last_error(), IsOk());
}

// Fault injection mid-task: the shoulder overloads while the arm carries out the grasp. The
// task ends with a clear status naming the servo, the (simulated) arm stops, and RebootServo +
// ReconnectArm bring it back in the same process: it then goes to sleep.
TEST(DxlTwin, AHardwareErrorMidTaskStopsTheArmAndRecoveryBringsItBack) {
  const ObjectClass cls = ObjectClass::kCuboid;
  dxl::EmulatorOptions faults;
  faults.hardware_error_id = 2;
  faults.hardware_error_after = absl::Seconds(4);
  TwinStack st;
  ASSERT_NO_FATAL_FAILURE(st.Start(OneObjectScene(cls), faults));
  v1::ExecuteGraspRequest request;
  ASSERT_NO_FATAL_FAILURE(GraspRequest(st, cls, &request));
  grpc::Status failed;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(90));
    auto reader = st.ctl_stub->ExecuteGrasp(&ctx, request);
    v1::ExecuteGraspEvent e;
    while (reader->Read(&e)) {
    }
    failed = reader->Finish();
  }
  EXPECT_EQ(failed.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << failed.error_message();
  EXPECT_THAT(failed.error_message(), ::testing::HasSubstr("servo 2 (shoulder)"));
  // Stopped: the simulated arm does not move any more.
  absl::SleepFor(absl::Milliseconds(600));
  const v1::GetGroundTruthResponse a = st.GroundTruth();
  absl::SleepFor(absl::Milliseconds(600));
  const v1::GetGroundTruthResponse b = st.GroundTruth();
  ASSERT_EQ(a.joint_state().position_rad_size(), 6);
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(a.joint_state().position_rad(j), b.joint_state().position_rad(j), 0.01) << j;
  }
  // Recovery through the API, same process.
  {
    v1::RebootServoResponse response;
    grpc::ClientContext ctx;
    const grpc::Status s = st.ctl_stub->RebootServo(&ctx, {}, &response);
    ASSERT_TRUE(s.ok()) << s.error_message();
    ASSERT_GE(response.rebooted_servo_ids_size(), 1);
    EXPECT_EQ(response.rebooted_servo_ids(0), 2);
  }
  {
    v1::ReconnectArmResponse response;
    grpc::ClientContext ctx;
    const grpc::Status s = st.ctl_stub->ReconnectArm(&ctx, {}, &response);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  {
    v1::SleepResponse response;
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    const grpc::Status s = st.ctl_stub->Sleep(&ctx, {}, &response);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  absl::SleepFor(absl::Seconds(1));
  const v1::GetGroundTruthResponse slept = st.GroundTruth();
  const double sleep_pose[6] = {0, -1.80, 1.55, 0, 0.8, 0};
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(slept.joint_state().position_rad(j), sleep_pose[j], 0.05) << j;
  }
}

// Fault injection mid-task, the bus: it goes silent for 2 s while the arm carries out the
// grasp (a cable pulled and plugged back). The task ends UNAVAILABLE naming a servo, the
// servos hold their last goals (the simulated arm stops), and ReconnectArm brings it back.
TEST(DxlTwin, ASilentBusMidTaskStopsTheArmAndReconnectBringsItBack) {
  const ObjectClass cls = ObjectClass::kCuboid;
  dxl::EmulatorOptions faults;
  faults.silent_after = absl::Seconds(4);
  faults.silent_for = absl::Seconds(2);
  TwinStack st;
  ASSERT_NO_FATAL_FAILURE(st.Start(OneObjectScene(cls), faults));
  v1::ExecuteGraspRequest request;
  ASSERT_NO_FATAL_FAILURE(GraspRequest(st, cls, &request));
  grpc::Status failed;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(90));
    auto reader = st.ctl_stub->ExecuteGrasp(&ctx, request);
    v1::ExecuteGraspEvent e;
    while (reader->Read(&e)) {
    }
    failed = reader->Finish();
  }
  EXPECT_EQ(failed.error_code(), grpc::StatusCode::UNAVAILABLE) << failed.error_message();
  EXPECT_THAT(failed.error_message(), ::testing::HasSubstr("no reply from servo"));
  const v1::GetGroundTruthResponse a = st.GroundTruth();
  absl::SleepFor(absl::Milliseconds(600));
  const v1::GetGroundTruthResponse b = st.GroundTruth();
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(a.joint_state().position_rad(j), b.joint_state().position_rad(j), 0.01) << j;
  }
  // After the bus is back: reconnect (retried while it is still silent) and go to sleep.
  grpc::Status reconnected;
  const absl::Time deadline = absl::Now() + absl::Seconds(10);
  do {
    v1::ReconnectArmResponse response;
    grpc::ClientContext ctx;
    reconnected = st.ctl_stub->ReconnectArm(&ctx, {}, &response);
    if (!reconnected.ok()) absl::SleepFor(absl::Milliseconds(200));
  } while (!reconnected.ok() && absl::Now() < deadline);
  ASSERT_TRUE(reconnected.ok()) << reconnected.error_message();
  v1::SleepResponse slept;
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  const grpc::Status s = st.ctl_stub->Sleep(&ctx, {}, &slept);
  EXPECT_TRUE(s.ok()) << s.error_message();
}

// The twin as a process: clasp-dxl-emulator --sim=ADDR --sim_session=ID prints its pty once
// synced; the real driver on that pty moves the session's simulated arm.
TEST(DxlTwin, TheEmulatorBinaryDrivesASimulatorSession) {
  sim::SimulatorServiceImpl simulator;
  GrpcServer sim_server(clasp::testing::TestServerOptions());
  sim_server.AddService(&simulator, "clasp.v1.SimulatorService");
  ASSERT_THAT(sim_server.Start(), IsOk());
  auto sim_stub = v1::SimulatorService::NewStub(sim_server.InProcessChannel());
  v1::ResetRequest reset;
  reset.mutable_spec();
  reset.set_episode_type(v1::EPISODE_TYPE_TASK);
  v1::ResetResponse reset_response;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(sim_stub->Reset(&ctx, reset, &reset_response).ok());
  }
  const std::string session = reset_response.session_id();

  const char* dir = std::getenv("CLASP_BIN_DIR");
  const std::string binary = std::string(dir != nullptr ? dir : "bin") + "/clasp-dxl-emulator";
  const std::string sim_flag = "--sim=127.0.0.1:" + std::to_string(sim_server.port());
  const std::string session_flag = "--sim_session=" + session;
  int out_pipe[2];
  ASSERT_EQ(::pipe(out_pipe), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::dup2(out_pipe[1], 1);
    ::close(out_pipe[0]);
    ::close(out_pipe[1]);
    ::execl(binary.c_str(), binary.c_str(), sim_flag.c_str(), session_flag.c_str(),
            "--time_constant_s=0.02", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::close(out_pipe[1]);
  std::string pty;
  char c;
  while (::read(out_pipe[0], &c, 1) == 1 && c != '\n') pty += c;
  ::close(out_pipe[0]);
  ASSERT_THAT(pty, ::testing::StartsWith("/dev/pts/"));

  DynamixelArmOptions arm_options;
  arm_options.device = pty;
  arm_options.bus.timeout_margin = absl::Milliseconds(50);
  arm_options.bus.max_attempts = 5;
  auto arm = DynamixelArm::Open(arm_options);
  ASSERT_THAT(arm, IsOk());
  ASSERT_THAT((*arm)->Connect(), IsOk());
  auto start = (*arm)->ReadState();
  ASSERT_THAT(start, IsOk());
  ArmGoal goal;
  goal.position_rad = start->position_rad;
  goal.position_rad[robot::kWaist] = 0.5;
  const absl::Time until = absl::Now() + absl::Seconds(2);
  while (absl::Now() < until) {
    ASSERT_THAT((*arm)->WriteGoal(goal), IsOk());
    ASSERT_THAT((*arm)->ReadState(), IsOk());
    absl::SleepFor(absl::Milliseconds(20));
  }
  v1::GetGroundTruthRequest gt_request;
  gt_request.set_session_id(session);
  v1::GetGroundTruthResponse gt;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(sim_stub->GetGroundTruth(&ctx, gt_request, &gt).ok());
  }
  ASSERT_EQ(gt.joint_state().position_rad_size(), 6);
  EXPECT_NEAR(gt.joint_state().position_rad(robot::kWaist), 0.5, 0.03);
  arm->reset();
  ::kill(pid, SIGTERM);
  int status = 0;
  ::waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  sim_server.Shutdown();
}

}  // namespace
}  // namespace clasp::controller
