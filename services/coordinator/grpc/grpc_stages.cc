#include "services/coordinator/grpc/grpc_stages.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <system_error>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "spdlog/spdlog.h"

namespace clasp::coordinator {
namespace {

// Runs a blocking gRPC call with the stage's deadline, cancelling the call when the task's
// token is cancelled (the sync API has no hook, so a watcher thread polls the token).
template <typename Fn>
absl::Status CallWithCancel(absl::Time deadline, const CancelToken& cancel, const char* what,
                            Fn&& call) {
  if (cancel.cancelled()) return absl::CancelledError(absl::StrCat(what, ": cancelled"));
  grpc::ClientContext ctx;
  if (deadline != absl::InfiniteFuture()) ctx.set_deadline(absl::ToChronoTime(deadline));
  absl::Mutex mu;
  bool done = false;
  std::thread watcher([&] {
    absl::MutexLock lock(&mu);
    // Polls the token every 10 ms, and wakes at once when the call ends (a plain sleep here
    // added up to 10 ms to every stage call, waiting for the join).
    while (!mu.AwaitWithTimeout(absl::Condition(&done), absl::Milliseconds(10))) {
      if (cancel.cancelled()) {
        ctx.TryCancel();
        return;
      }
    }
  });
  const grpc::Status s = call(ctx);
  {
    absl::MutexLock lock(&mu);
    done = true;
  }
  watcher.join();
  if (s.ok()) return absl::OkStatus();
  const absl::Status status = FromGrpcStatus(s);
  return absl::Status(status.code(), absl::StrCat(what, ": ", status.message()));
}

absl::StatusOr<Scene> FromFrame(const Frame& frame) {
  Scene s;
  s.rgb = frame.rgb;
  s.depth = frame.depth;
  s.camera = frame.camera;
  s.zones = frame.zones;
  return s;
}

MotionPhase ToMotionPhase(v1::Phase phase) {
  switch (phase) {
    case v1::PHASE_DESCEND:
      return MotionPhase::kDescend;
    case v1::PHASE_CLOSE:
      return MotionPhase::kClose;
    case v1::PHASE_LIFT:
      return MotionPhase::kLift;
    case v1::PHASE_TRANSPORT:
      return MotionPhase::kTransport;
    case v1::PHASE_PLACE_DESCEND:
      return MotionPhase::kPlace;
    case v1::PHASE_RELEASE:
      return MotionPhase::kRelease;
    case v1::PHASE_RETREAT:
      return MotionPhase::kRetreat;
    case v1::PHASE_SLEEP:
      return MotionPhase::kSleep;
    default:
      return MotionPhase::kApproach;
  }
}

}  // namespace

SimCamera::SimCamera(std::shared_ptr<grpc::Channel> simulator, std::string session_id, int width_px,
                     int height_px, std::vector<Zone> zones)
    : stub_(v1::SimulatorService::NewStub(simulator)),
      session_id_(std::move(session_id)),
      width_px_(width_px),
      height_px_(height_px),
      zones_(std::move(zones)) {}

void SimCamera::SetZones(std::vector<Zone> zones) {
  std::lock_guard<std::mutex> lock(mu_);
  zones_ = std::move(zones);
}

std::vector<Zone> SimCamera::zones() const {
  std::lock_guard<std::mutex> lock(mu_);
  return zones_;
}

absl::StatusOr<Frame> SimCamera::Capture(absl::Time deadline, const CancelToken& cancel) {
  v1::RenderRequest req;
  req.set_session_id(session_id_);
  req.set_width_px(width_px_);
  req.set_height_px(height_px_);
  // Raw RGB8 and FLOAT32 (the encodings left unspecified): no codec work on either side.
  std::unique_lock<std::mutex> reuse(reply_mu_, std::try_to_lock);
  v1::RenderResponse own;
  v1::RenderResponse& resp = reuse.owns_lock() ? reply_ : own;
  RETURN_IF_ERROR(CallWithCancel(deadline, cancel, "capture", [&](grpc::ClientContext& ctx) {
    return stub_->Render(&ctx, req, &resp);
  }));
  ASSIGN_OR_RETURN(Scene scene, FromProtoFrame(resp.frame(), "capture.frame"));
  Frame frame;
  frame.server_compute_s = resp.server_compute_s();
  if (reuse.owns_lock()) reuse.unlock();
  frame.rgb = std::move(scene.rgb);
  frame.depth = std::move(scene.depth);
  frame.camera = scene.camera;
  frame.stamp = absl::Now();
  std::lock_guard<std::mutex> lock(mu_);
  frame.zones = zones_;
  frame.image_id = absl::StrCat(session_id_, "/frame-", ++captures_);
  return frame;
}

GrpcPerception::GrpcPerception(std::shared_ptr<grpc::Channel> channel)
    : stub_(v1::PerceptionService::NewStub(channel)) {}

absl::StatusOr<PerceptionResult> GrpcPerception::Perceive(const Frame& frame,
                                                          const std::string& instruction,
                                                          absl::Time deadline,
                                                          const CancelToken& cancel) {
  std::unique_lock<std::mutex> reuse(request_mu_, std::try_to_lock);
  v1::PerceiveRequest own;
  v1::PerceiveRequest& req = reuse.owns_lock() ? request_ : own;
  // Raw frame; the response carries results only (include_frame unset).
  RETURN_IF_ERROR(
      SetProtoFrame(frame.rgb, frame.depth, frame.camera, FrameEncoding{}, req.mutable_frame()));
  req.set_instruction(instruction);
  req.clear_zones();
  for (const Zone& z : frame.zones) *req.add_zones() = ToProtoZone(z);
  v1::PerceiveResponse resp;
  RETURN_IF_ERROR(CallWithCancel(deadline, cancel, "perceive", [&](grpc::ClientContext& ctx) {
    return stub_->Perceive(&ctx, req, &resp);
  }));
  if (reuse.owns_lock()) reuse.unlock();
  PerceptionResult out;
  // The response carries masks and descriptors; the images are the ones we sent.
  ASSIGN_OR_RETURN(out.scene, FromFrame(frame));
  for (int i = 0; i < resp.scene().objects_size(); ++i) {
    ASSIGN_OR_RETURN(ObjectInstance o,
                     FromProtoObject(resp.scene().objects(i), frame.rgb.cols, frame.rgb.rows,
                                     absl::StrCat("perceive.objects[", i, "]")));
    out.scene.objects.push_back(std::move(o));
  }
  out.scene.global_descriptor.assign(resp.scene().global_descriptor().begin(),
                                     resp.scene().global_descriptor().end());
  out.scene.summary = resp.scene().summary();
  for (const v1::TargetCandidate& c : resp.candidates()) out.candidate_ids.push_back(c.object_id());
  out.image_id = frame.image_id;
  out.server_compute_s = resp.server_compute_s();
  return out;
}

GrpcReasoner::GrpcReasoner(std::shared_ptr<grpc::Channel> channel)
    : stub_(v1::ReasonerService::NewStub(channel)) {}

absl::StatusOr<GraspDecision> GrpcReasoner::Reason(const Scene& scene, int target_id,
                                                   const std::string& instruction,
                                                   const FeedbackMemory& memory,
                                                   absl::Time deadline, const CancelToken& cancel) {
  v1::ReasonRequest req;
  ASSIGN_OR_RETURN(*req.mutable_scene(), ToProtoScene(scene));
  req.set_target_id(target_id);
  req.set_instruction(instruction);
  for (const Feedback& f : memory) {
    v1::FeedbackEntry* entry = req.add_memory();
    *entry->mutable_decision() = ToProtoDecision(f.decision);
    Judgement j;
    j.verdict = f.verdict;
    j.rationale = f.rationale;
    j.correction = f.correction;
    j.execution_outcome = f.execution_outcome;
    *entry->mutable_judgement() = ToProtoJudgement(j);
    if (f.before != nullptr) {
      ASSIGN_OR_RETURN(*entry->mutable_before(), ToProtoScene(*f.before));
    }
  }
  v1::ReasonResponse resp;
  RETURN_IF_ERROR(CallWithCancel(deadline, cancel, "reason", [&](grpc::ClientContext& ctx) {
    return stub_->Reason(&ctx, req, &resp);
  }));
  ASSIGN_OR_RETURN(GraspDecision decision, FromProtoDecision(resp.decision(), "reason.decision"));
  decision.server_compute_s = resp.server_compute_s();
  return decision;
}

GrpcJudger::GrpcJudger(std::shared_ptr<grpc::Channel> channel)
    : stub_(v1::JudgerService::NewStub(channel)) {}

absl::StatusOr<Judgement> GrpcJudger::Judge(const Scene& before, const Scene& after,
                                            const GraspDecision& decision,
                                            double final_finger_opening_m,
                                            const std::vector<Zone>& zones, absl::Time deadline,
                                            const CancelToken& cancel) {
  ExecutionEvidence execution;
  execution.final_finger_opening_m = final_finger_opening_m;
  return JudgeExecution(before, after, decision, execution, zones, deadline, cancel);
}

absl::StatusOr<Judgement> GrpcJudger::JudgeExecution(const Scene& before, const Scene& after,
                                                     const GraspDecision& decision,
                                                     const ExecutionEvidence& execution,
                                                     const std::vector<Zone>& zones,
                                                     absl::Time deadline,
                                                     const CancelToken& cancel) {
  const double final_finger_opening_m = execution.final_finger_opening_m;
  v1::JudgeRequest req;
  req.set_execution_outcome(static_cast<v1::ExecutionOutcome>(static_cast<int>(execution.outcome)));
  req.set_execution_message(execution.message);
  ASSIGN_OR_RETURN(*req.mutable_before(), ToProtoScene(before));
  ASSIGN_OR_RETURN(*req.mutable_after(), ToProtoScene(after));
  *req.mutable_decision() = ToProtoDecision(decision);
  req.set_final_opening_m(final_finger_opening_m);
  for (const Zone& z : zones) *req.add_zones() = ToProtoZone(z);
  v1::JudgeResponse resp;
  RETURN_IF_ERROR(CallWithCancel(deadline, cancel, "judge", [&](grpc::ClientContext& ctx) {
    return stub_->Judge(&ctx, req, &resp);
  }));
  ASSIGN_OR_RETURN(Judgement judgement,
                   FromProtoJudgement(resp.judgement(), "judge response: judgement"));
  judgement.server_compute_s = resp.server_compute_s();
  // A judger that does not echo the outcome (an older one): it is still the evidence judged.
  if (judgement.execution_outcome == ExecutionOutcome::kUnspecified) {
    judgement.execution_outcome = execution.outcome;
  }
  return judgement;
}

GrpcController::GrpcController(std::shared_ptr<grpc::Channel> channel, std::string sim_session_id)
    : stub_(v1::ControllerService::NewStub(channel)), session_id_(std::move(sim_session_id)) {}

namespace {

// The ExecuteGrasp request of a decision for simulator session `session_id`.
v1::ExecuteGraspRequest ExecuteGraspRequestFor(const std::string& session_id,
                                               const GraspDecision& decision,
                                               const CameraModel& camera, const cv::Mat& depth,
                                               const Zone& zone, const PlaceHints& place) {
  v1::ExecuteGraspRequest req;
  req.set_sim_session_id(session_id);
  *req.mutable_decision() = ToProtoDecision(decision);
  *req.mutable_camera() = ToProtoCamera(camera);
  if (!depth.empty()) *req.mutable_depth() = ToProtoDepth(depth);
  *req.mutable_place_zone() = ToProtoZone(zone);
  if (const ObjectInstance* target = place.target; target != nullptr) {
    v1::TargetFootprint* footprint = req.mutable_target_footprint();
    footprint->mutable_centroid_px()->set_u_px(target->centroid_px.x());
    footprint->mutable_centroid_px()->set_v_px(target->centroid_px.y());
    footprint->set_principal_angle_rad(target->principal_angle_rad);
    footprint->set_length_m(target->length_m);
    footprint->set_width_m(target->width_m);
  }
  if (place.p_BPlace_xy) {
    req.mutable_place_point_base_m()->set_x(place.p_BPlace_xy->x());
    req.mutable_place_point_base_m()->set_y(place.p_BPlace_xy->y());
  }
  return req;
}

// The report of a finished phase's event (started at `start`); the controller's outcome so far
// goes into `result` (it keeps the first that is not COMPLETED to the last event).
PhaseReport FinishedPhase(const v1::ExecuteGraspEvent& event, absl::Time start, absl::Time end,
                          ExecutionResult* result) {
  PhaseReport report;
  report.phase = ToMotionPhase(event.phase());
  report.start = start;
  report.end = end;
  report.ok = event.status() == v1::PHASE_STATUS_SUCCEEDED;
  report.jaw_opening_m = event.jaw_opening_m();
  if (event.outcome() != v1::EXECUTION_OUTCOME_UNSPECIFIED) {
    result->outcome = ExecutionOutcomeFromInt(static_cast<int>(event.outcome()));
    result->outcome_phase.reset();
    if (event.outcome_phase() != v1::PHASE_UNSPECIFIED) {
      result->outcome_phase = ToMotionPhase(event.outcome_phase());
    }
  }
  if (!report.ok && result->message.empty()) {
    result->message = absl::StrCat(v1::Phase_Name(event.phase()), ": ", event.message());
  }
  return report;
}

}  // namespace

absl::StatusOr<ExecutionResult> GrpcController::ExecuteGrasp(
    const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
    const Zone& zone, const PlaceHints& place, const ExecutionCallbacks& callbacks,
    absl::Time deadline, const CancelToken& cancel) {
  const v1::ExecuteGraspRequest req =
      ExecuteGraspRequestFor(session_id_, decision, camera, depth, zone, place);
  ExecutionResult result;
  bool grasped = false;
  bool completed = false;
  // The controller's guard stopped the arm on what it felt (the call then ends ABORTED).
  std::optional<std::string> guard_stop;
  absl::Time phase_start = absl::Now();
  const absl::Status status =
      CallWithCancel(deadline, cancel, "execute", [&](grpc::ClientContext& ctx) {
        auto reader = stub_->ExecuteGrasp(&ctx, req);
        v1::ExecuteGraspEvent event;
        while (reader->Read(&event)) {
          const absl::Time t =
              absl::FromUnixNanos(event.time().seconds() * 1'000'000'000LL + event.time().nanos());
          if (event.status() == v1::PHASE_STATUS_STARTED) {
            phase_start = t;
            if (event.phase() == v1::PHASE_TRANSPORT && callbacks.on_transport_started) {
              callbacks.on_transport_started(result.final_finger_opening_m);
            }
            continue;
          }
          result.server_compute_s = event.server_compute_s();
          const PhaseReport report = FinishedPhase(event, phase_start, t, &result);
          if (event.phase() == v1::PHASE_CLOSE) {
            grasped = event.object_grasped();
            result.final_finger_opening_m = event.jaw_opening_m();
          }
          if (event.phase() == v1::PHASE_SLEEP || event.phase() == v1::PHASE_RETREAT) {
            completed = report.ok;
          }
          if (event.has_stop()) guard_stop = event.message();
          result.phases.push_back(report);
          if (callbacks.on_phase) callbacks.on_phase(report);
        }
        return reader->Finish();
      });
  if (guard_stop && absl::IsAborted(status)) {
    // A motion stopped on an unexpected contact or a stalled joint was pre-empted, not
    // broken: the loop moves on to its next attempt (the arm holds where it stopped, and the
    // next motion is planned from there). The message names the contact.
    result.success = false;
    result.message = *guard_stop;
    return result;
  }
  RETURN_IF_ERROR(status);
  // success = the motion was carried out; whether the object is held is the judger's call.
  result.success = completed;
  if (!grasped && result.message.empty()) result.message = "the jaws closed on nothing";
  return result;
}

absl::Status GrpcController::Sleep(absl::Time deadline, const CancelToken& cancel) {
  v1::SleepRequest req;
  req.set_sim_session_id(session_id_);
  v1::SleepResponse resp;
  return CallWithCancel(deadline, cancel, "sleep",
                        [&](grpc::ClientContext& ctx) { return stub_->Sleep(&ctx, req, &resp); });
}

absl::Status GrpcController::Stop() {
  v1::StopRequest req;
  req.set_sim_session_id(session_id_);
  v1::StopResponse resp;
  return CallWithCancel(absl::Now() + absl::Seconds(5), CancelToken(), "stop",
                        [&](grpc::ClientContext& ctx) { return stub_->Stop(&ctx, req, &resp); });
}

absl::StatusOr<ArmReading> GrpcController::ReadArm(absl::Time deadline) {
  v1::GetJointStateRequest req;
  req.set_sim_session_id(session_id_);
  v1::GetJointStateResponse resp;
  RETURN_IF_ERROR(CallWithCancel(
      deadline, CancelToken(), "read arm",
      [&](grpc::ClientContext& ctx) { return stub_->GetJointState(&ctx, req, &resp); }));
  const v1::JointState& js = resp.joint_state();
  ArmReading arm;
  arm.position_rad.assign(js.position_rad().begin(), js.position_rad().end());
  arm.velocity_rad_s.assign(js.velocity_rad_s().begin(), js.velocity_rad_s().end());
  arm.finger_position_m = js.finger_position_m();
  return arm;
}

SimScenePreparer::SimScenePreparer(std::shared_ptr<grpc::Channel> simulator, std::string session_id)
    : stub_(v1::SimulatorService::NewStub(simulator)), session_id_(std::move(session_id)) {}

namespace {

absl::StatusOr<std::vector<Zone>> ZonesOf(const v1::ResetResponse& resp, const char* what) {
  std::vector<Zone> zones;
  zones.reserve(resp.zones_size());
  for (int i = 0; i < resp.zones_size(); ++i) {
    ASSIGN_OR_RETURN(Zone z, FromProtoZone(resp.zones(i), absl::StrCat(what, ".zones[", i, "]")));
    zones.push_back(std::move(z));
  }
  return zones;
}

}  // namespace

absl::StatusOr<std::optional<std::vector<Zone>>> SimScenePreparer::Prepare(
    const v1::RobotSpec& robot, absl::Time deadline) {
  if (robot.scene_case() == v1::RobotSpec::SCENE_NOT_SET) return std::nullopt;
  v1::ResetRequest req;
  req.set_session_id(session_id_);
  req.set_episode_type(v1::EPISODE_TYPE_TASK);
  if (robot.has_sim_random()) *req.mutable_random() = robot.sim_random();
  if (robot.has_sim_spec()) *req.mutable_spec() = robot.sim_spec();
  req.set_sensing_profile(robot.sensing_profile());
  v1::ResetResponse resp;
  RETURN_IF_ERROR(
      CallWithCancel(deadline, CancelToken(), "reset scene",
                     [&](grpc::ClientContext& ctx) { return stub_->Reset(&ctx, req, &resp); }));
  ASSIGN_OR_RETURN(std::vector<Zone> zones, ZonesOf(resp, "reset scene"));
  return zones;
}

absl::StatusOr<SimSession> SimScenePreparer::CreateSession(
    const std::shared_ptr<grpc::Channel>& simulator, int camera_px) {
  auto stub = v1::SimulatorService::NewStub(simulator);
  v1::ResetRequest req;
  req.mutable_random()->set_seed(0);
  req.mutable_random()->set_num_objects(1);
  req.set_episode_type(v1::EPISODE_TYPE_TASK);
  req.mutable_camera()->set_width_px(camera_px);
  req.mutable_camera()->set_height_px(camera_px);
  v1::ResetResponse resp;
  RETURN_IF_ERROR(
      CallWithCancel(absl::Now() + absl::Seconds(60), CancelToken(), "create simulator session",
                     [&](grpc::ClientContext& ctx) { return stub->Reset(&ctx, req, &resp); }));
  SimSession session;
  session.id = resp.session_id();
  session.simulator_instance = resp.simulator_instance();
  ASSIGN_OR_RETURN(session.zones, ZonesOf(resp, "create simulator session"));
  return session;
}

absl::Status SaveSimSession(const std::string& path, const SimSession& session) {
  v1::ResetResponse remembered;
  remembered.set_session_id(session.id);
  remembered.set_simulator_instance(session.simulator_instance);
  for (const Zone& z : session.zones) *remembered.add_zones() = ToProtoZone(z);
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(path).parent_path(), ec);
  if (ec)
    return absl::InternalError(
        absl::StrCat("cannot create the folder of ", path, ": ", ec.message()));
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out || !remembered.SerializeToOstream(&out) || !out.flush()) {
      return absl::InternalError(absl::StrCat("cannot write ", tmp));
    }
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot rename ", tmp, ": ", ec.message()));
  return absl::OkStatus();
}

