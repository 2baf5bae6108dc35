// Issue 11 on the simulated arm: the executor's execution outcome from the arm's own signals
// (the finger gap over LIFT and TRANSPORT), checked against the simulator's ground truth.
// ControllerService over SimArm on an in-process simulator (SimPickPlaceRig).

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "Eigen/Geometry"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "clasp/v1/judger.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpcpp/create_channel.h"
#include "grpcpp/security/credentials.h"
#include "grpcpp/security/server_credentials.h"
#include "grpcpp/server_builder.h"
#include "gtest/gtest.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/status_macros.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/judger/grpc/judger_service.h"
#include "services/perception/geometric_pathway.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "tests/controller/sim_pick_place_trial.h"

namespace clasp::controller::testing {
namespace {

Eigen::Vector2d Project(const CameraModel& camera, const Eigen::Vector3d& p_B) {
  return *ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * p_B);
}

struct Probe {
  std::string outcome;        // the last event's outcome
  std::string outcome_phase;  // the phase that decided it
  double close_opening_m = 0.0;
  double lift_opening_m = 0.0;
  double transport_opening_m = 0.0;
  bool grasped = false;
  bool executed = false;
  // Ground truth after the run: the object's height above the table and its travel.
  double object_z_m = 0.0;
  double object_travel_m = 0.0;
  bool placed = false;
};

// The catalogue grasp of `cls` in `p`'s scene moved `shift_m` along the object's own x axis
// (toward an end), jaws as the catalogue has them.
v1::ExecuteGraspRequest ShiftedRequest(const SimPickPlaceRig::Prepared& prepared, ObjectClass cls,
                                       double shift_m) {
  const SimPickPlaceRig::Prepared* p = &prepared;
  const sim::ObjectModel& model = sim::CatalogModel(cls);
  absl::StatusOr<CameraModel> camera = FromProtoCamera(p->request.camera(), "camera");
  EXPECT_TRUE(camera.ok());
  const Eigen::Vector3d p_OF = model.grasp.p_OF + Eigen::Vector3d(shift_m, 0.0, 0.0);
  const Eigen::Vector3d p_BF = p->X_BO * p_OF;
  const double yaw_B =
      std::atan2(p->X_BO.rotation()(1, 0), p->X_BO.rotation()(0, 0)) + model.grasp.jaw_yaw_O_rad;
  const Eigen::Vector3d jaw(-std::sin(yaw_B), std::cos(yaw_B), 0.0);
  Eigen::Vector3d top = p_BF;
  top.z() = model.height_m;
  const double half = 0.5 * model.grasp.width_m;
  v1::ExecuteGraspRequest req = p->request;
  const Eigen::Vector2d a = Project(*camera, top - half * jaw);
  const Eigen::Vector2d b = Project(*camera, top + half * jaw);
  req.mutable_decision()->mutable_grasp()->mutable_p1()->set_u_px(a.x());
  req.mutable_decision()->mutable_grasp()->mutable_p1()->set_v_px(a.y());
  req.mutable_decision()->mutable_grasp()->mutable_p2()->set_u_px(b.x());
  req.mutable_decision()->mutable_grasp()->mutable_p2()->set_v_px(b.y());
  return req;
}

// Runs ShiftedRequest and reports what the controller and the world say.
Probe RunShifted(SimPickPlaceRig& rig, ObjectClass cls, int placement, double shift_m,
                 bool verbose) {
  Probe probe;
  PickPlaceOptions options;
  absl::StatusOr<SimPickPlaceRig::Prepared> p = rig.Prepare(cls, placement, options);
  EXPECT_TRUE(p.ok()) << p.status();
  if (!p.ok()) return probe;
  const v1::ExecuteGraspRequest req = ShiftedRequest(*p, cls, shift_m);
  {
    grpc::ClientContext ctx;
    auto reader = rig.controller().ExecuteGrasp(&ctx, req);
    v1::ExecuteGraspEvent e;
    while (reader->Read(&e)) {
      if (e.status() == v1::PHASE_STATUS_STARTED) continue;
      probe.outcome = v1::ExecutionOutcome_Name(e.outcome());
      probe.outcome_phase = v1::Phase_Name(e.outcome_phase());
      if (e.phase() == v1::PHASE_CLOSE) {
        probe.grasped = e.object_grasped();
        probe.close_opening_m = e.jaw_opening_m();
      }
      if (e.phase() == v1::PHASE_LIFT) probe.lift_opening_m = e.jaw_opening_m();
      if (e.phase() == v1::PHASE_TRANSPORT) probe.transport_opening_m = e.jaw_opening_m();
      if (verbose) {
        std::printf("    %-20s %-24s opening %.4f close %.4f %s: %s\n",
                    v1::Phase_Name(e.phase()).c_str(), v1::PhaseStatus_Name(e.status()).c_str(),
                    e.jaw_opening_m(), e.close_jaw_opening_m(),
                    v1::ExecutionOutcome_Name(e.outcome()).c_str(), e.message().c_str());
      }
    }
    probe.executed = reader->Finish().ok();
  }
  v1::GetGroundTruthRequest gt_req;
  gt_req.set_session_id(p->session_id);
  v1::GetGroundTruthResponse gt;
  {
    grpc::ClientContext ctx;
    EXPECT_TRUE(rig.simulator().GetGroundTruth(&ctx, gt_req, &gt).ok());
  }
  if (gt.objects_size() > 0) {
    absl::StatusOr<Eigen::Isometry3d> X_BO_after =
        FromProtoPose(gt.objects(0).x_base_object(), "x_base_object");
    if (X_BO_after.ok()) {
      probe.object_z_m = X_BO_after->translation().z();
      probe.object_travel_m =
          (X_BO_after->translation().head<2>() - p->X_BO.translation().head<2>()).norm();
    }
  }
  v1::ScorePlacementRequest sreq;
  sreq.set_session_id(p->session_id);
  sreq.set_object_id(1);
  v1::ScorePlacementResponse score;
  {
    grpc::ClientContext ctx;
    if (rig.simulator().ScorePlacement(&ctx, sreq, &score).ok()) {
      probe.placed = score.in_correct_zone();
    }
  }
  rig.CloseSession(p->session_id);
  return probe;
}

// The catalogue grasp of `cls` moved along the object's x axis to `to_end_m` from its +x
// (sign +1) or -x (sign -1) end.
double EndShift(ObjectClass cls, double sign, double to_end_m) {
  const sim::ObjectModel& model = sim::CatalogModel(cls);
  return sign * (model.footprint_half_extents_m.x() - to_end_m) - model.grasp.p_OF.x();
}

// The one object of a rig scene as perception describes it from the ground-truth instance
// mask (an oracle segmentation: what is judged here is the outcome's path, not perception).
absl::StatusOr<Scene> OracleScene(SimPickPlaceRig& rig, const std::string& session_id,
                                  ObjectClass cls) {
  v1::RenderRequest rr;
  rr.set_session_id(session_id);
  rr.set_include_instance_ids(true);
  v1::RenderResponse frame;
  grpc::ClientContext ctx;
  const grpc::Status s = rig.simulator().Render(&ctx, rr, &frame);
  if (!s.ok()) return absl::UnavailableError(s.error_message());
  Scene scene;
  ASSIGN_OR_RETURN(scene.camera, FromProtoCamera(frame.frame().camera(), "camera"));
  ASSIGN_OR_RETURN(scene.depth, FromProtoDepth(frame.frame().depth(), "depth"));
  ASSIGN_OR_RETURN(scene.rgb, FromProtoColorImage(frame.frame().rgb(), "rgb"));
  ASSIGN_OR_RETURN(const cv::Mat ids, FromProtoInstanceIds(frame.frame().instance_ids(), "ids"));
  perception::FrameGeometry geometry;
  geometry.camera = scene.camera;
  geometry.plane = perception::TablePlaneFromExtrinsics(scene.camera.X_BC);
  geometry.depth_m = scene.depth;
  geometry.height_m =
      perception::HeightAboveTable(scene.depth, scene.camera.intrinsics, geometry.plane);
  const cv::Mat mask = ids == 1;
  if (cv::countNonZero(mask) > 0) {
    ASSIGN_OR_RETURN(ObjectInstance o,
                     perception::DescribeInstance(mask, scene.rgb, geometry, {}, 1));
    o.best_class = cls;
    scene.objects.push_back(std::move(o));
  }
  scene.zones = sim::DefaultZones();
  return scene;
}

// The judger service, keeping the last request it was sent.
class RecordingJudger final : public v1::JudgerService::Service {
 public:
  grpc::Status Judge(grpc::ServerContext* context, const v1::JudgeRequest* request,
                     v1::JudgeResponse* response) override {
    {
      absl::MutexLock lock(&mu_);
      last_ = *request;
    }
    return judger_.Judge(context, request, response);
  }
  v1::JudgeRequest last() const {
    absl::MutexLock lock(&mu_);
    return last_;
  }

