#include "tests/controller/sim_pick_place_trial.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <random>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/perception/geometric_pathway.h"
#include "services/simulator/grpc/simulator_service.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "tests/test_server_options.h"

namespace clasp::controller::testing {

struct SimPickPlaceRig::Impl {
  sim::SimulatorServiceImpl simulator;
  std::shared_ptr<grpc::Channel> self;
  std::unique_ptr<ControllerServiceImpl> controller;
  std::unique_ptr<GrpcServer> server;
  std::unique_ptr<v1::SimulatorService::Stub> sim_stub;
  std::unique_ptr<v1::ControllerService::Stub> ctl_stub;
  std::vector<Zone> zones = sim::DefaultZones();
};

namespace {

absl::Status FromGrpc(const grpc::Status& s, const std::string& what) {
  if (s.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(s.error_code()),
                      absl::StrCat(what, ": ", s.error_message()));
}

// Projects a base-frame point into the image.
Eigen::Vector2d Project(const CameraModel& camera, const Eigen::Vector3d& p_B) {
  return ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * p_B).value();
}

double Yaw(const Eigen::Isometry3d& X) { return std::atan2(X.linear()(1, 0), X.linear()(0, 0)); }

// Closes the simulator session when the trial ends, however it ends.
class SessionCloser {
 public:
  SessionCloser(v1::SimulatorService::Stub* stub, std::string id)
      : stub_(stub), id_(std::move(id)) {}
  // The session outlives this closer.
  void Keep() { id_.clear(); }
  ~SessionCloser() {
    if (id_.empty()) return;
    grpc::ClientContext ctx;
    v1::CloseSessionRequest close;
    close.set_session_id(id_);
    v1::CloseSessionResponse resp;
    stub_->CloseSession(&ctx, close, &resp);
  }

 private:
  v1::SimulatorService::Stub* stub_;
  std::string id_;
};

}  // namespace