absl::StatusOr<std::optional<SimSession>> ReattachSimSession(
    const std::shared_ptr<grpc::Channel>& simulator, const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  v1::ResetResponse remembered;
  if (!remembered.ParseFromIstream(&in) || remembered.session_id().empty()) {
    spdlog::warn("{} is unreadable: the robot gets a new simulator session", path);
    return std::nullopt;
  }
  auto stub = v1::SimulatorService::NewStub(simulator);
  v1::KeepAliveRequest req;
  req.set_session_id(remembered.session_id());
  v1::KeepAliveResponse resp;
  const absl::Status alive =
      CallWithCancel(absl::Now() + absl::Seconds(10), CancelToken(), "re-attach simulator session",
                     [&](grpc::ClientContext& ctx) { return stub->KeepAlive(&ctx, req, &resp); });
  if (absl::IsNotFound(alive)) {
    spdlog::warn("simulator session {} (from {}) is gone: the robot's world was lost",
                 remembered.session_id(), path);
    return std::nullopt;
  }
  if (!alive.ok()) return alive;
  if (resp.simulator_instance() != remembered.simulator_instance()) {
    spdlog::warn(
        "simulator session {} (from {}) belongs to an earlier simulator process: the "
        "robot's world was lost",
        remembered.session_id(), path);
    return std::nullopt;
  }
  SimSession session;
  session.id = remembered.session_id();
  session.simulator_instance = remembered.simulator_instance();
  ASSIGN_OR_RETURN(session.zones, ZonesOf(remembered, "remembered session"));
  session.reattached = true;
  return session;
}

