#include "tools/data/grasp_lab.h"

#include <chrono>
#include <cmath>

#include "opencv2/core.hpp"

#include "absl/strings/str_cat.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/simulator/grpc/simulator_service.h"

namespace clasp::data {
namespace {

// The simulator's status, prefixed with the call that failed.
absl::Status FromGrpc(const grpc::Status& s, const std::string& what) {
  const absl::Status status = FromGrpcStatus(s);
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(what, ": ", status.message()));
}

// Loopback, a free port, a short drain: these servers live in this process only.
ServerOptions LabServerOptions() {
  ServerOptions options;
  options.drain_timeout = absl::Seconds(1);
  return options;
}

// Ground truth of one object.
struct Truth {
  bool held = false;
  bool dropped = false;
  bool released = false;
  bool off_table = false;
  double z_m = 0.0;
};

absl::StatusOr<v1::GetGroundTruthResponse> GroundTruth(v1::SimulatorService::Stub& sim,
                                                       const std::string& session) {
  grpc::ClientContext ctx;
  v1::GetGroundTruthRequest req;
  req.set_session_id(session);
  v1::GetGroundTruthResponse resp;
  RETURN_IF_ERROR(FromGrpc(sim.GetGroundTruth(&ctx, req, &resp), "GetGroundTruth"));
  return resp;
}

absl::StatusOr<Truth> TruthOf(v1::SimulatorService::Stub& sim, const std::string& session,
                              int object_id) {
  ASSIGN_OR_RETURN(const v1::GetGroundTruthResponse gt, GroundTruth(sim, session));
  for (const v1::ObjectState& o : gt.objects()) {
    if (o.id() != object_id) continue;
    Truth t;
    t.held = o.held();
    t.dropped = o.dropped();
    t.released = o.released();
    t.off_table = o.off_table();
    t.z_m = o.x_base_object().position_m().z();
    return t;
  }
  return absl::NotFoundError(absl::StrCat("object ", object_id, " is not in session ", session));
}

// One controller for one attempt: ControllerService keeps a session's SimArm (and its open
// StreamSteps stream) until it idles out, so each attempt gets its own and drops it after.
struct AttemptController {
  std::unique_ptr<controller::ControllerServiceImpl> service;
  std::unique_ptr<GrpcServer> server;
  std::unique_ptr<v1::ControllerService::Stub> stub;

  static absl::StatusOr<std::unique_ptr<AttemptController>> Start(
      std::shared_ptr<grpc::Channel> simulator) {
    auto c = std::make_unique<AttemptController>();
    c->service = std::make_unique<controller::ControllerServiceImpl>(
        [simulator](
            const std::string& session) -> absl::StatusOr<std::unique_ptr<controller::Arm>> {
          auto arm = std::make_unique<controller::SimArm>(simulator, session);
          RETURN_IF_ERROR(arm->Connect());
          return arm;
        },
        controller::SimControllerOptions());
    c->server = std::make_unique<GrpcServer>(LabServerOptions());
    c->server->AddService(c->service.get(), "clasp.v1.ControllerService");
    RETURN_IF_ERROR(c->server->Start());
    c->stub = v1::ControllerService::NewStub(c->server->InProcessChannel());
    return c;
  }
  ~AttemptController() {
    stub.reset();
    if (server) server->Shutdown();
    server.reset();
    service.reset();
  }
};

}  // namespace

const char* GraspOutcomeName(GraspOutcome outcome) {
  switch (outcome) {
    case GraspOutcome::kSuccess:
      return "success";
    case GraspOutcome::kMissed:
      return "missed";
    case GraspOutcome::kSlipped:
      return "slipped";
    case GraspOutcome::kCollided:
      return "collided";
    case GraspOutcome::kInfeasible:
      return "infeasible";
  }
  return "infeasible";
}

absl::StatusOr<GraspOutcome> GraspOutcomeFromName(absl::string_view name, absl::string_view field) {
  for (int i = 0; i < kNumGraspOutcomes; ++i) {
    const auto o = static_cast<GraspOutcome>(i);
    if (name == GraspOutcomeName(o)) return o;
  }
  return absl::InvalidArgumentError(absl::StrCat(field, " '", name, "' is not a grasp outcome"));
}

struct GraspLab::Servers {
  sim::SimulatorServiceImpl simulator;
  std::unique_ptr<GrpcServer> server;
  std::shared_ptr<grpc::Channel> self;
};

absl::StatusOr<std::unique_ptr<GraspLab>> GraspLab::Start(
    std::optional<perception::Perceiver> prior_perceiver) {
  std::unique_ptr<GraspLab> lab(new GraspLab());
  lab->prior_ = std::move(prior_perceiver);
  lab->servers_ = std::make_unique<Servers>();
  Servers& s = *lab->servers_;
  s.server = std::make_unique<GrpcServer>(LabServerOptions());
  s.server->AddService(&s.simulator, "clasp.v1.SimulatorService");
  RETURN_IF_ERROR(s.server->Start());
  s.self = s.server->InProcessChannel();
  lab->sim_ = v1::SimulatorService::NewStub(s.self);
  return lab;
}

