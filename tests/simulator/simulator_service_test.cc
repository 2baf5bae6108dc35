// SimulatorService over a real gRPC server on a free localhost port: reset, an 80-step
// stream, renders at 128 and 512, independent sessions, and error codes for bad requests.

#include <algorithm>
#include <cmath>
#include <thread>

#include "clasp/v1/simulator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/robot/wx250s.h"
#include "services/simulator/grpc/simulator_service.h"
#include "tests/test_server_options.h"

namespace clasp::sim {
namespace {

using ::testing::HasSubstr;

class SimulatorServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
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
    // Unspecified encodings are raw: RGB8 colour, FLOAT32 depth.
    EXPECT_EQ(resp.frame().rgb().encoding(), v1::IMAGE_ENCODING_RGB8);
    EXPECT_EQ(resp.frame().rgb().data().size(), static_cast<size_t>(px) * px * 3);
    EXPECT_EQ(resp.frame().depth().encoding(), v1::IMAGE_ENCODING_FLOAT32);
    EXPECT_GT(resp.server_compute_s(), 0.0);
    EXPECT_LT(resp.server_compute_s(), 10.0);
    EXPECT_EQ(resp.frame().depth().data().size(), static_cast<size_t>(px) * px * 4);
    EXPECT_EQ(resp.frame().instance_ids().data().size(), static_cast<size_t>(px) * px * 4);
    EXPECT_EQ(resp.frame().camera().intrinsics().width_px(), px);
  }
}

// A client that asks for PNG (remote clients, artifacts) gets PNG with the same pixels; an
// encoding an image kind cannot use is refused naming the field.
TEST_F(SimulatorServiceTest, RendersTheEncodingsAClientAsksFor) {
  const std::string session = Reset(6);
  auto render = [&](v1::ImageEncoding rgb, v1::ImageEncoding depth, v1::RenderResponse* resp) {
    grpc::ClientContext ctx;
    v1::RenderRequest req;
    req.set_session_id(session);
    req.set_width_px(64);
    req.set_height_px(48);
    req.set_rgb_encoding(rgb);
    req.set_depth_encoding(depth);
    return stub_->Render(&ctx, req, resp);
  };
  v1::RenderResponse raw, png, jpeg, mm;
  ASSERT_TRUE(render(v1::IMAGE_ENCODING_UNSPECIFIED, v1::IMAGE_ENCODING_UNSPECIFIED, &raw).ok());
  ASSERT_TRUE(render(v1::IMAGE_ENCODING_PNG, v1::IMAGE_ENCODING_PNG, &png).ok());
  ASSERT_TRUE(render(v1::IMAGE_ENCODING_JPEG, v1::IMAGE_ENCODING_UINT16, &mm).ok());
  EXPECT_EQ(png.frame().rgb().encoding(), v1::IMAGE_ENCODING_PNG);
  EXPECT_EQ(png.frame().depth().encoding(), v1::IMAGE_ENCODING_PNG);
  EXPECT_EQ(mm.frame().rgb().encoding(), v1::IMAGE_ENCODING_JPEG);
  EXPECT_EQ(mm.frame().depth().encoding(), v1::IMAGE_ENCODING_UINT16);
  EXPECT_EQ(mm.frame().depth().data().size(), 64u * 48u * 2u);
  // PNG is lossless: the same pixels as the raw frame, in fewer bytes.
  const absl::StatusOr<Scene> a = FromProtoFrame(raw.frame(), "raw");
  const absl::StatusOr<Scene> b = FromProtoFrame(png.frame(), "png");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(cv::norm(a->rgb, b->rgb, cv::NORM_INF), 0.0);
  EXPECT_LT(png.frame().rgb().data().size(), raw.frame().rgb().data().size());
  // Depth through millimetres: within half a millimetre where valid.
  double worst_m = 0.0;
  for (int r = 0; r < a->depth.rows; ++r) {
    for (int c = 0; c < a->depth.cols; ++c) {
      const float x = a->depth.at<float>(r, c), y = b->depth.at<float>(r, c);
      if (std::isfinite(x)) worst_m = std::max(worst_m, std::abs(double{x} - y));
    }
  }
  EXPECT_LE(worst_m, 0.0005 + 1e-6);  // rounding to the millimetre, plus float error

  v1::RenderResponse out;
  grpc::Status s = render(v1::IMAGE_ENCODING_FLOAT32, v1::IMAGE_ENCODING_UNSPECIFIED, &out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("rgb_encoding"));
  s = render(v1::IMAGE_ENCODING_UNSPECIFIED, v1::IMAGE_ENCODING_JPEG, &out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("depth_encoding"));
  s = render(v1::IMAGE_ENCODING_UNSPECIFIED, static_cast<v1::ImageEncoding>(42), &out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("depth_encoding"));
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