SimSessionKeeper::SimSessionKeeper(std::shared_ptr<grpc::Channel> simulator, std::string session_id)
    : stub_(v1::SimulatorService::NewStub(simulator)),
      session_id_(std::move(session_id)),
      thread_([this] { Run(); }) {}

SimSessionKeeper::~SimSessionKeeper() {
  {
    absl::MutexLock lock(&mu_);
    stop_ = true;
  }
  thread_.join();
}

int64_t SimSessionKeeper::kept_alive() const {
  absl::MutexLock lock(&mu_);
  return kept_alive_;
}

void SimSessionKeeper::Run() {
  // Until the first answer says otherwise: well within the simulator's default 10 minutes.
  absl::Duration period = absl::Minutes(1);
  bool reported_gone = false;
  while (true) {
    v1::KeepAliveRequest req;
    req.set_session_id(session_id_);
    v1::KeepAliveResponse resp;
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    const grpc::Status s = stub_->KeepAlive(&ctx, req, &resp);
    if (s.ok()) {
      absl::MutexLock lock(&mu_);
      ++kept_alive_;
      if (resp.idle_timeout_s() > 0.0) {
        period = std::clamp(absl::Seconds(resp.idle_timeout_s() / 3.0), absl::Milliseconds(100),
                            absl::Minutes(1));
      }
      reported_gone = false;
    } else if (s.error_code() == grpc::StatusCode::NOT_FOUND && !reported_gone) {
      spdlog::error("simulator session {} is gone: {}", session_id_, s.error_message());
      reported_gone = true;
    }
    // UNAVAILABLE (the simulator restarting) and the like: try again next period.
    absl::MutexLock lock(&mu_);
    if (mu_.AwaitWithTimeout(absl::Condition(&stop_), period)) return;
  }
}

