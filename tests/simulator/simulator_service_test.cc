// SimulatorService over a real gRPC server on a free localhost port: reset, an 80-step
// stream, renders at 128 and 512, independent sessions, and error codes for bad requests.

#include <cmath>
#include <thread>

#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/common/robot/wx250s.h"
#include "services/simulator/grpc/simulator_service.h"

namespace clasp::sim {
namespace {

using ::testing::HasSubstr;

class SimulatorServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<GrpcServer>(ServerOptions{"127.0.0.1", 0, absl::Seconds(1)});
    server_->AddService(&service_, "clasp.v1.SimulatorService");
    ASSERT_TRUE(server_->Start().ok());
    stub_ = v1::SimulatorService::NewStub(MakeChannel(server_->address()));
  }

  std::string Reset(int64_t seed, v1::EpisodeType episode = v1::EPISODE_TYPE_GRASP) {
    grpc::ClientContext ctx;
    v1::ResetRequest req;
    req.mutable_random()->set_seed(seed);
    req.mutable_random()->set_num_objects(4);
    req.set_episode_type(episode);
    v1::ResetResponse resp;
    const grpc::Status s = stub_->Reset(&ctx, req, &resp);
    EXPECT_TRUE(s.ok()) << s.error_message();
    EXPECT_EQ(resp.objects_size(), 4);
    EXPECT_EQ(resp.zones_size(), 3);
    return resp.session_id();
  }

  v1::StepRequest SleepStep(const std::string& session) {
    v1::StepRequest req;
    req.set_session_id(session);
    const robot::JointVector q = robot::Wx250s().sleep_pose_rad;
    for (int i = 0; i < robot::kNumArmJoints; ++i) req.mutable_command()->add_position_rad(q[i]);
    return req;
  }

  v1::GetGroundTruthResponse Truth(const std::string& session) {
    grpc::ClientContext ctx;
    v1::GetGroundTruthRequest req;
    req.set_session_id(session);
    v1::GetGroundTruthResponse resp;
    EXPECT_TRUE(stub_->GetGroundTruth(&ctx, req, &resp).ok());
    return resp;
  }

  SimulatorServiceImpl service_;
  std::unique_ptr<GrpcServer> server_;
  std::unique_ptr<v1::SimulatorService::Stub> stub_;
};

TEST_F(SimulatorServiceTest, StreamsEightyControlStepsThenTheBudgetEnds) {
  const std::string session = Reset(5);
  grpc::ClientContext ctx;
  auto stream = stub_->StreamSteps(&ctx);
  v1::StepResponse resp;
  for (int i = 1; i <= 80; ++i) {
    ASSERT_TRUE(stream->Write(SleepStep(session)));
    ASSERT_TRUE(stream->Read(&resp)) << "step " << i;
    EXPECT_EQ(resp.step_index(), i);
    EXPECT_EQ(resp.steps_remaining(), 80 - i);
  }
  EXPECT_NEAR(resp.sim_time_s(), 80 * 0.2, 1e-6);
  EXPECT_EQ(resp.joint_state().position_rad_size(), 6);
  // The 81st step is refused and ends the stream with the reason.
  ASSERT_TRUE(stream->Write(SleepStep(session)));
  EXPECT_FALSE(stream->Read(&resp));
  const grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_THAT(s.error_message(), HasSubstr("budget"));
}

TEST_F(SimulatorServiceTest, RendersAt128And512WithDepthAndIds) {
  const std::string session = Reset(6);
  for (int px : {128, 512}) {
    grpc::ClientContext ctx;
    v1::RenderRequest req;
    req.set_session_id(session);
    req.set_width_px(px);
    req.set_height_px(px);
    req.set_include_instance_ids(true);
    v1::RenderResponse resp;
    ASSERT_TRUE(stub_->Render(&ctx, req, &resp).ok());
    EXPECT_EQ(resp.frame().rgb().width_px(), px);
    EXPECT_EQ(resp.frame().rgb().encoding(), v1::IMAGE_ENCODING_PNG);
    EXPECT_EQ(resp.frame().depth().encoding(), v1::IMAGE_ENCODING_FLOAT32);
    EXPECT_EQ(resp.frame().depth().data().size(), static_cast<size_t>(px) * px * 4);
    EXPECT_EQ(resp.frame().instance_ids().data().size(), static_cast<size_t>(px) * px * 4);
    EXPECT_EQ(resp.frame().camera().intrinsics().width_px(), px);
  }
}

