#include "tools/eval/eval_harness.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/perception/perceiver.h"
#include "services/reasoner/grpc/reasoner_service.h"
#include "services/reasoner/reasoner.h"
#include "tools/in_process_stack.h"

namespace clasp::eval {

using coordinator::CancelToken;

struct EvalHarness::Session {
  std::string id;
};

const char* SensingProfileName(SensingProfile p) {
  return p == SensingProfile::kRealistic ? "realistic" : "ideal";
}

const char* MethodName(Method m) {
  switch (m) {
    case Method::kClasp:
      return "clasp";
    case Method::kCentroidAxis:
      return "centroid_axis";
    case Method::kGeometryOnly:
      return "geometry_only";
    case Method::kVlm:
      return "vlm";
  }
  return "unknown";
}

std::string TrialInstruction(const TrialSpec& spec) {
  if (spec.sort) return "put every object in its zone";
  return absl::StrCat("put the ", ObjectClassName(spec.scene_classes.front()), " in its zone");
}

namespace {

// A reasoner server of its own (a backend the in-process stack does not serve).
absl::Status StartReasonerServer(std::unique_ptr<reasoner::ReasonerServiceImpl> impl,
                                 std::unique_ptr<reasoner::ReasonerServiceImpl>* impl_out,
                                 std::unique_ptr<GrpcServer>* server_out,
                                 std::shared_ptr<grpc::Channel>* channel_out) {
  *impl_out = std::move(impl);
  *server_out = std::make_unique<GrpcServer>(ServerOptions{});
  (*server_out)->AddService(impl_out->get(), "clasp.v1.ReasonerService");
  RETURN_IF_ERROR((*server_out)->Start());
  *channel_out = (*server_out)->InProcessChannel();
  return absl::OkStatus();
}

template <typename Fn>
absl::Status Call(const char* what, Fn&& call) {
  grpc::ClientContext ctx;
  ctx.set_deadline(absl::ToChronoTime(absl::Now() + absl::Seconds(60)));
  const grpc::Status s = call(ctx);
  if (s.ok()) return absl::OkStatus();
  const absl::Status status = FromGrpcStatus(s);
  return absl::Status(status.code(), absl::StrCat(what, ": ", status.message()));
}

bool HasFault(const TrialSpec& spec, Fault f) {
  return std::find(spec.faults.begin(), spec.faults.end(), f) != spec.faults.end();
}

v1::SensingProfile ToProto(SensingProfile p) {
  return p == SensingProfile::kRealistic ? v1::SENSING_PROFILE_REALISTIC
                                         : v1::SENSING_PROFILE_IDEAL;
}

}  // namespace

absl::StatusOr<std::unique_ptr<EvalHarness>> EvalHarness::Start(const HarnessOptions& options) {
  if (options.sessions < 1 || options.sessions > 32) {
    return absl::InvalidArgumentError(
        absl::StrCat("sessions must be in 1..32, got ", options.sessions));
  }
  std::unique_ptr<EvalHarness> h(new EvalHarness());
  h->options_ = options;
  InProcessStackOptions stack_options;
  if (!options.perception_model.empty()) {
    ASSIGN_OR_RETURN(stack_options.perceiver,
                     perception::Perceiver::FromModelFile(options.perception_model));
  }
  ASSIGN_OR_RETURN(h->stack_, InProcessStack::Start(std::move(stack_options)));

  // Geometry-only baseline: the same antipodal search with the semantic energy weighted 0.
  reasoner::ReasonerConfig geometry;
  geometry.weights.lambda_geo = 1.0;
  geometry.weights.lambda_sem = 0.0;
  ASSIGN_OR_RETURN(std::unique_ptr<reasoner::Reasoner> geometry_reasoner,
                   reasoner::Reasoner::Create(geometry));
  RETURN_IF_ERROR(
      StartReasonerServer(std::make_unique<reasoner::ReasonerServiceImpl>(
                              std::move(geometry_reasoner), nullptr, reasoner::Backend::kAnalytic),
                          &h->geometry_reasoner_, &h->geometry_server_, &h->geometry_channel_));
  if (options.vlm) {
    reasoner::ReasonerConfig vlm;
    vlm.backend = reasoner::Backend::kVlm;
    vlm.vlm = *options.vlm;
    ASSIGN_OR_RETURN(std::unique_ptr<reasoner::Reasoner> vlm_reasoner,
                     reasoner::Reasoner::Create(vlm));
    ASSIGN_OR_RETURN(std::unique_ptr<reasoner::Reasoner> analytic,
                     reasoner::Reasoner::Create(reasoner::ReasonerConfig{}));
    RETURN_IF_ERROR(StartReasonerServer(
        std::make_unique<reasoner::ReasonerServiceImpl>(
            std::move(analytic), std::move(vlm_reasoner), reasoner::Backend::kVlm),
        &h->vlm_reasoner_, &h->vlm_server_, &h->vlm_channel_));
  }
  for (int i = 0; i < options.sessions; ++i) {
    ASSIGN_OR_RETURN(coordinator::SimSession s, coordinator::SimScenePreparer::CreateSession(
                                                    h->stack_->channel(), options.camera_px));
    auto session = std::make_unique<Session>();
    session->id = s.id;
    h->free_.push_back(session.get());
    h->sessions_.push_back(std::move(session));
  }
  return h;
}

EvalHarness::~EvalHarness() {
  if (vlm_server_) vlm_server_->Shutdown();
  if (geometry_server_) geometry_server_->Shutdown();
  if (stack_) stack_->server().Shutdown();
}

EvalHarness::Session* EvalHarness::Acquire() {
  std::unique_lock<std::mutex> lock(mu_);
  free_cv_.wait(lock, [this] { return !free_.empty(); });
  Session* s = free_.back();
  free_.pop_back();
  return s;
}

void EvalHarness::Release(Session* s) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    free_.push_back(s);
  }
  free_cv_.notify_one();
}

