#include "tests/coordinator/sort_evaluation.h"

#include <algorithm>
#include <map>
#include <mutex>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/data_files.h"
#include "services/common/status_macros.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/perception/perceiver.h"
#include "services/simulator/object_catalog.h"

namespace clasp::testing {
namespace {

using coordinator::CancelToken;

// Ground-truth object positions (base frame, metres) by simulator id.
std::map<int, Eigen::Vector3d> Positions(v1::SimulatorService::Stub& sim,
                                         const std::string& session) {
  grpc::ClientContext ctx;
  v1::GetGroundTruthRequest req;
  req.set_session_id(session);
  v1::GetGroundTruthResponse gt;
  std::map<int, Eigen::Vector3d> out;
  if (!sim.GetGroundTruth(&ctx, req, &gt).ok()) return out;
  for (const v1::ObjectState& o : gt.objects()) {
    const auto& p = o.x_base_object().position_m();
    out[o.id()] = Eigen::Vector3d(p.x(), p.y(), p.z());
  }
  return out;
}

// The robot's controller, with the world's ground truth read before and after every motion:
// every object but the one moved farthest (the carried one) that moved more than 1 cm counts
// as disturbed.
class WatchedController : public coordinator::Controller {
 public:
  WatchedController(std::shared_ptr<coordinator::Controller> inner,
                    std::shared_ptr<grpc::Channel> channel, std::string session)
      : inner_(std::move(inner)),
        sim_(v1::SimulatorService::NewStub(channel)),
        session_(std::move(session)) {}

  absl::StatusOr<coordinator::ExecutionResult> ExecuteGrasp(
      const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
      const Zone& zone, const coordinator::PlaceHints& place,
      const coordinator::ExecutionCallbacks& callbacks, absl::Time deadline,
      const CancelToken& cancel) override {
    const std::map<int, Eigen::Vector3d> before = Positions(*sim_, session_);
    absl::StatusOr<coordinator::ExecutionResult> r =
        inner_->ExecuteGrasp(decision, camera, depth, zone, place, callbacks, deadline, cancel);
    const std::map<int, Eigen::Vector3d> after = Positions(*sim_, session_);
    std::vector<double> moved;
    for (const auto& [id, p] : before) {
      auto it = after.find(id);
      if (it != after.end()) moved.push_back((it->second.head<2>() - p.head<2>()).norm());
    }
    std::sort(moved.rbegin(), moved.rend());
    std::lock_guard<std::mutex> lock(mu_);
    for (size_t i = 1; i < moved.size(); ++i) {
      max_m_ = std::max(max_m_, moved[i]);
      disturbed_ += moved[i] > 0.01;
    }
    return r;
  }
  absl::Status Sleep(absl::Time deadline, const CancelToken& cancel) override {
    return inner_->Sleep(deadline, cancel);
  }
  absl::Status Stop() override { return inner_->Stop(); }

  std::pair<int, double> TakeDisturbance() {
    std::lock_guard<std::mutex> lock(mu_);
    return {std::exchange(disturbed_, 0), std::exchange(max_m_, 0.0)};
  }

 private:
  std::shared_ptr<coordinator::Controller> inner_;
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  const std::string session_;
  std::mutex mu_;
  int disturbed_ = 0;
  double max_m_ = 0.0;
};

// Every event as one line, for failure messages.
class TextSink : public coordinator::EventSink {
 public:
  void Emit(coordinator::TaskEvent e) override {
    std::lock_guard<std::mutex> lock(mu_);
    absl::StrAppend(&text_, "#", e.object_index, ".", e.attempt, " ",
                    coordinator::EventStageName(e.stage), e.speculative ? " (spec)" : "", " ",
                    e.inputs, " -> ", e.decision, e.message.empty() ? "" : " | ", e.message,
                    e.rationale.empty() ? "" : " || ", e.rationale, "\n");
  }
  std::string text() {
    std::lock_guard<std::mutex> lock(mu_);
    return text_;
  }

