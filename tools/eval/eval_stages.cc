#include "tools/eval/eval_stages.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "services/reasoner/reasoner_config.h"

namespace clasp::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A blocking call with a deadline; errors prefixed with `what`.
template <typename Fn>
absl::Status Call(absl::Time deadline, const char* what, Fn&& call) {
  grpc::ClientContext ctx;
  if (deadline != absl::InfiniteFuture()) ctx.set_deadline(absl::ToChronoTime(deadline));
  const grpc::Status s = call(ctx);
  if (s.ok()) return absl::OkStatus();
  const absl::Status status = FromGrpcStatus(s);
  return absl::Status(status.code(), absl::StrCat(what, ": ", status.message()));
}

// Metres per pixel at the target's perceived top (its 3D centroid seen from the camera).
double MetresPerPixel(const Scene& scene, const ObjectInstance& o) {
  const Eigen::Vector3d p_C = scene.camera.X_BC.inverse() * o.p_BCentroid;
  const double fx = scene.camera.intrinsics.fx_px;
  return p_C.z() > 1e-6 && fx > 0.0 ? p_C.z() / fx : 0.0;
}

const ObjectInstance* FindObject(const Scene& scene, int id) {
  for (const ObjectInstance& o : scene.objects) {
    if (o.id == id) return &o;
  }
  return nullptr;
}

}  // namespace

absl::StatusOr<Judgement> NoFeedbackJudger::Judge(const Scene&, const Scene&, const GraspDecision&,
                                                  double, const std::vector<Zone>&, absl::Time,
                                                  const coordinator::CancelToken&) {
  Judgement j;
  j.verdict = Verdict::kSuccess;
  j.rationale = "judger off (ablation): no diagnosis";
  return j;
}

absl::StatusOr<Judgement> NoCorrectionJudger::Judge(const Scene& before, const Scene& after,
                                                    const GraspDecision& decision,
                                                    double final_finger_opening_m,
                                                    const std::vector<Zone>& zones,
                                                    absl::Time deadline,
                                                    const coordinator::CancelToken& cancel) {
  ASSIGN_OR_RETURN(Judgement j, inner_->Judge(before, after, decision, final_finger_opening_m,
                                              zones, deadline, cancel));
  j.correction = GraspCorrection{};
  return j;
}

absl::StatusOr<Judgement> PlantedVerdictJudger::Judge(const Scene&, const Scene&,
                                                      const GraspDecision&, double,
                                                      const std::vector<Zone>&, absl::Time,
                                                      const coordinator::CancelToken&) {
  Judgement j;
  j.verdict = Verdict::kSuccess;
  j.rationale = "planted verdict (test fault): SUCCESS whatever happened";
  j.placed_in_correct_zone = true;
  return j;
}

absl::StatusOr<GraspDecision> DepthlessReasoner::Reason(const Scene& scene, int target_id,
                                                        const std::string& instruction,
                                                        const coordinator::FeedbackMemory& memory,
                                                        absl::Time deadline,
                                                        const coordinator::CancelToken& cancel) {
  Scene without_depth = scene;
  without_depth.depth = cv::Mat();
  // The memory's scenes are what the reasoner maps failed grasps through; strip them alike.
  coordinator::FeedbackMemory stripped = memory;
  for (coordinator::Feedback& f : stripped) {
    if (f.before == nullptr) continue;
    auto copy = std::make_shared<Scene>(*f.before);
    copy->depth = cv::Mat();
    f.before = std::move(copy);
  }
  return inner_->Reason(without_depth, target_id, instruction, stripped, deadline, cancel);
}