TEST_F(SimulatorServiceTest, ConcurrentSessionsDoNotInterfere) {
  const std::string a = Reset(7);
  const std::string b = Reset(7);
  ASSERT_NE(a, b);
  const v1::GetGroundTruthResponse b_before = Truth(b);
  // Step A on two threads' worth of traffic while B stays untouched.
  std::thread stepper([&] {
    for (int i = 0; i < 20; ++i) {
      grpc::ClientContext ctx;
      v1::StepResponse resp;
      EXPECT_TRUE(stub_->Step(&ctx, SleepStep(a), &resp).ok());
    }
  });
  for (int i = 0; i < 10; ++i) Truth(b);
  stepper.join();
  const v1::GetGroundTruthResponse a_after = Truth(a);
  const v1::GetGroundTruthResponse b_after = Truth(b);
  EXPECT_EQ(a_after.step_index(), 20);
  EXPECT_EQ(b_after.step_index(), 0);
  ASSERT_EQ(b_after.objects_size(), b_before.objects_size());
  for (int i = 0; i < b_after.objects_size(); ++i) {
    EXPECT_EQ(b_after.objects(i).x_base_object().position_m().x(),
              b_before.objects(i).x_base_object().position_m().x());
  }
}

TEST_F(SimulatorServiceTest, BadRequestsNameTheFieldAndChangeNothing) {
  const std::string session = Reset(8);
  {
    v1::StepRequest req = SleepStep(session);
    req.mutable_command()->set_position_rad(2, std::nan(""));
    grpc::ClientContext ctx;
    v1::StepResponse resp;
    const grpc::Status s = stub_->Step(&ctx, req, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("command.position_rad[2]"));
  }
  {
    v1::StepRequest req = SleepStep(session);
    req.mutable_command()->set_position_rad(1, 3.0);  // beyond the shoulder's 114 degrees
    grpc::ClientContext ctx;
    v1::StepResponse resp;
    EXPECT_NE(stub_->Step(&ctx, req, &resp).error_code(), grpc::StatusCode::OK);
  }
  EXPECT_EQ(Truth(session).step_index(), 0);  // nothing was stepped
  {
    grpc::ClientContext ctx;
    v1::RenderRequest req;
    req.set_session_id(session);
    req.set_width_px(5000);
    v1::RenderResponse resp;
    const grpc::Status s = stub_->Render(&ctx, req, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("4096"));
  }
  {
    grpc::ClientContext ctx;
    v1::GetGroundTruthRequest req;
    req.set_session_id("no-such-session");
    v1::GetGroundTruthResponse resp;
    EXPECT_EQ(stub_->GetGroundTruth(&ctx, req, &resp).error_code(), grpc::StatusCode::NOT_FOUND);
  }
  {
    grpc::ClientContext ctx;
    v1::ResetRequest req;
    req.set_session_id(session);
    req.mutable_spec()->add_objects()->set_label("unicorn");
    v1::ResetResponse resp;
    const grpc::Status s = stub_->Reset(&ctx, req, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("unicorn"));
    // The session keeps its previous scene.
    EXPECT_EQ(Truth(session).objects_size(), 4);
  }
  {
    grpc::ClientContext ctx;
    v1::ResetRequest req;
    req.mutable_random()->set_seed(1);
    req.mutable_camera()->set_tilt_rad(0.5);
    v1::ResetResponse resp;
    const grpc::Status s = stub_->Reset(&ctx, req, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("camera.tilt_rad"));
  }
}

TEST_F(SimulatorServiceTest, TaskEpisodesHaveNoStepBudget) {
  const std::string session = Reset(9, v1::EPISODE_TYPE_TASK);
  grpc::ClientContext ctx;
  auto stream = stub_->StreamSteps(&ctx);
  v1::StepResponse resp;
  for (int i = 0; i < 130; ++i) {
    ASSERT_TRUE(stream->Write(SleepStep(session)));
    ASSERT_TRUE(stream->Read(&resp)) << "step " << i + 1;
  }
  EXPECT_EQ(resp.step_index(), 130);
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

}  // namespace
}  // namespace clasp::sim
