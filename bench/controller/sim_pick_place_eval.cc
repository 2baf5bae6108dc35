// Pick-and-place with ground-truth grasps through the controller service on simulated arms:
// for each of the 15 classes and N random placements, the catalogue's grasp is turned into
// an image decision (as the reasoner would send it), executed by ControllerService over
// SimArm, and scored by the simulator (placed in the correct zone). Prints per-class figures.
//
//   sim_pick_place_eval [placements per class, default 10]

#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/simulator/grpc/simulator_service.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"

namespace {

using namespace clasp;  // NOLINT

// Projects a base-frame point into the image.
Eigen::Vector2d Project(const CameraModel& camera, const Eigen::Vector3d& p_B) {
  return ProjectToPixel(camera.intrinsics, camera.X_BC.inverse() * p_B).value();
}

}  // namespace

int main(int argc, char** argv) {
  const int placements = argc > 1 ? std::atoi(argv[1]) : 10;
  sim::SimulatorServiceImpl simulator;
  std::shared_ptr<grpc::Channel> self;
  controller::ControllerServiceOptions options;
  options.executor.pacing = controller::ExecutorOptions::Pacing::kBackend;
  options.executor.empty_grasp_margin_m = controller::kSimEmptyGraspMargin_m;
  options.planner.finger_pad_thickness_m = 0.008;
  options.planner.envelope.min_fingertip_height_m = controller::kSimMinFingertipHeight_m;
  options.pix2base.min_fingertip_height_m = controller::kSimMinFingertipHeight_m;
  controller::ControllerServiceImpl controller(
      [&self](const std::string& session) -> absl::StatusOr<std::unique_ptr<controller::Arm>> {
        auto arm = std::make_unique<controller::SimArm>(self, session);
        RETURN_IF_ERROR(arm->Connect());
        return arm;
      },
      options);
  GrpcServer server(ServerOptions{"127.0.0.1", 0, absl::Seconds(1)});
  server.AddService(&simulator, "clasp.v1.SimulatorService");
  server.AddService(&controller, "clasp.v1.ControllerService");
  if (!server.Start().ok()) return 1;
  self = server.InProcessChannel();
  auto sim_stub = v1::SimulatorService::NewStub(self);
  auto ctl_stub = v1::ControllerService::NewStub(self);
  const std::vector<Zone> zones = sim::DefaultZones();

  int total_ok = 0;
  int total = 0;
  std::printf("%-14s placed / tried\n", "class");
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    const ObjectClass cls = static_cast<ObjectClass>(c);
    const sim::ObjectModel& model = sim::CatalogModel(cls);
    int ok = 0;
    for (int k = 0; k < placements; ++k) {
      // A random pose for the object (seeded), alone on the table.
      std::srand(1000 * c + k);
      const double x = 0.22 + 0.14 * (std::rand() / double(RAND_MAX));
      const double y = -0.10 + 0.20 * (std::rand() / double(RAND_MAX));
      const double yaw = -M_PI / 2 + M_PI * (std::rand() / double(RAND_MAX));
      grpc::ClientContext rctx;
      v1::ResetRequest reset;
      auto* o = reset.mutable_spec()->add_objects();
      o->set_label(ObjectClassName(cls));
      o->set_x_m(x);
      o->set_y_m(y);
      o->set_yaw_rad(yaw);
      reset.set_episode_type(v1::EPISODE_TYPE_TASK);
      reset.mutable_camera()->set_width_px(512);
      reset.mutable_camera()->set_height_px(512);
      v1::ResetResponse rresp;
      if (!sim_stub->Reset(&rctx, reset, &rresp).ok()) continue;
      ++total;
      const Eigen::Isometry3d X_BO = FromProtoPose(rresp.objects(0).x_base_object(), "o").value();
      grpc::ClientContext fctx;
      v1::RenderRequest rr;
      rr.set_session_id(rresp.session_id());
      v1::RenderResponse frame;
      if (!sim_stub->Render(&fctx, rr, &frame).ok()) continue;
      const CameraModel camera = FromProtoCamera(frame.frame().camera(), "camera").value();

      // The catalogue grasp as image contacts on the object's top surface.
      const Eigen::Vector3d p_BF = X_BO * model.grasp.p_OF;
      const double yaw_B = std::atan2(X_BO.linear()(1, 0), X_BO.linear()(0, 0)) +
                           model.grasp.jaw_yaw_O_rad;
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
      Zone zone;
      for (const Zone& z : zones) {
        if (z.category == d.category) zone = z;
      }
      grpc::ClientContext ectx;
      v1::ExecuteGraspRequest req;
      req.set_sim_session_id(rresp.session_id());
      *req.mutable_decision() = ToProtoDecision(d);
      *req.mutable_camera() = frame.frame().camera();
      *req.mutable_depth() = frame.frame().depth();
      *req.mutable_place_zone() = ToProtoZone(zone);
      auto reader = ctl_stub->ExecuteGrasp(&ectx, req);
      v1::ExecuteGraspEvent e;
      while (reader->Read(&e)) {
        if (std::getenv("CLASP_EVAL_VERBOSE") != nullptr) {
          std::printf("    %s %s opening %.4f grasped %d z %.4f %s\n", v1::Phase_Name(e.phase()).c_str(),
                      v1::PhaseStatus_Name(e.status()).c_str(), e.jaw_opening_m(),
                      e.object_grasped(), e.grasp_point_base_m().z(), e.message().c_str());
        }
      }
      const grpc::Status es = reader->Finish();
      grpc::ClientContext sctx;
      v1::ScorePlacementRequest sreq;
      sreq.set_session_id(rresp.session_id());
      sreq.set_object_id(1);
      v1::ScorePlacementResponse score;
      const bool placed = es.ok() && sim_stub->ScorePlacement(&sctx, sreq, &score).ok() &&
                          score.in_correct_zone();
      if (!es.ok()) std::printf("  %s #%d: %s\n", ObjectClassName(cls), k, es.error_message().c_str());
      ok += placed;
      grpc::ClientContext cctx;
      v1::CloseSessionRequest close;
      close.set_session_id(rresp.session_id());
      v1::CloseSessionResponse cresp;
      sim_stub->CloseSession(&cctx, close, &cresp);
    }
    total_ok += ok;
    std::printf("%-14s %d / %d\n", ObjectClassName(cls), ok, placements);
  }
  std::printf("all            %d / %d\n", total_ok, total);
  server.Shutdown();
  return 0;
}