RobotStages SimRobotStages(const std::string& name, const SimSession& session,
                           const ServiceChannels& channels, int camera_px,
                           const std::string& session_file) {
  RobotStages stages;
  stages.robot_name = name;
  auto camera = std::make_shared<SimCamera>(channels.simulator, session.id, camera_px, camera_px,
                                            session.zones);
  stages.camera = camera;
  stages.perception = std::make_shared<GrpcPerception>(channels.perception);
  stages.reasoner = std::make_shared<GrpcReasoner>(channels.reasoner);
  stages.judger = std::make_shared<GrpcJudger>(channels.judger);
  stages.controller = std::make_shared<GrpcController>(channels.controller, session.id);
  // The overhead camera sees the zones unoccluded only with the arm back at sleep.
  stages.view_clear_after = MotionPhase::kSleep;
  // A task's scene: reset the session, then capture with the zones that Reset answered.
  auto preparer = std::make_shared<SimScenePreparer>(channels.simulator, session.id);
  auto keeper = std::make_shared<SimSessionKeeper>(channels.simulator, session.id);
  stages.world_kept_across_restart = session.reattached;
  stages.prepare = [preparer, camera, keeper, session_file, remembered = session](
                       const std::string& setup_bytes, absl::Time deadline) -> absl::Status {
    v1::RobotSpec spec;
    if (!spec.ParseFromString(setup_bytes)) {
      return absl::InvalidArgumentError("robot: unreadable scene setup");
    }
    ASSIGN_OR_RETURN(std::optional<std::vector<Zone>> zones, preparer->Prepare(spec, deadline));
    if (!zones) return absl::OkStatus();
    // Remembered first: a restart during the task re-attaches with this scene's zones.
    if (!session_file.empty()) {
      SimSession now = remembered;
      now.zones = *zones;
      if (absl::Status saved = SaveSimSession(session_file, now); !saved.ok()) {
        spdlog::warn("{}: a restart cannot resume this robot's task", saved.ToString());
      }
    }
    camera->SetZones(std::move(*zones));
    return absl::OkStatus();
  };
  return stages;
}

}  // namespace clasp::coordinator

