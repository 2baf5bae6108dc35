// Issue 11: the coordinator's judger client sends the controller's execution outcome with the
// request (JudgeRequest.execution_outcome), the judger service judges with it and echoes it in
// the judgement; an outcome this build does not know is INVALID_ARGUMENT naming the field.
// Served in-process on 127.0.0.1 at a free port.

#include <memory>

#include "clasp/v1/judger.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpcpp/create_channel.h"
#include "grpcpp/security/credentials.h"
#include "grpcpp/security/server_credentials.h"
#include "grpcpp/server_builder.h"
#include "gtest/gtest.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/judger/grpc/judger_service.h"
#include "tests/reasoner/synthetic_scene.h"

namespace clasp {
namespace {

using ::clasp::testing::SceneBuilder;
using ::clasp::testing::SyntheticObject;
using ::testing::HasSubstr;
using ::testing::StartsWith;

SyntheticObject Banana(Eigen::Vector2d c, double yaw) {
  SyntheticObject o;
  o.cls = ObjectClass::kBanana;
  o.footprint_B = testing::Transform(testing::EllipseFootprint(0.16, 0.035), c, yaw);
  o.height_m = 0.03;
  o.colour_rgb = {230, 210, 40};
  return o;
}

Scene MakeScene(const Eigen::Vector2d& banana, double yaw) {
  SceneBuilder b;
  b.Add(Banana(banana, yaw));
  b.AddZone(Category::kToys, {0.18, 0.20}, {0.12, 0.12});
  return b.Build();
}

GraspDecision GraspAcross(const Scene& s, double offset_m) {
  const auto px = [&](double x, double y) {
    return *ProjectToPixel(s.camera.intrinsics,
                           s.camera.X_BC.inverse() * Eigen::Vector3d(x, y, 0.03));
  };
  GraspDecision d;
  d.target_id = 1;
  d.target_class = ObjectClass::kBanana;
  d.grasp.p1_px = px(0.3 + offset_m, -0.017);
  d.grasp.p2_px = px(0.3 + offset_m, 0.017);
  d.width_m = 0.034;
  d.category = Category::kToys;
  d.zone = "toys";
  return d;
}

class JudgerOutcomeWireTest : public ::testing::Test {
 protected:
  void SetUp() override {
    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port_);
    builder.RegisterService(&service_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    ASSERT_GT(port_, 0);
    channel_ =
        grpc::CreateChannel(absl::StrCat("127.0.0.1:", port_), grpc::InsecureChannelCredentials());
  }
  void TearDown() override { server_->Shutdown(); }

  judger::JudgerServiceImpl service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::shared_ptr<grpc::Channel> channel_;
};

TEST_F(JudgerOutcomeWireTest, TheClientSendsTheOutcomeAndTheJudgementKeepsIt) {
  const Scene before = MakeScene({0.3, 0.0}, 0.0);
  const Scene after = MakeScene({0.27, 0.01}, 0.35);  // dropped on the way, turned
  coordinator::GrpcJudger judger(channel_);
  coordinator::ExecutionEvidence execution;
  execution.final_finger_opening_m = 0.0;
  execution.outcome = ExecutionOutcome::kSlippedInTransport;
  execution.message = "PHASE_TRANSPORT: slipped: the object fell out";
  absl::StatusOr<Judgement> j =
      judger.JudgeExecution(before, after, GraspAcross(before, 0.03), execution, before.zones,
                            absl::Now() + absl::Seconds(20), coordinator::CancelToken());
  ASSERT_TRUE(j.ok()) << j.status();
  EXPECT_EQ(j->verdict, Verdict::kAdjustmentNeeded);
  EXPECT_EQ(j->execution_outcome, ExecutionOutcome::kSlippedInTransport);
  EXPECT_THAT(j->rationale, StartsWith("execution outcome: slipped in transport (PHASE_TRANSPORT"));
  EXPECT_THAT(j->rationale, HasSubstr("it slipped out of the jaws during transport"));
  EXPECT_GT(j->correction.shift_m.norm(), 0.019);  // toward the centre of mass, 3 cm away

  // The old entry point carries no outcome: none is claimed.
  absl::StatusOr<Judgement> plain =
      judger.Judge(before, after, GraspAcross(before, 0.03), 0.0, before.zones,
                   absl::Now() + absl::Seconds(20), coordinator::CancelToken());
  ASSERT_TRUE(plain.ok()) << plain.status();
  EXPECT_EQ(plain->execution_outcome, ExecutionOutcome::kUnspecified);
  EXPECT_THAT(plain->rationale, ::testing::Not(HasSubstr("execution outcome")));
}

TEST_F(JudgerOutcomeWireTest, AnUnknownOutcomeIsInvalidArgument) {
  const Scene before = MakeScene({0.3, 0.0}, 0.0);
  v1::JudgeRequest req;
  ASSERT_TRUE(ToProtoScene(before).ok());
  *req.mutable_before() = *ToProtoScene(before);
  *req.mutable_after() = *ToProtoScene(before);
  *req.mutable_decision() = ToProtoDecision(GraspAcross(before, 0.0));
  req.set_execution_outcome(static_cast<v1::ExecutionOutcome>(42));
  auto stub = v1::JudgerService::NewStub(channel_);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  v1::JudgeResponse resp;
  const grpc::Status s = stub->Judge(&ctx, req, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("execution_outcome: unknown outcome 42"));
}

// The coordinator's name for a motion's outcome is the controller's when it reports one.
TEST(ExecutionOutcomeNameTest, TakesTheControllersOutcome) {
  coordinator::ExecutionResult r;
  r.success = true;
  r.final_finger_opening_m = 0.02;
  r.outcome = ExecutionOutcome::kSlippedInTransport;
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(r), "slipped_in_transport");
  r.outcome = ExecutionOutcome::kSlippedInLift;
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(r), "slipped_in_lift");
  r.outcome = ExecutionOutcome::kReleaseBlocked;
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(r), "release_blocked");
  r.outcome = ExecutionOutcome::kCompleted;
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(r), "completed");
  // A failed motion is never "completed", whatever a controller says.
  r.success = false;
  r.message = "unexpected contact: forearm_roll touched banana (id 3) with 4.2 N during LIFT";
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(r), "motion_stopped");
  r.outcome = ExecutionOutcome::kMotionStopped;
  r.message.clear();
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(r), "motion_stopped");
  // The label round-trips (the loop passes the attempt's label on to the judger).
  for (int v = 1; v <= kMaxExecutionOutcome; ++v) {
    const auto o = static_cast<ExecutionOutcome>(v);
    EXPECT_EQ(ExecutionOutcomeFromLabel(ExecutionOutcomeLabel(o)), o);
  }
  EXPECT_EQ(ExecutionOutcomeFromLabel("motion_exploded"), ExecutionOutcome::kUnspecified);
}

}  // namespace
}  // namespace clasp
