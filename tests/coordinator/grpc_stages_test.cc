// The coordinator's gRPC stage clients against scripted in-process services: a simulated
// robot's zones come from its Reset answers (no GetGroundTruth on the capture path), and a
// controller stop on an unexpected contact is a failed motion that names the contact.

#include "services/coordinator/grpc/grpc_stages.h"
#include "tests/test_server_options.h"

#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <mutex>
#include <string>
#include <thread>

#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/simulator/grpc/simulator_service.h"
#include "tests/status_matchers.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

v1::Zone ZoneProto(const std::string& name, Category category, double x_m) {
  Zone z;
  z.name = name;
  z.category = category;
  z.center_B = Eigen::Vector2d(x_m, 0.30);
  z.size_m = Eigen::Vector2d(0.12, 0.12);
  return ToProtoZone(z);
}

// Answers Reset with a session and zones (the second Reset of a session with other zones),
// Render with a small frame, and counts GetGroundTruth calls.
class ScriptedSimulator final : public v1::SimulatorService::Service {
 public:
  grpc::Status Reset(grpc::ServerContext*, const v1::ResetRequest* request,
                     v1::ResetResponse* response) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++resets_;
    response->set_session_id(request->session_id().empty() ? "session-1" : request->session_id());
    if (resets_ == 1) {
      *response->add_zones() = ZoneProto("toys", Category::kToys, 0.15);
      *response->add_zones() = ZoneProto("blocks", Category::kBlocks, 0.30);
    } else {
      *response->add_zones() = ZoneProto("tools", Category::kTools, 0.45);
    }
    return grpc::Status::OK;
  }
  grpc::Status Render(grpc::ServerContext*, const v1::RenderRequest* request,
                      v1::RenderResponse* response) override {
    CameraModel camera;
    camera.intrinsics = IntrinsicsFromFov(request->width_px(), request->height_px(), 1.0);
    cv::Mat rgb(request->height_px(), request->width_px(), CV_8UC3, cv::Scalar(10, 20, 30));
    cv::Mat depth(request->height_px(), request->width_px(), CV_32FC1, cv::Scalar(0.5));
    absl::StatusOr<v1::Frame> frame = ToProtoFrame(rgb, depth, camera);
    if (!frame.ok()) return grpc::Status(grpc::StatusCode::INTERNAL, "frame");
    *response->mutable_frame() = *frame;
    return grpc::Status::OK;
  }
  grpc::Status GetGroundTruth(grpc::ServerContext*, const v1::GetGroundTruthRequest*,
                              v1::GetGroundTruthResponse*) override {
    ground_truth_calls_.fetch_add(1);
    return grpc::Status::OK;
  }
  std::atomic<int> ground_truth_calls_{0};

 private:
  std::mutex mu_;
  int resets_ = 0;
};

// ExecuteGrasp: OPEN starts and fails with a contact stop, the call ends ABORTED (what the
// controller does when its guard fires); Sleep is pre-empted by a Stop (ABORTED, no stop).
class ScriptedController final : public v1::ControllerService::Service {
 public:
  grpc::Status ExecuteGrasp(grpc::ServerContext*, const v1::ExecuteGraspRequest*,
                            grpc::ServerWriter<v1::ExecuteGraspEvent>* writer) override {
    v1::ExecuteGraspEvent started;
    started.set_phase(v1::PHASE_TRANSPORT);
    started.set_status(v1::PHASE_STATUS_STARTED);
    writer->Write(started);
    v1::ExecuteGraspEvent failed;
    failed.set_phase(v1::PHASE_TRANSPORT);
    failed.set_status(v1::PHASE_STATUS_FAILED);
    const std::string message =
        "unexpected contact: forearm_roll touched banana (id 3) with 4.2 N during TRANSPORT";
    failed.set_message(message);
    failed.mutable_stop()->set_reason(v1::STOP_REASON_UNEXPECTED_CONTACT);
    failed.mutable_stop()->set_phase(v1::PHASE_TRANSPORT);
    failed.mutable_stop()->mutable_contact()->set_link("forearm_roll");
    writer->Write(failed);
    return grpc::Status(grpc::StatusCode::ABORTED, message);
  }
  grpc::Status Sleep(grpc::ServerContext*, const v1::SleepRequest*, v1::SleepResponse*) override {
    return grpc::Status(grpc::StatusCode::ABORTED, "stopped during SLEEP");
  }
};