 private:
  judger::JudgerServiceImpl judger_;
  mutable absl::Mutex mu_;
  v1::JudgeRequest last_;
};

class ExecutorSlipSim : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    absl::StatusOr<std::unique_ptr<SimPickPlaceRig>> rig = SimPickPlaceRig::Start();
    ASSERT_TRUE(rig.ok()) << rig.status();
    rig_ = rig->release();
  }
  static void TearDownTestSuite() {
    delete rig_;
    rig_ = nullptr;
  }
  static SimPickPlaceRig* rig_;
};
SimPickPlaceRig* ExecutorSlipSim::rig_ = nullptr;

// The coordinator's clients on a slip (the scissors grasped 8 mm from their +x end fall out
// during TRANSPORT): GrpcController names it from the controller's events, GrpcJudger sends it
// in the judge request, and the judgement keeps it.
TEST_F(ExecutorSlipSim, TheSlipReachesTheJudgersRequest) {
  constexpr ObjectClass kCls = ObjectClass::kScissors;
  absl::StatusOr<SimPickPlaceRig::Prepared> p = rig_->Prepare(kCls, 0, PickPlaceOptions{});
  ASSERT_TRUE(p.ok()) << p.status();
  const v1::ExecuteGraspRequest req = ShiftedRequest(*p, kCls, EndShift(kCls, 1.0, 0.008));
  absl::StatusOr<Scene> before = OracleScene(*rig_, p->session_id, kCls);
  ASSERT_TRUE(before.ok()) << before.status();
  ASSERT_EQ(before->objects.size(), 1u);

  coordinator::GrpcController controller(rig_->channel(), p->session_id);
  absl::StatusOr<GraspDecision> decision = FromProtoDecision(req.decision(), "decision");
  ASSERT_TRUE(decision.ok()) << decision.status();
  absl::StatusOr<CameraModel> camera = FromProtoCamera(req.camera(), "camera");
  ASSERT_TRUE(camera.ok());
  coordinator::PlaceHints place;
  place.target = &before->objects[0];
  absl::StatusOr<coordinator::ExecutionResult> x =
      controller.ExecuteGrasp(*decision, *camera, before->depth, p->zone, place, {},
                              absl::Now() + absl::Seconds(120), coordinator::CancelToken());
  ASSERT_TRUE(x.ok()) << x.status();
  EXPECT_TRUE(x->success);                                       // the motion was carried out ...
  EXPECT_EQ(x->outcome, ExecutionOutcome::kSlippedInTransport);  // ... and the object slipped
  ASSERT_TRUE(x->outcome_phase.has_value());
  EXPECT_EQ(*x->outcome_phase, coordinator::MotionPhase::kTransport);
  EXPECT_STREQ(coordinator::ExecutionOutcomeName(*x), "slipped_in_transport");
  EXPECT_THAT(x->message, ::testing::HasSubstr("PHASE_TRANSPORT: slipped"));
  // Every phase reports its jaw opening; TRANSPORT's is well below CLOSE's.
  double close_m = 0.0, transport_m = 0.0;
  for (const coordinator::PhaseReport& r : x->phases) {
    EXPECT_FALSE(std::isnan(r.jaw_opening_m));
    if (r.phase == coordinator::MotionPhase::kClose) close_m = r.jaw_opening_m;
    if (r.phase == coordinator::MotionPhase::kTransport) {
      transport_m = r.jaw_opening_m;
      EXPECT_FALSE(r.ok);  // a slip is never a successful phase
    }
  }
  EXPECT_LT(transport_m, close_m - 0.003);

  absl::StatusOr<Scene> after = OracleScene(*rig_, p->session_id, kCls);
  ASSERT_TRUE(after.ok()) << after.status();
  RecordingJudger service;
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_NE(server, nullptr);
  coordinator::GrpcJudger judger(
      grpc::CreateChannel(absl::StrCat("127.0.0.1:", port), grpc::InsecureChannelCredentials()));
  coordinator::ExecutionEvidence execution;
  execution.final_finger_opening_m = x->final_finger_opening_m;
  execution.outcome = x->outcome;
  execution.message = x->message;
  absl::StatusOr<Judgement> j =
      judger.JudgeExecution(*before, *after, *decision, execution, before->zones,
                            absl::Now() + absl::Seconds(30), coordinator::CancelToken());
  server->Shutdown();
  ASSERT_TRUE(j.ok()) << j.status();
  const v1::JudgeRequest sent = service.last();
  EXPECT_EQ(sent.execution_outcome(), v1::EXECUTION_OUTCOME_SLIPPED_IN_TRANSPORT);
  EXPECT_THAT(sent.execution_message(), ::testing::HasSubstr("slipped"));
  EXPECT_NE(j->verdict, Verdict::kSuccess);
  EXPECT_EQ(j->execution_outcome, ExecutionOutcome::kSlippedInTransport);
  EXPECT_THAT(j->rationale, ::testing::StartsWith("execution outcome: slipped in transport"));
  std::printf("judged: %s: %s\n", VerdictName(j->verdict), j->rationale.c_str());
  rig_->CloseSession(p->session_id);
}