SimPickPlaceRig::SimPickPlaceRig(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

SimPickPlaceRig::~SimPickPlaceRig() {
  if (impl_->server) impl_->server->Shutdown();
}

absl::StatusOr<std::unique_ptr<SimPickPlaceRig>> SimPickPlaceRig::Start() {
  auto impl = std::make_unique<Impl>();
  // The controller as clasp-controller runs against the simulator (--arm=sim).
  const ControllerServiceOptions options = SimControllerOptions();
  Impl* raw = impl.get();
  impl->controller = std::make_unique<ControllerServiceImpl>(
      [raw](const std::string& session) -> absl::StatusOr<std::unique_ptr<Arm>> {
        auto arm = std::make_unique<SimArm>(raw->self, session);
        RETURN_IF_ERROR(arm->Connect());
        return arm;
      },
      options);
  impl->server = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
  impl->server->AddService(&impl->simulator, "clasp.v1.SimulatorService");
  impl->server->AddService(impl->controller.get(), "clasp.v1.ControllerService");
  RETURN_IF_ERROR(impl->server->Start());
  impl->self = impl->server->InProcessChannel();
  impl->sim_stub = v1::SimulatorService::NewStub(impl->self);
  impl->ctl_stub = v1::ControllerService::NewStub(impl->self);
  return std::unique_ptr<SimPickPlaceRig>(new SimPickPlaceRig(std::move(impl)));
}

v1::SimulatorService::Stub& SimPickPlaceRig::simulator() { return *impl_->sim_stub; }
v1::ControllerService::Stub& SimPickPlaceRig::controller() { return *impl_->ctl_stub; }
std::shared_ptr<grpc::Channel> SimPickPlaceRig::channel() { return impl_->self; }

void SimPickPlaceRig::CloseSession(const std::string& session_id) {
  grpc::ClientContext ctx;
  v1::CloseSessionRequest close;
  close.set_session_id(session_id);
  v1::CloseSessionResponse resp;
  impl_->sim_stub->CloseSession(&ctx, close, &resp);
}

absl::StatusOr<SimPickPlaceRig::Prepared> SimPickPlaceRig::Prepare(
    ObjectClass cls, int placement, const PickPlaceOptions& options) {
  v1::SimulatorService::Stub& sim = *impl_->sim_stub;
  const sim::ObjectModel& model = sim::CatalogModel(cls);
  Prepared p;

  // A seeded random pose for the object, alone on the table.
  std::mt19937 rng(1000 * static_cast<int>(cls) + placement);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double x = 0.22 + 0.14 * unit(rng);
  const double y = -0.10 + 0.20 * unit(rng);
  const double yaw = -M_PI / 2 + M_PI * unit(rng);
  p.pose_xy_yaw = Eigen::Vector3d(x, y, yaw);
  v1::ResetRequest reset;
  auto* o = reset.mutable_spec()->add_objects();
  o->set_label(ObjectClassName(cls));
  o->set_x_m(x);
  o->set_y_m(y);
  o->set_yaw_rad(yaw);
  reset.set_episode_type(v1::EPISODE_TYPE_TASK);
  reset.mutable_camera()->set_width_px(options.camera_px);
  reset.mutable_camera()->set_height_px(options.camera_px);
  v1::ResetResponse rresp;
  {
    grpc::ClientContext ctx;
    RETURN_IF_ERROR(FromGrpc(sim.Reset(&ctx, reset, &rresp), "Reset"));
  }
  p.session_id = rresp.session_id();
  SessionCloser closer(&sim, rresp.session_id());
  ASSIGN_OR_RETURN(const Eigen::Isometry3d X_BO,
                   FromProtoPose(rresp.objects(0).x_base_object(), "x_base_object"));
  p.X_BO = X_BO;
  v1::RenderRequest rr;
  rr.set_session_id(rresp.session_id());
  rr.set_include_instance_ids(true);
  v1::RenderResponse frame;
  {
    grpc::ClientContext ctx;
    RETURN_IF_ERROR(FromGrpc(sim.Render(&ctx, rr, &frame), "Render"));
  }
  ASSIGN_OR_RETURN(const CameraModel camera, FromProtoCamera(frame.frame().camera(), "camera"));

  // The catalogue grasp as image contacts on the object's top surface.
  const Eigen::Vector3d p_BF = X_BO * model.grasp.p_OF;
  const double yaw_B = Yaw(X_BO) + model.grasp.jaw_yaw_O_rad;
  // TopDownRotation: yaw 0 closes the jaws along base +y.
  const Eigen::Vector3d jaw(-std::sin(yaw_B), std::cos(yaw_B), 0.0);
  const double half = 0.5 * model.grasp.width_m;
  Eigen::Vector3d top = p_BF;
  top.z() = model.height_m;
  GraspDecision d;
  d.target_id = 1;
  d.target_class = cls;
  d.grasp.p1_px = Project(camera, top - half * jaw);
  d.grasp.p2_px = Project(camera, top + half * jaw);
  d.width_m = model.grasp.width_m;
  d.category = CategoryOf(cls);
  d.zone = CategoryName(d.category);
  Zone& zone = p.zone;
  for (const Zone& z : impl_->zones) {
    if (z.category == d.category) zone = z;
  }

  v1::ExecuteGraspRequest& req = p.request;
  req.set_sim_session_id(rresp.session_id());
  *req.mutable_decision() = ToProtoDecision(d);
  *req.mutable_camera() = frame.frame().camera();
  *req.mutable_depth() = frame.frame().depth();
  *req.mutable_place_zone() = ToProtoZone(zone);

  // The target footprint as perception describes it, from the ground-truth instance mask.
  ASSIGN_OR_RETURN(const cv::Mat ids, FromProtoInstanceIds(frame.frame().instance_ids(), "ids"));
  ASSIGN_OR_RETURN(const cv::Mat depth_m, FromProtoDepth(frame.frame().depth(), "depth"));
  const cv::Mat mask = ids == 1;
  perception::FrameGeometry geometry;
  geometry.camera = camera;
  geometry.plane = perception::TablePlaneFromExtrinsics(camera.X_BC);
  geometry.depth_m = depth_m;
  geometry.height_m = perception::HeightAboveTable(depth_m, camera.intrinsics, geometry.plane);
  ASSIGN_OR_RETURN(const cv::Mat rgb, FromProtoColorImage(frame.frame().rgb(), "rgb"));
  ASSIGN_OR_RETURN(const ObjectInstance described,
                   perception::DescribeInstance(mask, rgb, geometry, {}, 1));
  // The visible centroid in the object's frame, to follow it after the place.
  p.p_OCentroid = X_BO.inverse() * described.p_BCentroid;
  if (options.send_footprint) {
    v1::TargetFootprint* f = req.mutable_target_footprint();
    f->mutable_centroid_px()->set_u_px(described.centroid_px.x());
    f->mutable_centroid_px()->set_v_px(described.centroid_px.y());
    f->set_principal_angle_rad(described.principal_angle_rad);
    f->set_length_m(described.length_m);
    f->set_width_m(described.width_m);
  }
  closer.Keep();
  return p;
}

absl::StatusOr<TrialResult> SimPickPlaceRig::RunTrial(ObjectClass cls, int placement,
                                                      const PickPlaceOptions& options) {
  v1::SimulatorService::Stub& sim = *impl_->sim_stub;
  TrialResult result;
  result.object_class = cls;
  result.placement = placement;
  ASSIGN_OR_RETURN(const Prepared p, Prepare(cls, placement, options));
  SessionCloser closer(&sim, p.session_id);
  result.pose_xy_yaw = p.pose_xy_yaw;
  const Zone& zone = p.zone;
  const v1::ExecuteGraspRequest& req = p.request;

  {
    grpc::ClientContext ctx;
    auto reader = impl_->ctl_stub->ExecuteGrasp(&ctx, req);
    v1::ExecuteGraspEvent e;
    bool first = true;
    while (reader->Read(&e)) {
      if (first) {
        result.place_point_B = Eigen::Vector3d(
            e.place_point_base_m().x(), e.place_point_base_m().y(), e.place_point_base_m().z());
        result.has_predicted_center = e.has_object_center_place_base_m();
        result.predicted_center_B =
            Eigen::Vector2d(e.object_center_place_base_m().x(), e.object_center_place_base_m().y());
        first = false;
      }
      if (e.phase() == v1::PHASE_CLOSE && e.status() != v1::PHASE_STATUS_STARTED) {
        result.grasped = e.object_grasped();
      }
      if (options.verbose) {
        std::printf("    %s %s opening %.4f grasped %d %s\n", v1::Phase_Name(e.phase()).c_str(),
                    v1::PhaseStatus_Name(e.status()).c_str(), e.jaw_opening_m(), e.object_grasped(),
                    e.message().c_str());
      }
    }
    const grpc::Status es = reader->Finish();
    result.executed = es.ok();
    if (!es.ok()) result.error = es.error_message();
  }
  {
    const Eigen::Vector2d local =
        Eigen::Rotation2Dd(-zone.yaw_rad) * (result.place_point_B.head<2>() - zone.center_B);
    result.place_point_in_zone = std::abs(local.x()) <= 0.5 * zone.size_m.x() + 1e-9 &&
                                 std::abs(local.y()) <= 0.5 * zone.size_m.y() + 1e-9;
  }

  v1::ScorePlacementRequest sreq;
  sreq.set_session_id(p.session_id);
  sreq.set_object_id(1);
  v1::ScorePlacementResponse score;
  {
    grpc::ClientContext ctx;
    RETURN_IF_ERROR(FromGrpc(sim.ScorePlacement(&ctx, sreq, &score), "ScorePlacement"));
  }
  result.placed = result.executed && score.in_correct_zone();
  result.correct_zone_iou = score.iou();
  v1::GetGroundTruthRequest gt_req;
  gt_req.set_session_id(p.session_id);
  v1::GetGroundTruthResponse gt;
  {
    grpc::ClientContext ctx;
    RETURN_IF_ERROR(FromGrpc(sim.GetGroundTruth(&ctx, gt_req, &gt), "GetGroundTruth"));
  }
  ASSIGN_OR_RETURN(const Eigen::Isometry3d X_BO_after,
                   FromProtoPose(gt.objects(0).x_base_object(), "x_base_object"));
  result.sim_steps = gt.step_index();
  result.center_to_zone_center_m = ((X_BO_after * p.p_OCentroid).head<2>() - zone.center_B).norm();
  return result;
}

absl::StatusOr<std::vector<ClassResult>> SimPickPlaceRig::RunAllClasses(
    int placements, const PickPlaceOptions& options, int threads) {
  std::vector<ClassResult> results(kNumObjectClasses);
  std::vector<absl::Status> errors(kNumObjectClasses);
  std::atomic<int> next{0};
  auto worker = [&] {
    for (int i = next++; i < kNumObjectClasses; i = next++) {
      ClassResult& r = results[i];
      r.object_class = static_cast<ObjectClass>(i + 1);
      for (int k = 0; k < placements; ++k) {
        absl::StatusOr<TrialResult> t = RunTrial(r.object_class, k, options);
        if (!t.ok()) {
          errors[i] = t.status();
          break;
        }
        r.placed += t->placed;
        r.trials.push_back(*t);
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < std::max(1, threads); ++t) pool.emplace_back(worker);
  for (std::thread& t : pool) t.join();
  for (const absl::Status& e : errors) RETURN_IF_ERROR(e);
  return results;
}

std::string FormatClassResults(const std::vector<ClassResult>& results) {
  std::string out = absl::StrFormat(
      "%-14s %s\n", "class",
      "placed / tried   centre-to-zone-centre mean / max (m)   sim steps mean / max");
  int placed = 0;
  int tried = 0;
  for (const ClassResult& r : results) {
    double sum = 0.0;
    double worst = 0.0;
    double steps = 0.0;
    int most_steps = 0;
    for (const TrialResult& t : r.trials) {
      sum += t.center_to_zone_center_m;
      worst = std::max(worst, t.center_to_zone_center_m);
      steps += t.sim_steps;
      most_steps = std::max(most_steps, t.sim_steps);
    }
    const int n = static_cast<int>(r.trials.size());
    absl::StrAppendFormat(&out,
                          "%-14s %2d / %-2d          %.3f / %.3f                      %.1f / %d\n",
                          ObjectClassName(r.object_class), r.placed, n, n > 0 ? sum / n : 0.0,
                          worst, n > 0 ? steps / n : 0.0, most_steps);
    for (const TrialResult& t : r.trials) {
      if (!t.placed) {
        absl::StrAppendFormat(&out, "  miss #%d at (%.3f, %.3f, %.2f rad): grasped %d%s%s\n",
                              t.placement, t.pose_xy_yaw.x(), t.pose_xy_yaw.y(), t.pose_xy_yaw.z(),
                              t.grasped, t.executed ? "" : ", error: ", t.error);
      }
    }
    placed += r.placed;
    tried += n;
  }
  absl::StrAppendFormat(&out, "%-14s %d / %d\n", "all", placed, tried);
  return out;
}

}  // namespace clasp::controller::testing