struct Rig {
  ScriptedSimulator simulator;
  ScriptedController controller;
  GrpcServer server{clasp::testing::TestServerOptions()};
  ServiceChannels channels;
  Rig() {
    server.AddService(&simulator, "clasp.v1.SimulatorService");
    server.AddService(&controller, "clasp.v1.ControllerService");
    EXPECT_THAT(server.Start(), IsOk());
    auto channel = server.InProcessChannel();
    channels = {channel, channel, channel, channel, channel};
  }
};

TEST(SimRobotStages, ZonesComeFromResetNotFromGroundTruth) {
  Rig rig;
  absl::StatusOr<SimSession> session = SimScenePreparer::CreateSession(rig.channels.simulator, 64);
  ASSERT_THAT(session, IsOk());
  EXPECT_EQ(session->id, "session-1");
  ASSERT_EQ(session->zones.size(), 2u);
  EXPECT_EQ(session->zones[1].name, "blocks");

  RobotStages stages = SimRobotStages("sim-0", *session, rig.channels, 64);
  for (int i = 0; i < 3; ++i) {
    absl::StatusOr<Frame> frame = stages.camera->Capture(absl::Now() + absl::Seconds(10), {});
    ASSERT_THAT(frame, IsOk());
    ASSERT_EQ(frame->zones.size(), 2u);
    EXPECT_EQ(frame->zones[0].name, "toys");
    EXPECT_EQ(frame->rgb.cols, 64);
    EXPECT_EQ(frame->image_id, absl::StrCat("session-1/frame-", i + 1));
  }
  // A task's scene: the zones of its Reset answer replace the old ones.
  v1::RobotSpec spec;
  spec.mutable_sim_random()->set_seed(7);
  ASSERT_THAT(stages.prepare(spec.SerializeAsString(), absl::Now() + absl::Seconds(10)), IsOk());
  absl::StatusOr<Frame> frame = stages.camera->Capture(absl::Now() + absl::Seconds(10), {});
  ASSERT_THAT(frame, IsOk());
  ASSERT_EQ(frame->zones.size(), 1u);
  EXPECT_EQ(frame->zones[0].name, "tools");
  // A spec without a scene resets nothing and keeps them.
  ASSERT_THAT(stages.prepare(v1::RobotSpec().SerializeAsString(), absl::Now() + absl::Seconds(10)),
              IsOk());
  EXPECT_EQ(stages.camera->Capture(absl::Now() + absl::Seconds(10), {})->zones.size(), 1u);
  EXPECT_THAT(stages.prepare("\xff\xff", absl::Now() + absl::Seconds(10)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scene setup")));
  EXPECT_EQ(rig.simulator.ground_truth_calls_.load(), 0);
}

TEST(GrpcController, AContactStopIsAFailedMotionThatNamesTheContact) {
  Rig rig;
  GrpcController controller(rig.channels.controller, "session-1");
  GraspDecision decision;
  CameraModel camera;
  camera.intrinsics = IntrinsicsFromFov(64, 64, 1.0);
  Zone zone;
  zone.name = "toys";
  int phases = 0;
  ExecutionCallbacks callbacks;
  callbacks.on_phase = [&](const PhaseReport& r) {
    ++phases;
    EXPECT_FALSE(r.ok);
    EXPECT_EQ(r.phase, MotionPhase::kTransport);
  };
  absl::StatusOr<ExecutionResult> result = controller.ExecuteGrasp(
      decision, camera, cv::Mat(), zone, {}, callbacks, absl::Now() + absl::Seconds(10), {});
  ASSERT_THAT(result, IsOk());
  EXPECT_FALSE(result->success);
  EXPECT_EQ(result->message,
            "unexpected contact: forearm_roll touched banana (id 3) with 4.2 N during TRANSPORT");
  EXPECT_EQ(phases, 1);
  // Pre-empted by a Stop (no MotionStop): still an error.
  EXPECT_THAT(controller.Sleep(absl::Now() + absl::Seconds(10), {}),
              StatusIs(absl::StatusCode::kAborted, HasSubstr("stopped during SLEEP")));
}

// A robot left idle past the simulator's idle timeout, while another client keeps creating
// sessions (which is when idle ones expire), still runs its next task: its SimSessionKeeper
// keeps the session alive. A session nobody keeps alive expires as before.
TEST(SimSessionKeeperTest, AnIdleRobotKeepsItsSessionWhileOthersComeAndGo) {
  sim::SessionOptions sessions;
  sessions.idle_timeout = absl::Milliseconds(600);
  sim::SimulatorServiceImpl simulator(sessions);
  GrpcServer server(clasp::testing::TestServerOptions());
  server.AddService(&simulator, "clasp.v1.SimulatorService");
  ASSERT_THAT(server.Start(), IsOk());
  const std::shared_ptr<grpc::Channel> channel = server.InProcessChannel();
  ServiceChannels channels{channel, channel, channel, channel, channel};

  absl::StatusOr<SimSession> robot_session = SimScenePreparer::CreateSession(channel, 64);
  ASSERT_THAT(robot_session, IsOk());
  absl::StatusOr<SimSession> abandoned = SimScenePreparer::CreateSession(channel, 64);
  ASSERT_THAT(abandoned, IsOk());
  RobotStages robot = SimRobotStages("sim-0", *robot_session, channels, 64);

  // Another client creates (and closes) a session every 100 ms for 2 s: > 3 idle timeouts.
  auto stub = v1::SimulatorService::NewStub(channel);
  for (int i = 0; i < 20; ++i) {
    absl::SleepFor(absl::Milliseconds(100));
    v1::ResetRequest reset;
    reset.mutable_random()->set_seed(i);
    v1::ResetResponse created;
    grpc::ClientContext ctx;
    ASSERT_TRUE(stub->Reset(&ctx, reset, &created).ok());
    v1::CloseSessionRequest close;
    close.set_session_id(created.session_id());
    v1::CloseSessionResponse closed;
    grpc::ClientContext close_ctx;
    ASSERT_TRUE(stub->CloseSession(&close_ctx, close, &closed).ok());
  }

  // The robot's next task: reset its world to the task's scene and capture.
  v1::RobotSpec spec;
  spec.mutable_sim_random()->set_seed(7);
  spec.mutable_sim_random()->set_num_objects(3);
  EXPECT_THAT(robot.prepare(spec.SerializeAsString(), absl::Now() + absl::Seconds(10)), IsOk());
  EXPECT_THAT(robot.camera->Capture(absl::Now() + absl::Seconds(10), CancelToken()), IsOk());
  // The abandoned session expired.
  v1::KeepAliveRequest keep;
  keep.set_session_id(abandoned->id);
  v1::KeepAliveResponse kept;
  grpc::ClientContext keep_ctx;
  EXPECT_EQ(stub->KeepAlive(&keep_ctx, keep, &kept).error_code(), grpc::StatusCode::NOT_FOUND);
  robot = RobotStages{};  // stops the keeper before the server goes
  server.Shutdown();
}

}  // namespace
// A remembered session re-attaches only to the simulator process that made it: a restarted
// simulator hands out "session-1" again, for a different world.
TEST(ReattachSimSessionTest, OnlyTheSameSimulatorProcesssSessionIsReattached) {
  const std::string file = absl::StrCat(::testing::TempDir(), "/reattach_", getpid(), ".session");
  std::remove(file.c_str());
  sim::SimulatorServiceImpl first;
  GrpcServer first_server{clasp::testing::TestServerOptions()};
  first_server.AddService(&first, "clasp.v1.SimulatorService");
  ASSERT_THAT(first_server.Start(), IsOk());
  const std::shared_ptr<grpc::Channel> first_channel = first_server.InProcessChannel();
  absl::StatusOr<std::optional<SimSession>> none = ReattachSimSession(first_channel, file);
  ASSERT_THAT(none, IsOk());
  EXPECT_FALSE(none->has_value());  // no file yet

  absl::StatusOr<SimSession> made = SimScenePreparer::CreateSession(first_channel, 64);
  ASSERT_THAT(made, IsOk());
  EXPECT_EQ(made->simulator_instance.size(), 16u);
  ASSERT_THAT(SaveSimSession(file, *made), IsOk());
  absl::StatusOr<std::optional<SimSession>> again = ReattachSimSession(first_channel, file);
  ASSERT_THAT(again, IsOk());
  ASSERT_TRUE(again->has_value());
  EXPECT_TRUE((*again)->reattached);
  EXPECT_EQ((*again)->id, made->id);
  EXPECT_EQ((*again)->zones.size(), made->zones.size());

  // Another simulator process with a session of the same id.
  sim::SimulatorServiceImpl second;
  GrpcServer second_server{clasp::testing::TestServerOptions()};
  second_server.AddService(&second, "clasp.v1.SimulatorService");
  ASSERT_THAT(second_server.Start(), IsOk());
  const std::shared_ptr<grpc::Channel> second_channel = second_server.InProcessChannel();
  absl::StatusOr<SimSession> other = SimScenePreparer::CreateSession(second_channel, 64);
  ASSERT_THAT(other, IsOk());
  ASSERT_EQ(other->id, made->id);
  absl::StatusOr<std::optional<SimSession>> refused = ReattachSimSession(second_channel, file);
  ASSERT_THAT(refused, IsOk());
  EXPECT_FALSE(refused->has_value());
  std::remove(file.c_str());
}

}  // namespace clasp::coordinator