 private:
  std::mutex mu_;
  std::string text_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<SortEvaluation>> SortEvaluation::Start(int camera_px) {
  ASSIGN_OR_RETURN(const std::string model, FindDataFile(CLASP_PERCEPTION_MODEL_NAME));
  InProcessStackOptions options;
  ASSIGN_OR_RETURN(options.perceiver, perception::Perceiver::FromModelFile(model));
  std::unique_ptr<SortEvaluation> eval(new SortEvaluation());
  ASSIGN_OR_RETURN(eval->stack_, InProcessStack::Start(std::move(options)));
  const std::shared_ptr<grpc::Channel>& self = eval->stack_->channel();
  const coordinator::ServiceChannels channels{self, self, self, self, self};
  ASSIGN_OR_RETURN(const coordinator::SimSession session,
                   coordinator::SimScenePreparer::CreateSession(self, camera_px));
  eval->session_id_ = session.id;
  eval->stages_ = coordinator::SimRobotStages("sim-0", session, channels, camera_px);
  eval->stages_.controller =
      std::make_shared<WatchedController>(eval->stages_.controller, self, session.id);
  return eval;
}

v1::RobotSpec SortEvaluation::RandomScene(int64_t seed, int objects) {
  v1::RobotSpec spec;
  spec.mutable_sim_random()->set_seed(seed);
  spec.mutable_sim_random()->set_num_objects(objects);
  return spec;
}

v1::RobotSpec SortEvaluation::ClutterScene(ObjectClass target, int variant, double gap_m) {
  const auto half = [](ObjectClass c) { return sim::CatalogModel(c).footprint_half_extents_m; };
  const auto place = [](v1::SceneSpec* spec, ObjectClass c, double x_m, double y_m,
                        double yaw_rad) {
    v1::ObjectPlacement* p = spec->add_objects();
    p->set_label(ObjectClassName(c));
    p->set_x_m(x_m);
    p->set_y_m(y_m);
    p->set_yaw_rad(yaw_rad);
  };
  // Neighbours: three other classes, a different trio for each variant.
  const int t = static_cast<int>(target);
  std::vector<ObjectClass> neighbours;
  for (int k = 1; neighbours.size() < 3; ++k) {
    const int c = (t - 1 + k * (variant + 2)) % kNumObjectClasses + 1;
    const ObjectClass oc = static_cast<ObjectClass>(c);
    if (oc != target && std::find(neighbours.begin(), neighbours.end(), oc) == neighbours.end()) {
      neighbours.push_back(oc);
    }
  }
  v1::RobotSpec robot;
  v1::SceneSpec* spec = robot.mutable_sim_spec();
  const Eigen::Vector2d p_t(0.28, 0.0);
  const Eigen::Vector2d h_t = half(target);
  place(spec, target, p_t.x(), p_t.y(), 0.0);
  place(spec, neighbours[0], p_t.x() + h_t.x() + gap_m + half(neighbours[0]).x(), p_t.y(), 0.0);
  // The side neighbours flush with the target's +x edge, so that they stay clear of the +x
  // neighbour whatever their sizes, and turned to lie along y when longer in x: a long tool
  // flush with the edge would otherwise reach back into the robot's base.
  for (int side : {1, 2}) {
    Eigen::Vector2d h_n = half(neighbours[side]);
    const bool turned = h_n.x() > h_n.y();
    if (turned) h_n = Eigen::Vector2d(h_n.y(), h_n.x());
    const double sign = side == 1 ? 1.0 : -1.0;
    place(spec, neighbours[side], p_t.x() + h_t.x() - h_n.x(),
          p_t.y() + sign * (h_t.y() + gap_m + h_n.y()), turned ? M_PI / 2 : 0.0);
  }
  return robot;
}

SortTaskFigures SortEvaluation::Run(const v1::RobotSpec& robot, const std::string& instruction,
                                    const coordinator::LoopOptions& options,
                                    const std::string& target_label) {
  SortTaskFigures f;
  f.scene = robot.has_sim_random() ? absl::StrCat("seed ", robot.sim_random().seed()) : "spec";
  const absl::Time start = absl::Now();
  if (absl::Status s = stages_.prepare(robot.SerializeAsString(), start + absl::Minutes(1));
      !s.ok()) {
    f.ok = false;
    f.summary = absl::StrCat("setup: ", s.ToString());
    return f;
  }
  auto* watched = static_cast<WatchedController*>(stages_.controller.get());
  watched->TakeDisturbance();
  TextSink sink;
  absl::StatusOr<coordinator::LoopResult> r =
      coordinator::RunClosedLoop(stages_, instruction, options, &sink, nullptr, CancelToken());
  f.events = sink.text();
  f.elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);
  std::tie(f.disturbed, f.max_disturbance_m) = watched->TakeDisturbance();
  if (!r.ok()) {
    f.ok = false;
    f.summary = r.status().ToString();
  } else {
    f.summary = r->summary;
    f.reported_success = r->succeeded;
    f.reported_total = static_cast<int>(r->objects.size());
    for (const coordinator::ObjectResult& o : r->objects) {
      f.reported_placed += o.outcome == coordinator::ObjectOutcome::kPlaced;
    }
    for (const coordinator::AttemptRecord& a : r->attempts) {
      absl::StrAppend(&f.trace, a.DebugString(), "\n");
    }
  }
  // Ground truth now.
  auto sim = v1::SimulatorService::NewStub(stack_->channel());
  grpc::ClientContext ctx;
  v1::GetGroundTruthRequest req;
  req.set_session_id(session_id_);
  v1::GetGroundTruthResponse gt;
  if (grpc::Status s = sim->GetGroundTruth(&ctx, req, &gt); !s.ok()) {
    f.ok = false;
    absl::StrAppend(&f.summary, "; ground truth: ", s.error_message());
    return f;
  }
  f.sim_time_s = gt.sim_time_s();  // the reset started the episode's clock
  for (const v1::ObjectState& o : gt.objects()) {
    grpc::ClientContext sctx;
    v1::ScorePlacementRequest score_req;
    score_req.set_session_id(session_id_);
    score_req.set_object_id(o.id());
    v1::ScorePlacementResponse score;
    if (!sim->ScorePlacement(&sctx, score_req, &score).ok()) continue;
    if (!target_label.empty() && o.label() != target_label) {
      f.others_off_table += score.removed();
      continue;
    }
    ++f.objects;
    f.in_zone += score.in_correct_zone() && !score.removed();
    f.off_table += score.removed();
    absl::StrAppendFormat(&f.trace, "gt %d %s (%.3f,%.3f) in_zone=%d removed=%d\n", o.id(),
                          o.label(), o.x_base_object().position_m().x(),
                          o.x_base_object().position_m().y(), score.in_correct_zone(),
                          score.removed());
  }
  return f;
}

absl::Status SortEvaluation::SaveView(const std::string& png_path) {
  ASSIGN_OR_RETURN(coordinator::Frame frame,
                   stages_.camera->Capture(absl::Now() + absl::Seconds(10), CancelToken()));
  cv::Mat bgr;
  cv::cvtColor(frame.rgb, bgr, cv::COLOR_RGB2BGR);
  if (!cv::imwrite(png_path, bgr)) return absl::InternalError("cannot write " + png_path);
  return absl::OkStatus();
}

std::string FiguresLine(const SortTaskFigures& f) {
  return absl::StrFormat(
      "%s: %d/%d in zone (%d off table), reported %d/%d%s%s, %d disturbed (max %.3f m), %.1f s: "
      "%s",
      f.scene, f.in_zone, f.objects, f.off_table, f.reported_placed, f.reported_total,
      f.reported_success ? " success" : " failed", f.counts_match() ? "" : " COUNTS DIFFER",
      f.disturbed, f.max_disturbance_m, f.elapsed_s, f.summary);
}

}  // namespace clasp::testing