// Grasps near either end of every class (15 x 2 ends x 12, 8, 4 mm from it, placement 0):
// what the controller names, against where the simulator finds the object afterwards.
// Measured (24 Dec 05:19 UTC): 60 of 90 grasped and ran to the end; 53 completed, all placed;
// 5 dropped on the way, all named slipped (3 in transport); 2 slips in lift still placed (the
// pear rolls in the grip, then holds). At 05:55, with newer motion plans: 61 finished, 56
// completed, all placed; 3 dropped, all named slipped (1 in transport); 2 slipped but placed.
// CLASP_SLIP_VERBOSE=1 prints every trial (slips are always printed).
TEST_F(ExecutorSlipSim, GraspsNearTheEndsOfEveryClassAreNamedAsTheWorldSaysTheyWent) {
  const bool verbose = std::getenv("CLASP_SLIP_VERBOSE") != nullptr;
  int finished = 0, completed_placed = 0, completed_not_placed = 0, dropped = 0,
      dropped_named_slip = 0, slipped_transport_dropped = 0, slipped_placed = 0;
  for (int c = 0; c < kNumObjectClasses; ++c) {
    const ObjectClass cls = static_cast<ObjectClass>(c + 1);
    for (double to_end : {0.012, 0.008, 0.004}) {
      for (double sign : {1.0, -1.0}) {
        const Probe r = RunShifted(*rig_, cls, 0, EndShift(cls, sign, to_end), false);
        const bool slipped = r.outcome == "EXECUTION_OUTCOME_SLIPPED_IN_LIFT" ||
                             r.outcome == "EXECUTION_OUTCOME_SLIPPED_IN_TRANSPORT";
        if (verbose || slipped) {
          std::printf(
              "  %-13s end %+.0f %4.1f mm: close %.4f lift %.4f transport %.4f -> %s; "
              "truth: z %.3f m, travelled %.3f m, placed %d\n",
              ObjectClassName(cls), sign, 1000 * to_end, r.close_opening_m, r.lift_opening_m,
              r.transport_opening_m, r.outcome.c_str(), r.object_z_m, r.object_travel_m, r.placed);
        }
        // Trials the guard stopped, or that closed on nothing, are not about slips.
        if (!r.executed || !r.grasped) continue;
        ++finished;
        const bool on_table_outside = !r.placed && r.object_z_m < 0.01;
        if (r.outcome == "EXECUTION_OUTCOME_COMPLETED") {
          r.placed ? ++completed_placed : ++completed_not_placed;
          EXPECT_FALSE(on_table_outside)
              << ObjectClassName(cls) << " " << sign << " " << to_end
              << ": named completed, but the simulator finds it on the table outside its zone";
        }
        if (on_table_outside) {
          ++dropped;
          if (slipped) ++dropped_named_slip;
          if (r.outcome == "EXECUTION_OUTCOME_SLIPPED_IN_TRANSPORT") ++slipped_transport_dropped;
        }
        if (slipped && r.placed) ++slipped_placed;
      }
    }
  }
  std::printf(
      "grasped and finished %d: completed %d (placed %d, not placed %d); dropped on the "
      "way %d, named slipped %d (in transport %d); slipped but placed %d\n",
      finished, completed_placed + completed_not_placed, completed_placed, completed_not_placed,
      dropped, dropped_named_slip, slipped_transport_dropped, slipped_placed);
  // The counts follow the motion plans (how fast and how high the arm carries): the bars are
  // the agreement, and that some drops happen at all.
  EXPECT_GE(finished, 40);
  EXPECT_EQ(completed_not_placed, 0);
  EXPECT_EQ(dropped_named_slip, dropped);
  EXPECT_GE(dropped, 2);
  EXPECT_GE(slipped_transport_dropped, 1);
}

}  // namespace
}  // namespace clasp::controller::testing