namespace clasp::coordinator {

absl::StatusOr<std::unique_ptr<TaskManager>> BuildSimTaskManager(const ServiceChannels& channels,
                                                                 const CoordinatorSetup& setup,
                                                                 const std::atomic<bool>* stop) {
  if (setup.sim_robots < (setup.configured_robots.empty() ? 1 : 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("sim_robots must be >= ", setup.configured_robots.empty() ? 1 : 0, ", got ",
                     setup.sim_robots));
  }
  std::vector<RobotStages> robots;
  const absl::Time give_up = absl::Now() + setup.startup_timeout;
  for (int i = 0; i < setup.sim_robots; ++i) {
    const std::string name = absl::StrCat("sim-", i);
    const std::string session_file =
        setup.manager.data_dir.empty()
            ? ""
            : absl::StrCat(setup.manager.data_dir, "/robots/", name, ".session");
    absl::StatusOr<SimSession> session;
    // The simulator may still be starting (compose, Kubernetes): retry UNAVAILABLE.
    while (true) {
      absl::StatusOr<std::optional<SimSession>> kept =
          session_file.empty() ? std::optional<SimSession>()
                               : ReattachSimSession(channels.simulator, session_file);
      if (kept.ok() && kept->has_value()) {
        session = std::move(**kept);
      } else if (kept.ok()) {
        session = SimScenePreparer::CreateSession(channels.simulator, setup.camera_px);
      } else {
        session = kept.status();
      }
      if (session.ok() || !absl::IsUnavailable(session.status()) || absl::Now() > give_up) break;
      if (stop != nullptr && stop->load()) return absl::CancelledError("stopping");
      absl::SleepFor(absl::Milliseconds(500));
    }
    if (!session.ok()) return session.status();
    if (session->reattached) {
      spdlog::info("{} re-attached to simulator session {}", name, session->id);
    } else if (!session_file.empty()) {
      if (absl::Status saved = SaveSimSession(session_file, *session); !saved.ok()) {
        spdlog::warn("{}: a restart cannot resume this robot's tasks", saved.ToString());
      }
    }
    RobotStages stages = SimRobotStages(name, *session, channels, setup.camera_px, session_file);
    if (setup.modelled_latency) AddModelledLatency(stages, *setup.modelled_latency);
    robots.push_back(std::move(stages));
  }
  robots.insert(robots.end(), setup.configured_robots.begin(), setup.configured_robots.end());
  return TaskManager::Create(setup.manager, std::move(robots));
}

}  // namespace clasp::coordinator
