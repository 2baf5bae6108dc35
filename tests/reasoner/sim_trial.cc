#include "tests/reasoner/sim_trial.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "absl/strings/str_cat.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/simulator/grpc/simulator_service.h"
#include "tests/test_server_options.h"

namespace clasp::simtrial {
namespace {

absl::Status FromGrpc(const grpc::Status& s, const std::string& what) {
  if (s.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(s.error_code()),
                      absl::StrCat(what, ": ", s.error_message()));
}

double YawOf(const Eigen::Isometry3d& X) { return std::atan2(X.linear()(1, 0), X.linear()(0, 0)); }

}  // namespace

struct SimTrialBench::Servers {
  sim::SimulatorServiceImpl simulator;
  std::unique_ptr<GrpcServer> server;
  std::shared_ptr<grpc::Channel> self;
};

// One controller for one attempt. ControllerService keeps each session's SimArm (and its open
// StreamSteps stream, which holds a simulator server thread) for the life of the service, so a
// long run of trials gets a fresh controller per attempt and drops it afterwards.
struct TrialController {
  std::unique_ptr<controller::ControllerServiceImpl> service;
  std::unique_ptr<GrpcServer> server;
  std::unique_ptr<v1::ControllerService::Stub> stub;

  static absl::StatusOr<std::unique_ptr<TrialController>> Start(
      std::shared_ptr<grpc::Channel> simulator) {
    auto c = std::make_unique<TrialController>();
    // The controller as the stack runs it on simulated arms (see services/controller/grpc).
    const controller::ControllerServiceOptions options = controller::SimControllerOptions();
    c->service = std::make_unique<controller::ControllerServiceImpl>(
        [simulator](const std::string& session)
            -> absl::StatusOr<std::unique_ptr<controller::Arm>> {
          auto arm = std::make_unique<controller::SimArm>(simulator, session);
          RETURN_IF_ERROR(arm->Connect());
          return arm;
        },
        options);
    c->server = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
    c->server->AddService(c->service.get(), "clasp.v1.ControllerService");
    RETURN_IF_ERROR(c->server->Start());
    c->stub = v1::ControllerService::NewStub(c->server->InProcessChannel());
    return c;
  }
  ~TrialController() {
    stub.reset();
    if (server) server->Shutdown();
    server.reset();
    service.reset();
  }
};

absl::StatusOr<std::unique_ptr<SimTrialBench>> SimTrialBench::Start(int camera_px) {
  std::unique_ptr<SimTrialBench> bench(new SimTrialBench());
  bench->camera_px_ = camera_px;
  bench->servers_ = std::make_unique<Servers>();
  Servers& s = *bench->servers_;
  s.server = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
  s.server->AddService(&s.simulator, "clasp.v1.SimulatorService");
  RETURN_IF_ERROR(s.server->Start());
  s.self = s.server->InProcessChannel();
  bench->sim_ = v1::SimulatorService::NewStub(s.self);
  return bench;
}

SimTrialBench::~SimTrialBench() {
  if (servers_ && servers_->server) servers_->server->Shutdown();
}

absl::StatusOr<std::string> SimTrialBench::NewClutterScene(std::uint64_t seed,
                                                           const std::vector<ObjectClass>& classes) {
  grpc::ClientContext ctx;
  v1::ResetRequest req;
  req.mutable_random()->set_seed(static_cast<std::int64_t>(seed));
  for (ObjectClass c : classes) req.mutable_random()->add_labels(ObjectClassName(c));
  req.set_episode_type(v1::EPISODE_TYPE_TASK);
  req.mutable_camera()->set_width_px(camera_px_);
  req.mutable_camera()->set_height_px(camera_px_);
  v1::ResetResponse resp;
  RETURN_IF_ERROR(FromGrpc(sim_->Reset(&ctx, req, &resp), "Reset"));
  if (zones_.empty()) {
    for (int i = 0; i < resp.zones_size(); ++i) {
      ASSIGN_OR_RETURN(Zone z, FromProtoZone(resp.zones(i), "zones"));
      zones_.push_back(z);
    }
  }
  return resp.session_id();
}

absl::StatusOr<Observation> SimTrialBench::Observe(const std::string& session) {
  grpc::ClientContext gctx;
  v1::GetGroundTruthRequest greq;
  greq.set_session_id(session);
  v1::GetGroundTruthResponse truth;
  RETURN_IF_ERROR(FromGrpc(sim_->GetGroundTruth(&gctx, greq, &truth), "GetGroundTruth"));
  grpc::ClientContext rctx;
  v1::RenderRequest rreq;
  rreq.set_session_id(session);
  rreq.set_width_px(camera_px_);
  rreq.set_height_px(camera_px_);
  rreq.set_include_instance_ids(true);
  v1::RenderResponse frame;
  RETURN_IF_ERROR(FromGrpc(sim_->Render(&rctx, rreq, &frame), "Render"));

  Observation obs;
  obs.frame = frame.frame();
  ASSIGN_OR_RETURN(Scene raw, FromProtoFrame(obs.frame, "frame"));
  // Oracle input: object k has id k + 1 in the instance image; classes by id.
  perception::OracleInput oracle;
  ASSIGN_OR_RETURN(oracle.instance_ids,
                   FromProtoInstanceIds(obs.frame.instance_ids(), "frame.instance_ids"));
  std::vector<const v1::ObjectState*> by_id(truth.objects_size(), nullptr);
  for (const v1::ObjectState& o : truth.objects()) {
    if (o.id() >= 1 && o.id() <= truth.objects_size()) by_id[o.id() - 1] = &o;
  }
  for (const v1::ObjectState* o : by_id) {
    oracle.classes.push_back(o ? ObjectClassFromName(o->label()) : ObjectClass::kUnknown);
  }
  perception::PerceiveOptions options;
  options.backend = perception::PerceptionBackend::kOracle;
  options.oracle = &oracle;
  options.zones = zones_;
  options.semantic = false;
  ASSIGN_OR_RETURN(perception::PerceptionResult perceived,
                   perceiver_.Perceive(raw.rgb, raw.depth, raw.camera, "", options));
  obs.scene = std::move(perceived.scene);
  return obs;
}

absl::StatusOr<ObjectTruth> SimTrialBench::Truth(const std::string& session, int object_id) {
  grpc::ClientContext gctx;
  v1::GetGroundTruthRequest greq;
  greq.set_session_id(session);
  v1::GetGroundTruthResponse truth;
  RETURN_IF_ERROR(FromGrpc(sim_->GetGroundTruth(&gctx, greq, &truth), "GetGroundTruth"));
  ObjectTruth t;
  for (const v1::ObjectState& o : truth.objects()) {
    if (o.id() != object_id) continue;
    t.present = true;
    t.held = o.held();
    t.off_table = o.off_table();
    t.dropped = o.dropped();
    ASSIGN_OR_RETURN(const Eigen::Isometry3d X_BO, FromProtoPose(o.x_base_object(), "object"));
    t.z_m = X_BO.translation().z();
    t.xy_m = X_BO.translation().head<2>();
    t.yaw_rad = YawOf(X_BO);
  }
  if (!t.present) return absl::NotFoundError(absl::StrCat("object ", object_id, " not in session"));
  grpc::ClientContext sctx;
  v1::ScorePlacementRequest sreq;
  sreq.set_session_id(session);
  sreq.set_object_id(object_id);
  v1::ScorePlacementResponse score;
  RETURN_IF_ERROR(FromGrpc(sim_->ScorePlacement(&sctx, sreq, &score), "ScorePlacement"));
  t.in_correct_zone = score.in_correct_zone();
  return t;
}

absl::StatusOr<ExecutionOutcome> SimTrialBench::Execute(const std::string& session,
                                                        const Observation& obs,
                                                        const GraspDecision& decision) {
  const Zone* zone = nullptr;
  for (const Zone& z : zones_) {
    if (z.category == decision.category) zone = &z;
  }
  if (zone == nullptr) return absl::InvalidArgumentError("decision.category has no zone");
  grpc::ClientContext ctx;
  // A pick-and-place takes a few seconds of wall time; a stalled one must not hold the run.
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::ExecuteGraspRequest req;
  req.set_sim_session_id(session);
  *req.mutable_decision() = ToProtoDecision(decision);
  *req.mutable_camera() = obs.frame.camera();
  *req.mutable_depth() = obs.frame.depth();
  *req.mutable_place_zone() = ToProtoZone(*zone);
  ExecutionOutcome out;
  ASSIGN_OR_RETURN(std::unique_ptr<TrialController> controller,
                   TrialController::Start(servers_->self));
  auto reader = controller->stub->ExecuteGrasp(&ctx, req);
  v1::ExecuteGraspEvent e;
  while (reader->Read(&e)) {
    if (e.status() == v1::PHASE_STATUS_STARTED) continue;
    if (e.has_stop() && e.stop().reason() != v1::STOP_REASON_UNSPECIFIED) out.guard_stopped = true;
    if (e.status() == v1::PHASE_STATUS_FAILED && out.message.empty()) {
      out.message = absl::StrCat(v1::Phase_Name(e.phase()), ": ", e.message());
    }
    if (e.phase() == v1::PHASE_CLOSE) {
      out.object_grasped = e.object_grasped();
      out.final_opening_m = e.jaw_opening_m();
    }
    if (e.phase() == v1::PHASE_LIFT) {
      // Read while the arm holds the lift pose (the next phase's first step may have run).
      out.lift_reached = true;
      ASSIGN_OR_RETURN(out.at_lift, Truth(session, decision.target_id));
    }
  }
  const grpc::Status status = reader->Finish();
  out.motion_ok = status.ok();
  if (!status.ok() && out.message.empty()) out.message = status.error_message();
  if (out.guard_stopped) {
    // The arm stopped where it touched: back to sleep, as the coordinator's loop does.
    grpc::ClientContext sleep_ctx;
    sleep_ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    v1::SleepRequest sleep;
    sleep.set_sim_session_id(session);
    v1::SleepResponse slept;
    const grpc::Status s = controller->stub->Sleep(&sleep_ctx, sleep, &slept);
    out.motion_ok = s.ok();
    if (!s.ok())
      out.message = absl::StrCat(out.message, "; sleep after the stop: ", s.error_message());
  }
  ASSIGN_OR_RETURN(out.at_end, Truth(session, decision.target_id));
  return out;
}

void SimTrialBench::Close(const std::string& session) {
  grpc::ClientContext ctx;
  v1::CloseSessionRequest req;
  req.set_session_id(session);
  v1::CloseSessionResponse resp;
  sim_->CloseSession(&ctx, req, &resp);
}

std::vector<ObjectClass> ClutterClasses(ObjectClass target, int clutter, std::uint64_t seed) {
  std::vector<ObjectClass> others;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    if (static_cast<ObjectClass>(c) != target) others.push_back(static_cast<ObjectClass>(c));
  }
  std::mt19937_64 rng(seed);
  std::shuffle(others.begin(), others.end(), rng);
  std::vector<ObjectClass> out{target};
  for (int i = 0; i < clutter && i < static_cast<int>(others.size()); ++i) out.push_back(others[i]);
  return out;
}

ImageGrasp TransformGrasp(const ImageGrasp& g, const Eigen::Vector2d& shift_px, double rotate_rad,
                          double width_scale) {
  const Eigen::Vector2d c = g.center_px();
  const Eigen::Rotation2Dd R(rotate_rad);
  ImageGrasp out;
  out.p1_px = c + shift_px + width_scale * (R * (g.p1_px - c));
  out.p2_px = c + shift_px + width_scale * (R * (g.p2_px - c));
  return out;
}

}  // namespace clasp::simtrial
