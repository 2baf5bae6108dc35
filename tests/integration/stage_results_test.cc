// Issue 18: stage responses carry results, not inputs, and every stage reports its own compute
// time. Served in-process over a real localhost gRPC server: Perceive and StreamPerceive
// answer without the frame unless include_frame asks for it; Render, Perceive,
// StreamPerceive, Reason, Judge and the controller's calls set server_compute_s.
#include <chrono>
#include <memory>
#include <string>

#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/judger.grpc.pb.h"
#include "clasp/v1/perception.grpc.pb.h"
#include "clasp/v1/reasoner.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/judger/grpc/judger_service.h"
#include "services/perception/grpc/perception_service.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "services/simulator/grpc/simulator_service.h"
#include "tests/test_server_options.h"
#include "tools/in_process_stack.h"

namespace clasp {
namespace {

// A compute time a 128-pixel stage call must report: positive, and below a generous bound.
constexpr double kMaxComputeS = 10.0;

// Every stage service on one loopback server (tools/in_process_stack.h), an untrained
// perceiver: these tests send their own scenes.
std::unique_ptr<InProcessStack> StartStages() {
  InProcessStackOptions options;
  options.server = clasp::testing::TestServerOptions();
  absl::StatusOr<std::unique_ptr<InProcessStack>> stack = InProcessStack::Start(std::move(options));
  EXPECT_TRUE(stack.ok()) << stack.status();
  return stack.ok() ? *std::move(stack) : nullptr;
}

class StageResultsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto channel = MakeChannel(stack_->server().address());
    sim_ = v1::SimulatorService::NewStub(channel);
    per_ = v1::PerceptionService::NewStub(channel);
    rea_ = v1::ReasonerService::NewStub(channel);
    jud_ = v1::JudgerService::NewStub(channel);
    ctl_ = v1::ControllerService::NewStub(channel);
    v1::ResetRequest reset;
    reset.mutable_random()->set_seed(3);
    reset.mutable_random()->set_num_objects(3);
    reset.mutable_camera()->set_width_px(128);
    reset.mutable_camera()->set_height_px(128);
    v1::ResetResponse session;
    grpc::ClientContext ctx;
    ASSERT_TRUE(sim_->Reset(&ctx, reset, &session).ok());
    session_ = session.session_id();
    v1::RenderRequest render;
    render.set_session_id(session_);
    v1::RenderResponse rendered;
    grpc::ClientContext rctx;
    ASSERT_TRUE(sim_->Render(&rctx, render, &rendered).ok());
    EXPECT_GT(rendered.server_compute_s(), 0.0);
    EXPECT_LT(rendered.server_compute_s(), kMaxComputeS);
    frame_ = rendered.frame();
  }

  v1::PerceiveResponse Perceive(bool include_frame) {
    v1::PerceiveRequest req;
    *req.mutable_frame() = frame_;
    req.set_include_frame(include_frame);
    v1::PerceiveResponse resp;
    grpc::ClientContext ctx;
    const grpc::Status s = per_->Perceive(&ctx, req, &resp);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return resp;
  }

  std::unique_ptr<InProcessStack> stack_ = StartStages();
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  std::unique_ptr<v1::PerceptionService::Stub> per_;
  std::unique_ptr<v1::ReasonerService::Stub> rea_;
  std::unique_ptr<v1::JudgerService::Stub> jud_;
  std::unique_ptr<v1::ControllerService::Stub> ctl_;
  std::string session_;
  v1::Frame frame_;
};

TEST_F(StageResultsTest, PerceiveReturnsTheFrameOnlyWhenAsked) {
  const v1::PerceiveResponse results = Perceive(false);
  EXPECT_FALSE(results.scene().has_frame());
  ASSERT_GT(results.scene().objects_size(), 0);
  EXPECT_EQ(results.scene().objects(0).mask().size_size(), 2);  // masks still come back
  EXPECT_GT(results.server_compute_s(), 0.0);
  EXPECT_LT(results.server_compute_s(), kMaxComputeS);

  const v1::PerceiveResponse with_frame = Perceive(true);
  ASSERT_TRUE(with_frame.scene().has_frame());
  EXPECT_EQ(with_frame.scene().frame().rgb().encoding(), v1::IMAGE_ENCODING_RGB8);
  EXPECT_EQ(with_frame.scene().frame().rgb().data(), frame_.rgb().data());
  EXPECT_EQ(with_frame.scene().frame().depth().data().size(), frame_.depth().data().size());
  EXPECT_EQ(with_frame.scene().objects_size(), results.scene().objects_size());
  // The answer without the frame is a small fraction of the one with it.
  EXPECT_LT(results.ByteSizeLong() * 4, with_frame.ByteSizeLong());
}

TEST_F(StageResultsTest, StreamPerceiveAnswersEveryFrameWithResultsAndComputeTime) {
  grpc::ClientContext ctx;
  auto stream = per_->StreamPerceive(&ctx);
  v1::PerceiveRequest req;
  *req.mutable_frame() = frame_;
  for (int i = 0; i < 3; ++i) {
    req.set_include_frame(i == 2);
    ASSERT_TRUE(stream->Write(req));
    v1::PerceiveResponse resp;
    ASSERT_TRUE(stream->Read(&resp));
    EXPECT_EQ(resp.scene().has_frame(), i == 2) << "frame " << i;
    EXPECT_GT(resp.scene().objects_size(), 0);
    EXPECT_GT(resp.server_compute_s(), 0.0);
    EXPECT_LT(resp.server_compute_s(), kMaxComputeS);
  }
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

TEST_F(StageResultsTest, ReasonJudgeAndControllerReportTheirComputeTime) {
  v1::Scene scene = Perceive(false).scene();
  ASSERT_GT(scene.objects_size(), 0);
  *scene.mutable_frame() = frame_;  // the client attaches the frame it holds
  v1::ReasonRequest reason;
  *reason.mutable_scene() = scene;
  reason.set_target_id(scene.objects(0).id());
  v1::ReasonResponse decided;
  {
    grpc::ClientContext ctx;
    const grpc::Status s = rea_->Reason(&ctx, reason, &decided);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  EXPECT_GT(decided.server_compute_s(), 0.0);
  EXPECT_LT(decided.server_compute_s(), kMaxComputeS);

  v1::JudgeRequest judge;
  *judge.mutable_before() = scene;
  *judge.mutable_after() = scene;
  *judge.mutable_decision() = decided.decision();
  v1::JudgeResponse judged;
  {
    grpc::ClientContext ctx;
    const grpc::Status s = jud_->Judge(&ctx, judge, &judged);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  EXPECT_GT(judged.server_compute_s(), 0.0);
  EXPECT_LT(judged.server_compute_s(), kMaxComputeS);

  v1::GetJointStateRequest state_req;
  state_req.set_sim_session_id(session_);
  v1::GetJointStateResponse state;
  {
    grpc::ClientContext ctx;
    const grpc::Status s = ctl_->GetJointState(&ctx, state_req, &state);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  EXPECT_GT(state.server_compute_s(), 0.0);
  EXPECT_LT(state.server_compute_s(), kMaxComputeS);
  v1::MoveToRequest move;
  move.set_sim_session_id(session_);
  *move.mutable_joints()->mutable_position_rad() = state.joint_state().position_rad();
  v1::MoveToResponse moved;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    const grpc::Status s = ctl_->MoveTo(&ctx, move, &moved);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  EXPECT_GT(moved.server_compute_s(), 0.0);
  EXPECT_LT(moved.server_compute_s(), 30.0);
}

}  // namespace
}  // namespace clasp