GraspLab::~GraspLab() {
  sim_.reset();
  if (servers_ && servers_->server) servers_->server->Shutdown();
}

absl::StatusOr<std::string> GraspLab::NewSession(const SceneRequest& scene,
                                                 std::vector<Zone>* zones) {
  if (scene.classes.empty()) return absl::InvalidArgumentError("scene.classes is empty");
  grpc::ClientContext ctx;
  v1::ResetRequest req;
  req.mutable_random()->set_seed(static_cast<std::int64_t>(scene.seed));
  for (ObjectClass c : scene.classes) req.mutable_random()->add_labels(ObjectClassName(c));
  req.set_episode_type(v1::EPISODE_TYPE_TASK);
  req.mutable_camera()->set_width_px(scene.camera_px);
  req.mutable_camera()->set_height_px(scene.camera_px);
  req.set_sensing_profile(scene.sensing);
  v1::ResetResponse resp;
  RETURN_IF_ERROR(FromGrpc(sim_->Reset(&ctx, req, &resp), "Reset"));
  if (zones != nullptr) {
    for (int i = 0; i < resp.zones_size(); ++i) {
      ASSIGN_OR_RETURN(Zone z, FromProtoZone(resp.zones(i), "zones"));
      zones->push_back(std::move(z));
    }
  }
  return resp.session_id();
}

void GraspLab::CloseSession(const std::string& session) {
  grpc::ClientContext ctx;
  v1::CloseSessionRequest req;
  req.set_session_id(session);
  v1::CloseSessionResponse resp;
  sim_->CloseSession(&ctx, req, &resp);
}

absl::StatusOr<Observation> GraspLab::Observe(const SceneRequest& scene) {
  std::vector<Zone> zones;
  ASSIGN_OR_RETURN(const std::string session, NewSession(scene, &zones));
  // The session is closed however this ends.
  struct Closer {
    GraspLab* lab;
    std::string id;
    ~Closer() { lab->CloseSession(id); }
  } closer{this, session};

  ASSIGN_OR_RETURN(const v1::GetGroundTruthResponse truth, GroundTruth(*sim_, session));
  grpc::ClientContext rctx;
  v1::RenderRequest rreq;
  rreq.set_session_id(session);
  rreq.set_width_px(scene.camera_px);
  rreq.set_height_px(scene.camera_px);
  rreq.set_include_instance_ids(true);
  v1::RenderResponse rendered;
  RETURN_IF_ERROR(FromGrpc(sim_->Render(&rctx, rreq, &rendered), "Render"));

  Observation obs;
  obs.frame = rendered.frame();
  ASSIGN_OR_RETURN(Scene raw, FromProtoFrame(obs.frame, "frame"));
  obs.rgb = raw.rgb.clone();
  obs.depth_m = raw.depth.clone();
  obs.camera = raw.camera;
  ASSIGN_OR_RETURN(obs.instance_ids,
                   FromProtoInstanceIds(obs.frame.instance_ids(), "frame.instance_ids"));
  obs.rest_z_m.assign(scene.classes.size(), 0.0);
  for (const v1::ObjectState& o : truth.objects()) {
    if (o.id() >= 1 && o.id() <= static_cast<int>(obs.rest_z_m.size())) {
      obs.rest_z_m[o.id() - 1] = o.x_base_object().position_m().z();
    }
  }
  // Oracle perception: the simulator's instance ids and the requested classes (object k has
  // id k + 1). The data engine annotates, so it may read ground truth; it never decides on it.
  perception::OracleInput oracle;
  oracle.instance_ids = obs.instance_ids;
  oracle.classes = scene.classes;
  perception::PerceiveOptions options;
  options.backend = perception::PerceptionBackend::kOracle;
  options.oracle = &oracle;
  options.zones = zones;
  options.semantic = false;
  ASSIGN_OR_RETURN(perception::PerceptionResult perceived,
                   oracle_.Perceive(raw.rgb, raw.depth, raw.camera, "", options));
  obs.scene = std::move(perceived.scene);
  if (prior_) {
    // The default perception, as the stack runs it: RGB-D and calibration only.
    perception::PerceiveOptions geometric;
    geometric.zones = zones;
    geometric.semantic = false;
    ASSIGN_OR_RETURN(perception::PerceptionResult seen,
                     prior_->Perceive(raw.rgb, raw.depth, raw.camera, "", geometric));
    obs.prior_scene = std::move(seen.scene);
    // Each perceived instance to the simulator object its mask overlaps best.
    for (const ObjectInstance& o : obs.prior_scene.objects) {
      int best = 0;
      double best_iou = 0.5;
      for (size_t k = 0; k < scene.classes.size(); ++k) {
        const cv::Mat truth = obs.instance_ids == static_cast<int>(k) + 1;
        const double inter = cv::countNonZero(truth & o.mask);
        const double uni = cv::countNonZero(truth | o.mask);
        if (uni > 0 && inter / uni >= best_iou) {
          best_iou = inter / uni;
          best = static_cast<int>(k) + 1;
        }
      }
      obs.prior_truth_ids.push_back(best);
    }
  }
  return obs;
}