absl::StatusOr<GraspDecision> CentroidAxisReasoner::Reason(
    const Scene& scene, int target_id, const std::string& instruction,
    const coordinator::FeedbackMemory& memory, absl::Time deadline,
    const coordinator::CancelToken& cancel) {
  // Zone and category as the system would choose them; only the grasp is the baseline's.
  ASSIGN_OR_RETURN(GraspDecision d,
                   inner_->Reason(scene, target_id, instruction, memory, deadline, cancel));
  const ObjectInstance* o = FindObject(scene, target_id);
  if (o == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat("target_id ", target_id, " not in the scene"));
  }
  const double m_per_px = MetresPerPixel(scene, *o);
  if (m_per_px <= 0.0) {
    return absl::FailedPreconditionError(
        absl::StrCat("target ", target_id, ": no 3D centroid for the centroid baseline"));
  }
  // Jaws across the principal (long) axis, centred on the mask centroid.
  const double closing_rad = o->principal_angle_rad + kPi / 2.0;
  const Eigen::Vector2d dir(std::cos(closing_rad), std::sin(closing_rad));
  // A point-and-angle method says nothing about the width: the perceived extent, clamped to
  // what the jaws take, so that the controller executes the grasp rather than refusing it.
  const reasoner::GripperConfig gripper;
  const double width_m =
      std::clamp(o->width_m, gripper.min_object_width_m, gripper.max_object_width_m);
  const double half_px = 0.5 * width_m / m_per_px;
  d.grasp.p1_px = o->centroid_px - half_px * dir;
  d.grasp.p2_px = o->centroid_px + half_px * dir;
  d.width_m = width_m;
  d.alternatives.clear();
  d.rationale = "baseline: centroid and principal axis (no antipodal or semantic search)";
  return d;
}

absl::StatusOr<GraspDecision> BadGraspReasoner::Reason(const Scene& scene, int target_id,
                                                       const std::string& instruction,
                                                       const coordinator::FeedbackMemory& memory,
                                                       absl::Time deadline,
                                                       const coordinator::CancelToken& cancel) {
  ASSIGN_OR_RETURN(GraspDecision d,
                   inner_->Reason(scene, target_id, instruction, memory, deadline, cancel));
  const ObjectInstance* o = FindObject(scene, target_id);
  const double m_per_px = o != nullptr ? MetresPerPixel(scene, *o) : 0.0;
  if (m_per_px <= 0.0) return absl::FailedPreconditionError("bad-grasp fault: no scale");
  // Move both contacts off the object along the closing line: the jaws close on nothing.
  const Eigen::Vector2d axis = (d.grasp.p2_px - d.grasp.p1_px).normalized();
  const Eigen::Vector2d shift = (offset_m_ / m_per_px) * axis;
  d.grasp.p1_px += shift;
  d.grasp.p2_px += shift;
  d.alternatives.clear();
  d.rationale = "planted fault: grasp moved off the object";
  return d;
}

absl::StatusOr<coordinator::PerceptionResult> PlantedPlacementPerception::Perceive(
    const coordinator::Frame& frame, const std::string& instruction, absl::Time deadline,
    const coordinator::CancelToken& cancel) {
  ASSIGN_OR_RETURN(coordinator::PerceptionResult r,
                   inner_->Perceive(frame, instruction, deadline, cancel));
  int call = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    call = ++calls_;
  }
  if (call < 2) return r;
  for (ObjectInstance& o : r.scene.objects) {
    if (o.best_class != target_) continue;
    for (const Zone& z : r.scene.zones) {
      if (z.category == CategoryOf(target_)) o.p_BCentroid.head<2>() = z.center_B;
    }
  }
  return r;
}

TruthRecordingController::TruthRecordingController(std::shared_ptr<coordinator::Controller> inner,
                                                   std::shared_ptr<grpc::Channel> simulator,
                                                   std::string session_id)
    : inner_(std::move(inner)),
      sim_(v1::SimulatorService::NewStub(simulator)),
      session_id_(std::move(session_id)) {}

void TruthRecordingController::SetTarget(int sim_object_id) {
  std::lock_guard<std::mutex> lock(mu_);
  target_ = sim_object_id;
  truths_.clear();
}

absl::StatusOr<coordinator::ExecutionResult> TruthRecordingController::ExecuteGrasp(
    const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
    const Zone& zone, const coordinator::PlaceHints& place,
    const coordinator::ExecutionCallbacks& callbacks, absl::Time deadline,
    const coordinator::CancelToken& cancel) {
  absl::StatusOr<coordinator::ExecutionResult> r =
      inner_->ExecuteGrasp(decision, camera, depth, zone, place, callbacks, deadline, cancel);
  if (!r.ok()) return r;
  int target = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    target = target_;
  }
  AttemptTruth t;
  if (target != 0) {
    absl::StatusOr<AttemptTruth> scored = ScoreObject(*sim_, session_id_, target);
    if (scored.ok()) t = *scored;
  }
  std::lock_guard<std::mutex> lock(mu_);
  truths_.push_back(t);
  return r;
}

