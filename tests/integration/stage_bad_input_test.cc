// Issue 19: bad input at the stage services' edges. A table of malformed requests for the
// simulator, controller, perception, reasoner and judger (served in-process, over a real
// localhost gRPC server): every one gets INVALID_ARGUMENT or NOT_FOUND naming the field, with
// a short message, within 1 s, never UNKNOWN. (The coordinator's table is
// tests/coordinator/bad_input_test.cc.)
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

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

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// Every stage service on one loopback server (tools/in_process_stack.h), an untrained
// perceiver: these tests send their own scenes.
std::unique_ptr<InProcessStack> StartStages() {
  InProcessStackOptions options;
  options.server = clasp::testing::TestServerOptions();
  absl::StatusOr<std::unique_ptr<InProcessStack>> stack = InProcessStack::Start(std::move(options));
  EXPECT_TRUE(stack.ok()) << stack.status();
  return stack.ok() ? *std::move(stack) : nullptr;
}

struct BadCase {
  std::string name;
  std::string field;  // the message must name it
  std::function<grpc::Status(grpc::ClientContext&)> call;
};

TEST(StageBadInputTest, EveryMalformedRequestIsRefusedNamingTheField) {
  const std::unique_ptr<InProcessStack> stack = StartStages();
  // Over the network, as a client sees it (message size limits included).
  auto channel = grpc::CreateChannel(stack->server().address(), grpc::InsecureChannelCredentials());
  auto sim = v1::SimulatorService::NewStub(channel);
  auto ctl = v1::ControllerService::NewStub(channel);
  auto per = v1::PerceptionService::NewStub(channel);
  auto rea = v1::ReasonerService::NewStub(channel);
  auto jud = v1::JudgerService::NewStub(channel);

  // A valid session, frame and scene to spoil one field at a time.
  v1::ResetRequest reset;
  reset.mutable_random()->set_seed(3);
  reset.mutable_random()->set_num_objects(3);
  reset.mutable_camera()->set_width_px(128);
  reset.mutable_camera()->set_height_px(128);
  v1::ResetResponse session;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(sim->Reset(&ctx, reset, &session).ok());
  }
  v1::RenderRequest render;
  render.set_session_id(session.session_id());
  render.set_include_instance_ids(true);
  v1::RenderResponse rendered;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(sim->Render(&ctx, render, &rendered).ok());
  }
  v1::PerceiveRequest perceive;
  *perceive.mutable_frame() = rendered.frame();
  perceive.set_include_frame(true);  // the scene handed to the reasoner needs its frame
  v1::PerceiveResponse perceived;
  {
    grpc::ClientContext ctx;
    const grpc::Status s = per->Perceive(&ctx, perceive, &perceived);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  ASSERT_GT(perceived.scene().objects_size(), 0);
  const v1::Scene& scene = perceived.scene();
  v1::ReasonRequest reason;
  *reason.mutable_scene() = scene;
  reason.set_target_id(scene.objects(0).id());
  v1::ReasonResponse decided;
  {
    grpc::ClientContext ctx;
    const grpc::Status s = rea->Reason(&ctx, reason, &decided);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  const v1::GraspDecision& decision = decided.decision();
  const std::string huge(10 << 20, 'x');

  std::vector<BadCase> cases;
  auto add = [&](std::string name, std::string field,
                 std::function<grpc::Status(grpc::ClientContext&)> call) {
    cases.push_back({std::move(name), std::move(field), std::move(call)});
  };

  // Simulator.
  add("Reset: 10 MB session id", "session_id", [&](grpc::ClientContext& ctx) {
    v1::ResetRequest r = reset;
    r.set_session_id(huge);
    v1::ResetResponse out;
    return sim->Reset(&ctx, r, &out);
  });
  add("Step: NaN goal", "position_rad", [&](grpc::ClientContext& ctx) {
    v1::StepRequest r;
    r.set_session_id(session.session_id());
    for (int i = 0; i < 6; ++i) r.mutable_command()->add_position_rad(i == 2 ? kNaN : 0.0);
    v1::StepResponse out;
    return sim->Step(&ctx, r, &out);
  });
  add("Step: unknown gripper mode", "gripper", [&](grpc::ClientContext& ctx) {
    v1::StepRequest r;
    r.set_session_id(session.session_id());
    for (int i = 0; i < 6; ++i) r.mutable_command()->add_position_rad(0.0);
    r.mutable_command()->set_gripper(static_cast<v1::GripperMode>(99));
    v1::StepResponse out;
    return sim->Step(&ctx, r, &out);
  });
  add("Render: 4096x4096 does not fit a message", "width_px", [&](grpc::ClientContext& ctx) {
    v1::RenderRequest r = render;
    r.set_width_px(4096);
    r.set_height_px(4096);
    v1::RenderResponse out;
    return sim->Render(&ctx, r, &out);
  });
  add("KeepAlive: unknown session", "session_id", [&](grpc::ClientContext& ctx) {
    v1::KeepAliveRequest r;
    r.set_session_id(huge);
    v1::KeepAliveResponse out;
    return sim->KeepAlive(&ctx, r, &out);
  });
  // Controller.
  add("MoveTo: NaN joint", "joints.position_rad", [&](grpc::ClientContext& ctx) {
    v1::MoveToRequest r;
    r.set_sim_session_id(session.session_id());
    for (int i = 0; i < 6; ++i) r.mutable_joints()->add_position_rad(i == 1 ? kInf : 0.0);
    v1::MoveToResponse out;
    return ctl->MoveTo(&ctx, r, &out);
  });
  add("GetJointState: 10 MB session id", "sim_session_id", [&](grpc::ClientContext& ctx) {
    v1::GetJointStateRequest r;
    r.set_sim_session_id(huge);
    v1::GetJointStateResponse out;
    return ctl->GetJointState(&ctx, r, &out);
  });
  // Perception.
  add("Perceive: no frame", "frame", [&](grpc::ClientContext& ctx) {
    v1::PerceiveRequest r;
    v1::PerceiveResponse out;
    return per->Perceive(&ctx, r, &out);
  });
  add("Perceive: unknown backend", "backend", [&](grpc::ClientContext& ctx) {
    v1::PerceiveRequest r = perceive;
    r.set_backend(static_cast<v1::PerceptionBackend>(99));
    v1::PerceiveResponse out;
    return per->Perceive(&ctx, r, &out);
  });
  add("Perceive: oracle id 2^31-1", "oracle_labels", [&](grpc::ClientContext& ctx) {
    v1::PerceiveRequest r = perceive;
    r.set_backend(v1::PERCEPTION_BACKEND_ORACLE);
    (*r.mutable_oracle_labels())[2147483647] = "hammer";
    v1::PerceiveResponse out;
    return per->Perceive(&ctx, r, &out);
  });
  // Reasoner.
  add("Reason: no scene", "scene", [&](grpc::ClientContext& ctx) {
    v1::ReasonRequest r;
    v1::ReasonResponse out;
    return rea->Reason(&ctx, r, &out);
  });
  add("Reason: unknown backend", "backend", [&](grpc::ClientContext& ctx) {
    v1::ReasonRequest r;
    *r.mutable_scene() = scene;
    r.set_target_id(scene.objects(0).id());
    r.set_backend(static_cast<v1::ReasonerBackend>(99));
    v1::ReasonResponse out;
    return rea->Reason(&ctx, r, &out);
  });
  add("Reason: NaN in a feedback correction", "memory[0].judgement.correction",
      [&](grpc::ClientContext& ctx) {
        v1::ReasonRequest r;
        *r.mutable_scene() = scene;
        r.set_target_id(scene.objects(0).id());
        v1::FeedbackEntry* e = r.add_memory();
        *e->mutable_decision() = decision;
        e->mutable_judgement()->set_verdict(v1::VERDICT_ADJUSTMENT_NEEDED);
        e->mutable_judgement()->mutable_correction()->mutable_shift_px()->set_x(kNaN);
        v1::ReasonResponse out;
        return rea->Reason(&ctx, r, &out);
      });
  // Judger.
  for (double opening : {kNaN, kInf, -1.0}) {
    add("Judge: final_opening_m " + std::to_string(opening), "final_opening_m",
        [&, opening](grpc::ClientContext& ctx) {
          v1::JudgeRequest r;
          *r.mutable_before() = scene;
          *r.mutable_after() = scene;
          *r.mutable_decision() = decision;
          r.set_final_opening_m(opening);
          v1::JudgeResponse out;
          return jud->Judge(&ctx, r, &out);
        });
  }
  add("Judge: no before", "before", [&](grpc::ClientContext& ctx) {
    v1::JudgeRequest r;
    *r.mutable_after() = scene;
    v1::JudgeResponse out;
    return jud->Judge(&ctx, r, &out);
  });

  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.name);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    const auto t0 = std::chrono::steady_clock::now();
    const grpc::Status s = c.call(ctx);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_TRUE(s.error_code() == grpc::StatusCode::INVALID_ARGUMENT ||
                s.error_code() == grpc::StatusCode::NOT_FOUND)
        << s.error_code() << ": " << s.error_message().substr(0, 200);
    EXPECT_NE(s.error_message().find(c.field), std::string::npos) << s.error_message();
    EXPECT_LE(s.error_message().size(), 300u);
    EXPECT_LT(seconds, 1.0);
  }
  std::printf("%zu malformed stage requests refused\n", cases.size());
}

}  // namespace
}  // namespace clasp