absl::StatusOr<AttemptResult> GraspLab::Attempt(const SceneRequest& scene, const Observation& obs,
                                                const GraspDecision& decision, int truth_id,
                                                bool render_after_failure) {
  const Zone* zone = nullptr;
  for (const Zone& z : obs.scene.zones) {
    if (z.category == decision.category) zone = &z;
  }
  if (zone == nullptr) return absl::InvalidArgumentError("decision.category has no zone");
  const int target = truth_id;
  if (target < 1 || target > static_cast<int>(obs.rest_z_m.size())) {
    return absl::InvalidArgumentError(absl::StrCat("truth_id ", target, " is not in the scene"));
  }
  ASSIGN_OR_RETURN(const std::string session, NewSession(scene, nullptr));
  struct Closer {
    GraspLab* lab;
    std::string id;
    ~Closer() { lab->CloseSession(id); }
  } closer{this, session};

  AttemptResult out;
  ASSIGN_OR_RETURN(std::unique_ptr<AttemptController> controller,
                   AttemptController::Start(servers_->self));
  v1::ExecuteGraspRequest req;
  req.set_sim_session_id(session);
  *req.mutable_decision() = ToProtoDecision(decision);
  *req.mutable_camera() = obs.frame.camera();
  *req.mutable_depth() = obs.frame.depth();
  *req.mutable_place_zone() = ToProtoZone(*zone);
  grpc::ClientContext ctx;
  // A pick-and-place takes seconds of wall time; a stalled one must not hold the run.
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto reader = controller->stub->ExecuteGrasp(&ctx, req);
  v1::ExecuteGraspEvent e;
  // The whole pick-and-place runs: the controller steps the simulator only when it asks, so
  // the run is deterministic; reading ground truth in the middle would race the next phase.
  bool reached_close = false;  // a CLOSE end event arrived
  while (reader->Read(&e)) {
    out.motion_started = true;
    if (e.status() == v1::PHASE_STATUS_STARTED) continue;
    if (e.has_stop() && e.stop().reason() != v1::STOP_REASON_UNSPECIFIED) out.guard_stopped = true;
    if (e.status() == v1::PHASE_STATUS_FAILED && out.message.empty()) {
      out.message = absl::StrCat(v1::Phase_Name(e.phase()), ": ", e.message());
    }
    if (e.phase() == v1::PHASE_CLOSE) {
      reached_close = true;
      out.object_grasped = e.object_grasped();
      out.final_opening_m = e.jaw_opening_m();
    }
    if (e.phase() == v1::PHASE_LIFT && e.status() == v1::PHASE_STATUS_SUCCEEDED) {
      out.lift_reached = true;
    }
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok() && out.message.empty()) out.message = status.error_message();
  // The simulator tracks held / dropped / released every physics step.
  ASSIGN_OR_RETURN(const Truth end, TruthOf(*sim_, session, target));
  out.held_at_end = end.held;
  out.dropped = end.dropped;
  out.released = end.released;
  out.target_off_table = end.off_table;

  // The label, most specific first. Lifted: held off the table by both fingers from the lift
  // to the release (or still held where a later guard stop left the arm), never dropped.
  if (out.lift_reached && !out.dropped && (out.released || out.held_at_end)) {
    out.outcome = GraspOutcome::kSuccess;
  } else if (out.guard_stopped) {
    out.outcome = GraspOutcome::kCollided;
  } else if (!reached_close) {
    // Refused (Pix2Base, IK, planner) or failed before the pads closed, without a contact.
    out.outcome = GraspOutcome::kInfeasible;
  } else if (!out.object_grasped) {
    out.outcome = GraspOutcome::kMissed;
  } else {
    out.outcome = GraspOutcome::kSlipped;
  }

  if (render_after_failure && out.outcome != GraspOutcome::kSuccess) {
    // A stopped arm back to sleep (as the closed loop does), then the AFTER frame.
    if (!status.ok()) {
      grpc::ClientContext sleep_ctx;
      sleep_ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
      v1::SleepRequest sleep;
      sleep.set_sim_session_id(session);
      v1::SleepResponse slept;
      const grpc::Status s = controller->stub->Sleep(&sleep_ctx, sleep, &slept);
      if (!s.ok()) out.message = absl::StrCat(out.message, "; sleep after: ", s.error_message());
    }
    grpc::ClientContext rctx;
    v1::RenderRequest rreq;
    rreq.set_session_id(session);
    rreq.set_width_px(scene.camera_px);
    rreq.set_height_px(scene.camera_px);
    v1::RenderResponse rendered;
    RETURN_IF_ERROR(FromGrpc(sim_->Render(&rctx, rreq, &rendered), "Render"));
    ASSIGN_OR_RETURN(const cv::Mat rgb, FromProtoColorImage(rendered.frame().rgb(), "after.rgb"));
    out.after_rgb = rgb.clone();
  }
  return out;
}

}  // namespace clasp::data