std::vector<AttemptTruth> TruthRecordingController::truths() const {
  std::lock_guard<std::mutex> lock(mu_);
  return truths_;
}

OraclePerception::OraclePerception(std::shared_ptr<grpc::Channel> simulator,
                                   std::shared_ptr<grpc::Channel> perception,
                                   std::string session_id)
    : sim_(v1::SimulatorService::NewStub(simulator)),
      perception_(v1::PerceptionService::NewStub(perception)),
      session_id_(std::move(session_id)) {}

absl::StatusOr<coordinator::PerceptionResult> OraclePerception::Perceive(
    const coordinator::Frame& frame, const std::string& instruction, absl::Time deadline,
    const coordinator::CancelToken&) {
  // The world is at rest between the loop's capture and this call: a second render gives
  // the instance ids of the same view, and the ground truth their labels.
  v1::RenderRequest render;
  render.set_session_id(session_id_);
  render.set_width_px(frame.rgb.cols);
  render.set_height_px(frame.rgb.rows);
  render.set_include_instance_ids(true);
  v1::RenderResponse rendered;
  RETURN_IF_ERROR(Call(deadline, "oracle render", [&](grpc::ClientContext& ctx) {
    return sim_->Render(&ctx, render, &rendered);
  }));
  v1::GetGroundTruthRequest gt_req;
  gt_req.set_session_id(session_id_);
  v1::GetGroundTruthResponse gt;
  RETURN_IF_ERROR(Call(deadline, "oracle ground truth", [&](grpc::ClientContext& ctx) {
    return sim_->GetGroundTruth(&ctx, gt_req, &gt);
  }));
  v1::PerceiveRequest req;
  RETURN_IF_ERROR(
      SetProtoFrame(frame.rgb, frame.depth, frame.camera, FrameEncoding{}, req.mutable_frame()));
  *req.mutable_frame()->mutable_instance_ids() = rendered.frame().instance_ids();
  req.set_instruction(instruction);
  for (const Zone& z : frame.zones) *req.add_zones() = ToProtoZone(z);
  req.set_backend(v1::PERCEPTION_BACKEND_ORACLE);
  for (const v1::ObjectState& o : gt.objects()) (*req.mutable_oracle_labels())[o.id()] = o.label();
  v1::PerceiveResponse resp;
  const absl::Status called = Call(deadline, "oracle perceive", [&](grpc::ClientContext& ctx) {
    return perception_->Perceive(&ctx, req, &resp);
  });
  coordinator::PerceptionResult out;
  out.scene.rgb = frame.rgb;
  out.scene.depth = frame.depth;
  out.scene.camera = frame.camera;
  out.scene.zones = frame.zones;
  out.image_id = frame.image_id;
  if (absl::IsNotFound(called)) return out;  // target not seen
  RETURN_IF_ERROR(called);
  for (int i = 0; i < resp.scene().objects_size(); ++i) {
    ASSIGN_OR_RETURN(ObjectInstance o,
                     FromProtoObject(resp.scene().objects(i), frame.rgb.cols, frame.rgb.rows,
                                     absl::StrCat("oracle.objects[", i, "]")));
    out.scene.objects.push_back(std::move(o));
  }
  out.scene.summary = resp.scene().summary();
  for (const v1::TargetCandidate& c : resp.candidates()) out.candidate_ids.push_back(c.object_id());
  out.server_compute_s = resp.server_compute_s();
  return out;
}

absl::StatusOr<AttemptTruth> ScoreObject(v1::SimulatorService::Stub& sim,
                                         const std::string& session_id, int object_id) {
  v1::ScorePlacementRequest req;
  req.set_session_id(session_id);
  req.set_object_id(object_id);
  v1::ScorePlacementResponse resp;
  RETURN_IF_ERROR(
      Call(absl::Now() + absl::Seconds(30), "score placement",
           [&](grpc::ClientContext& ctx) { return sim.ScorePlacement(&ctx, req, &resp); }));
  AttemptTruth t;
  t.in_correct_zone = resp.in_correct_zone();
  t.removed = resp.removed();
  t.iou = resp.iou();
  return t;
}

}  // namespace clasp::eval