absl::StatusOr<TrialResult> EvalHarness::Run(const TrialSpec& spec) {
  if (spec.scene_classes.empty()) {
    return absl::InvalidArgumentError("spec.scene_classes is empty");
  }
  if (spec.max_attempts < 1 || spec.max_attempts > 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("spec.max_attempts must be in 1..10, got ", spec.max_attempts));
  }
  if (spec.method == Method::kVlm && !vlm_available()) {
    return absl::FailedPreconditionError("method vlm: no VLM endpoint configured");
  }
  Session* session = Acquire();
  struct Releaser {
    EvalHarness* h;
    Session* s;
    ~Releaser() { h->Release(s); }
  } releaser{this, session};

  const std::shared_ptr<grpc::Channel>& channel = stack_->channel();
  auto sim = v1::SimulatorService::NewStub(channel);
  TrialResult result;
  result.spec = spec;
  result.objects_total = spec.sort ? static_cast<int>(spec.scene_classes.size()) : 1;
  result.correct_zone = CategoryName(CategoryOf(spec.scene_classes.front()));

  // The trial's world: the simulator's seeded layout of exactly these classes.
  v1::ResetRequest reset;
  reset.set_session_id(session->id);
  reset.mutable_random()->set_seed(static_cast<int64_t>(spec.seed));
  for (ObjectClass c : spec.scene_classes) reset.mutable_random()->add_labels(ObjectClassName(c));
  if (!spec.sort) reset.set_target_label(ObjectClassName(spec.scene_classes.front()));
  reset.set_episode_type(v1::EPISODE_TYPE_TASK);
  reset.mutable_camera()->set_width_px(options_.camera_px);
  reset.mutable_camera()->set_height_px(options_.camera_px);
  reset.set_sensing_profile(ToProto(spec.profile));
  v1::ResetResponse reset_resp;
  RETURN_IF_ERROR(Call(
      "reset", [&](grpc::ClientContext& ctx) { return sim->Reset(&ctx, reset, &reset_resp); }));
  std::vector<Zone> zones;
  for (int i = 0; i < reset_resp.zones_size(); ++i) {
    ASSIGN_OR_RETURN(Zone z,
                     FromProtoZone(reset_resp.zones(i), absl::StrCat("reset.zones[", i, "]")));
    zones.push_back(std::move(z));
  }
  const int target_sim_id = spec.sort ? 0 : reset_resp.target_id();

  // The stages of this configuration.
  coordinator::RobotStages stages;
  stages.robot_name = session->id;
  auto camera = std::make_shared<coordinator::SimCamera>(channel, session->id, options_.camera_px,
                                                         options_.camera_px, zones);
  stages.camera = camera;
  if (spec.oracle_perception) {
    stages.perception = std::make_shared<OraclePerception>(channel, channel, session->id);
  } else {
    stages.perception = std::make_shared<coordinator::GrpcPerception>(channel);
  }
  const std::shared_ptr<grpc::Channel>& reasoner_channel =
      spec.method == Method::kGeometryOnly ? geometry_channel_
      : spec.method == Method::kVlm        ? vlm_channel_
                                           : channel;
  std::shared_ptr<coordinator::Reasoner> reasoner =
      std::make_shared<coordinator::GrpcReasoner>(reasoner_channel);
  if (spec.method == Method::kCentroidAxis) {
    reasoner = std::make_shared<CentroidAxisReasoner>(reasoner);
  }
  if (!spec.perception_prior) reasoner = std::make_shared<DepthlessReasoner>(reasoner);
  if (HasFault(spec, Fault::kBadGrasp)) {
    // 8 cm: beyond the open pads' reach (half the 58 mm gap) plus the widest object's half.
    reasoner = std::make_shared<BadGraspReasoner>(reasoner, 0.08);
  }
  stages.reasoner = reasoner;
  if (HasFault(spec, Fault::kPlantedPlacement)) {
    stages.perception =
        std::make_shared<PlantedPlacementPerception>(stages.perception, spec.scene_classes.front());
  }
  if (HasFault(spec, Fault::kPlantedVerdict)) {
    stages.judger = std::make_shared<PlantedVerdictJudger>();
  } else if (!spec.judger) {
    stages.judger = std::make_shared<NoFeedbackJudger>();
  } else if (!spec.heuristic) {
    stages.judger =
        std::make_shared<NoCorrectionJudger>(std::make_shared<coordinator::GrpcJudger>(channel));
  } else {
    stages.judger = std::make_shared<coordinator::GrpcJudger>(channel);
  }
  auto controller = std::make_shared<TruthRecordingController>(
      std::make_shared<coordinator::GrpcController>(channel, session->id), channel, session->id);
  controller->SetTarget(target_sim_id);
  stages.controller = controller;
  stages.view_clear_after = coordinator::MotionPhase::kSleep;

  if (spec.keep_images) {
    absl::StatusOr<coordinator::Frame> f =
        camera->Capture(absl::Now() + absl::Seconds(30), CancelToken());
    if (f.ok()) result.before_rgb = f->rgb;
  }

  coordinator::LoopOptions loop;
  // STREAMING: the same decisions as ASYNC (closed_loop.h) with no background threads, so
  // parallel trials share the two cores only through their sessions.
  loop.policy = coordinator::Policy::kStreaming;
  loop.max_attempts = spec.max_attempts;
  loop.max_objects = static_cast<int>(spec.scene_classes.size()) + 2;
  loop.deadline = absl::Now() + absl::Minutes(10);
  loop.task_id = absl::StrCat(spec.experiment, "-", spec.config, "-", spec.seed);
  const absl::Time start = absl::Now();
  absl::StatusOr<coordinator::LoopResult> run = coordinator::RunClosedLoop(
      stages, TrialInstruction(spec), loop, nullptr, nullptr, CancelToken());
  result.elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);
  if (!run.ok()) {
    result.error = std::string(run.status().message());
  } else {
    result.claimed_success = run->succeeded;
    result.summary = run->summary;
    const std::vector<AttemptTruth> truths = controller->truths();
    size_t next_truth = 0;
    for (const coordinator::AttemptRecord& a : run->attempts) {
      AttemptRow row;
      row.attempt = a.attempt;
      row.executed = a.executed;
      row.execution_success = a.execution_success;
      row.claimed_placed = a.placement_ok;
      row.judged = a.judged;
      row.verdict = a.verdict;
      row.zone = a.zone;
      if (a.executed && !spec.sort && next_truth < truths.size()) {
        row.truth_known = true;
        row.truth = truths[next_truth++];
      }
      if (result.attempts.empty()) {
        result.first_decision = a.decision;
        result.chosen_zone = a.decision.zone;
      }
      result.attempts.push_back(row);
    }
    result.attempts_used = static_cast<int>(run->attempts.size());
  }

  // Ground truth after the loop (and its ArmSleep).
  if (!spec.sort) {
    ASSIGN_OR_RETURN(AttemptTruth t, ScoreObject(*sim, session->id, target_sim_id));
    result.truth_success = t.in_correct_zone && result.error.empty();
    result.iou = t.iou;
    result.removed = t.removed;
    result.objects_placed = t.in_correct_zone ? 1 : 0;
    // Budget k: the world after the last attempt that executed within the first k.
    for (int k = 1; k <= 3; ++k) {
      bool placed = false;
      for (const AttemptRow& row : result.attempts) {
        if (row.attempt <= k && row.truth_known) placed = row.truth.in_correct_zone;
      }
      result.success_within[k - 1] = placed && result.error.empty();
    }
  } else {
    v1::GetGroundTruthRequest gt_req;
    gt_req.set_session_id(session->id);
    v1::GetGroundTruthResponse gt;
    RETURN_IF_ERROR(Call("ground truth", [&](grpc::ClientContext& ctx) {
      return sim->GetGroundTruth(&ctx, gt_req, &gt);
    }));
    double iou_sum = 0.0;
    for (const v1::ObjectState& o : gt.objects()) {
      ASSIGN_OR_RETURN(AttemptTruth t, ScoreObject(*sim, session->id, o.id()));
      result.objects_placed += t.in_correct_zone ? 1 : 0;
      iou_sum += t.iou;
    }
    result.objects_total = gt.objects_size();
    result.iou = gt.objects_size() > 0 ? iou_sum / gt.objects_size() : 0.0;
    result.truth_success = result.error.empty() && result.objects_total > 0 &&
                           result.objects_placed == result.objects_total;
  }
  if (spec.keep_images) {
    absl::StatusOr<coordinator::Frame> f =
        camera->Capture(absl::Now() + absl::Seconds(30), CancelToken());
    if (f.ok()) result.after_rgb = f->rgb;
  }
  return result;
}

}  // namespace clasp::eval
