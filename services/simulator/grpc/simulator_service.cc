#include "services/simulator/grpc/simulator_service.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "services/simulator/grpc/simulator_metrics.h"

namespace clasp::sim {
namespace {

constexpr double kMaxTiltRad = 10.0 * M_PI / 180.0;

void ToProtoJointState(const JointState& j, v1::JointState* out) {
  ToProtoJoints(j.position_rad, out->mutable_position_rad());
  ToProtoJoints(j.velocity_rad_s, out->mutable_velocity_rad_s());
  ToProtoJoints(j.effort_n_m, out->mutable_effort_n_m());
  for (const bool stalled : j.stalled) out->add_stalled(stalled);
  for (const ArmContact& c : j.contacts) {
    v1::ArmContact* pc = out->add_contacts();
    pc->set_link(std::string(ArmLinkName(c.link)));
    pc->set_other_object_id(c.other_object_id);
    pc->set_other(c.other_object_id > 0 ? std::string(ObjectClassName(c.other_class))
                  : c.other_is_floor    ? "floor"
                                        : "table");
    pc->set_max_normal_force_n(c.max_normal_force_n);
    pc->mutable_position_base_m()->set_x(c.p_BContact.x());
    pc->mutable_position_base_m()->set_y(c.p_BContact.y());
    pc->mutable_position_base_m()->set_z(c.p_BContact.z());
  }
  out->set_contact_stop(j.contact_stop);
  out->set_finger_position_m(j.finger_position_m);
  out->set_finger_velocity_m_s(j.finger_velocity_m_s);
  out->set_torque_enabled(true);
}

void ToProtoObjectState(const ObjectState& o, v1::ObjectState* out) {
  out->set_id(o.id);
  out->set_label(o.class_name);
  out->set_category(ToProtoCategory(CategoryOf(o.object_class)));
  *out->mutable_x_base_object() = ToProtoPose(o.X_BO);
  out->set_held(o.held);
  out->set_dropped(o.dropped);
  out->set_off_table(o.off_table);
  out->set_released(o.released);
}

absl::StatusOr<ArmGoal> FromProtoCommand(const v1::JointCommand& command) {
  ArmGoal out;
  ASSIGN_OR_RETURN(out.position_rad,
                   FromProtoJoints(command.position_rad(), "command.position_rad"));
  switch (command.gripper()) {
    case v1::GRIPPER_MODE_OPEN: out.gripper.mode = GripperCommand::Mode::kOpen; break;
    case v1::GRIPPER_MODE_CLOSE: out.gripper.mode = GripperCommand::Mode::kClose; break;
    case v1::GRIPPER_MODE_UNSPECIFIED: out.gripper.mode = GripperCommand::Mode::kHold; break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("command.gripper: unknown gripper mode ", command.gripper()));
  }
  out.stop_on_contact = command.stop_on_contact();
  const double effort = command.gripper_effort_fraction();
  if (!std::isfinite(effort) || effort < 0.0 || effort > 1.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "command.gripper_effort_fraction must be in [0, 1] (0 = full), got ", effort));
  }
  out.gripper.effort_fraction = effort == 0.0 ? 1.0 : effort;
  return out;
}

absl::StatusOr<ResetRequest> FromProtoReset(const v1::ResetRequest& request) {
  ResetRequest out;
  if (request.has_spec()) {
    for (const v1::ObjectPlacement& p : request.spec().objects()) {
      out.objects.push_back({p.label(), p.x_m(), p.y_m(), p.yaw_rad()});
    }
  } else {
    const v1::RandomScene& r = request.random();
    out.seed = static_cast<std::uint64_t>(r.seed());
    out.num_objects = r.num_objects();
    out.class_names.assign(r.labels().begin(), r.labels().end());
  }
  out.target_class = request.target_label();
  switch (request.episode_type()) {
    case v1::EPISODE_TYPE_PUT_ON: out.episode = EpisodeKind::kPutOn; break;
    case v1::EPISODE_TYPE_TASK: out.episode = EpisodeKind::kTask; break;
    case v1::EPISODE_TYPE_UNSPECIFIED:
    case v1::EPISODE_TYPE_GRASP: out.episode = EpisodeKind::kGrasp; break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("episode_type: unknown episode type ", request.episode_type()));
  }
  switch (request.sensing_profile()) {
    case v1::SENSING_PROFILE_UNSPECIFIED:
    case v1::SENSING_PROFILE_IDEAL:
      out.sensing = SensingProfile::kIdeal;
      break;
    case v1::SENSING_PROFILE_REALISTIC:
      out.sensing = SensingProfile::kRealistic;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("sensing_profile: unknown sensing profile ", request.sensing_profile()));
  }
  out.sensing_seed = static_cast<std::uint64_t>(request.sensing_seed());
  return out;
}

}  // namespace

namespace {

// 64 random bits as hex: tells one simulator process from the next (session ids restart).
std::string NewInstanceId() {
  std::random_device rd;
  const std::uint64_t bits = (std::uint64_t{rd()} << 32) ^ rd();
  return absl::StrFormat("%016x", bits);
}

}  // namespace

SimulatorServiceImpl::SimulatorServiceImpl(SessionOptions options)
    : sessions_(options), instance_(NewInstanceId()) {}

absl::StatusOr<SimulatorServiceImpl::CameraConfig> SimulatorServiceImpl::CameraOf(
    const std::string& session_id) const {
  std::lock_guard<std::mutex> lock(cameras_mu_);
  const auto it = cameras_.find(session_id);
  if (it == cameras_.end()) {
    return absl::NotFoundError(
        absl::StrCat("session_id: no session ", QuotedSessionId(session_id)));
  }
  return it->second;
}

grpc::Status SimulatorServiceImpl::Reset(grpc::ServerContext* /*context*/,
                                         const v1::ResetRequest* request,
                                         v1::ResetResponse* response) {
  auto run = [&]() -> absl::Status {
    // Validate the camera before touching any world.
    CameraConfig camera;
    if (request->camera().width_px() != 0 || request->camera().height_px() != 0) {
      camera.width_px = request->camera().width_px();
      camera.height_px = request->camera().height_px();
    }
    camera.tilt_rad = request->camera().tilt_rad();
    if (!std::isfinite(camera.tilt_rad) || camera.tilt_rad < 0.0 ||
        camera.tilt_rad > kMaxTiltRad + 1e-12) {
      return absl::InvalidArgumentError(
          absl::StrCat("camera.tilt_rad must be in [0, 0.1745] (10 degrees), got ",
                       camera.tilt_rad));
    }
    ASSIGN_OR_RETURN(const CameraModel model,
                     DefaultCamera(camera.width_px, camera.height_px, camera.tilt_rad));
    ASSIGN_OR_RETURN(const ResetRequest reset, FromProtoReset(*request));

    // Idle sessions expire here, on the next reset: resets are when worlds get created.
    if (sessions_.ExpireIdle() > 0) {
      const std::vector<std::string> live = sessions_.SessionIds();
      PublishLiveSessions(live);
      std::lock_guard<std::mutex> lock(cameras_mu_);
      std::erase_if(cameras_, [&](const auto& entry) {
        return std::find(live.begin(), live.end(), entry.first) == live.end();
      });
    }
    // A new session is created only for this call and closed again if the reset fails.
    std::string id = request->session_id();
    const bool created = id.empty();
    if (created) {
      ASSIGN_OR_RETURN(id, sessions_.CreateSession());
      PublishLiveSessions(sessions_.SessionIds());
    }
    absl::StatusOr<SessionManager::Lease> lease = sessions_.Acquire(id);
    if (!lease.ok()) return lease.status();
    absl::StatusOr<std::vector<ObjectState>> objects = lease->world().Reset(reset);
    if (!objects.ok()) {
      if (created) {
        // Release the lease before closing the session it belongs to.
        { SessionManager::Lease released = std::move(lease).value(); }
        sessions_.CloseSession(id).IgnoreError();
        PublishLiveSessions(sessions_.SessionIds());
      }
      return objects.status();
    }
    ASSIGN_OR_RETURN(const GroundTruth gt, lease->world().GetGroundTruth());
    {
      std::lock_guard<std::mutex> lock(cameras_mu_);
      cameras_[id] = camera;
    }
    response->set_session_id(id);
    response->set_simulator_instance(instance_);
    for (const ObjectState& o : *objects) ToProtoObjectState(o, response->add_objects());
    for (const Zone& z : gt.zones) *response->add_zones() = ToProtoZone(z);
    // Perception gets the calibrated camera, not the true one (sensing profile).
    *response->mutable_camera() = ToProtoCamera(lease->world().ReportedCamera(model));
    response->set_step_budget(gt.step_budget);
    response->set_target_id(gt.target_object_id);
    return absl::OkStatus();
  };
  return GuardedStatus("Reset", run);
}

absl::Status SimulatorServiceImpl::StepOne(const v1::StepRequest& request,
                                           v1::StepResponse* response) {
  const absl::Time start = absl::Now();
  ASSIGN_OR_RETURN(const ArmGoal command, FromProtoCommand(request.command()));
  if (request.render_width_px() < 0 || request.render_height_px() < 0) {
    return absl::InvalidArgumentError("render_width_px and render_height_px must be >= 0");
  }
  ASSIGN_OR_RETURN(const FrameEncoding encoding,
                   FrameEncodingFrom(request.rgb_encoding(), request.depth_encoding(),
                                     "rgb_encoding", "depth_encoding"));
  ASSIGN_OR_RETURN(SessionManager::Lease lease, sessions_.Acquire(request.session_id()));
  ASSIGN_OR_RETURN(const StepResult step, lease.world().StepControl(command));
  CountControlStep();
  ToProtoJointState(step.joints, response->mutable_joint_state());
  response->set_step_index(step.control_step);
  response->set_steps_remaining(step.steps_remaining);
  response->set_sim_time_s(step.joints.sim_time_s);
  if (request.render_width_px() > 0 || request.render_height_px() > 0) {
    RETURN_IF_ERROR(RenderFrame(lease, request.render_width_px(), request.render_height_px(),
                                /*instance_ids=*/false, encoding, response->mutable_frame()));
  } else {
    response->clear_frame();
  }
  response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
  return absl::OkStatus();
}

grpc::Status SimulatorServiceImpl::Step(grpc::ServerContext* /*context*/,
                                        const v1::StepRequest* request,
                                        v1::StepResponse* response) {
  return GuardedStatus("Step", [&] { return StepOne(*request, response); });
}

grpc::Status SimulatorServiceImpl::StreamSteps(
    grpc::ServerContext* context,
    grpc::ServerReaderWriter<v1::StepResponse, v1::StepRequest>* stream) {
  v1::StepRequest request;
  // One response message for the whole stream: its frame buffers are reused step to step.
  v1::StepResponse response;
  while (stream->Read(&request)) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    response.clear_joint_state();
    // A rejected step ends the stream with its error; the world is unchanged by it.
    const grpc::Status s =
        GuardedStatus("StreamSteps", [&] { return StepOne(request, &response); });
    if (!s.ok()) return s;
    if (!stream->Write(response)) break;
  }
  return grpc::Status::OK;
}

absl::Status SimulatorServiceImpl::RenderFrame(SessionManager::Lease& lease, int width_px,
                                               int height_px, bool instance_ids,
                                               const FrameEncoding& encoding, v1::Frame* out) {
  if (!lease.world().diverged().empty()) {
    return absl::FailedPreconditionError(lease.world().diverged());
  }
  ASSIGN_OR_RETURN(const CameraConfig config, CameraOf(lease.id()));
  const int w = width_px > 0 ? width_px : config.width_px;
  const int h = height_px > 0 ? height_px : (width_px > 0 ? width_px : config.height_px);
  if (w > kMaxImageSidePx || h > kMaxImageSidePx) {
    return absl::InvalidArgumentError(
        absl::StrCat("width_px/height_px must be within 1..4096, got ", w, "x", h));
  }
  // The answer must fit one gRPC message: up to 3 bytes a pixel of PNG RGB (incompressible
  // worst case), 4 of float depth and, with instance ids, 4 more; 1 MiB for the rest.
  const int64_t bytes_per_px = instance_ids ? 11 : 7;
  const int64_t max_pixels = (kMaxGrpcMessageBytes - (int64_t{1} << 20)) / bytes_per_px;
  if (int64_t{w} * h > max_pixels) {
    return absl::InvalidArgumentError(absl::StrCat(
        "width_px x height_px: ", w, "x", h, " does not fit the ", kMaxGrpcMessageBytes >> 20,
        " MiB message limit (at most ", max_pixels, " pixels", instance_ids ? " with" : " without",
        " instance ids, e.g. 2048x2048)"));
  }
  ASSIGN_OR_RETURN(const CameraModel camera, DefaultCamera(w, h, config.tilt_rad));
  ASSIGN_OR_RETURN(render::RenderedFrame rendered,
                   renderer_.Render(lease.world().RenderShapes(), camera));
  // The episode's sensing conditions (noise, dropout, calibration error; none when ideal).
  RETURN_IF_ERROR(lease.world().ApplySensing(camera, rendered));
  RETURN_IF_ERROR(SetProtoFrame(rendered.rgb, rendered.depth, lease.world().ReportedCamera(camera),
                                encoding, out));
  if (instance_ids) {
    *out->mutable_instance_ids() = ToProtoInstanceIds(rendered.instance);
  } else {
    out->clear_instance_ids();
  }
  out->set_sim_time_s(lease.world().episode_time_s());
  return absl::OkStatus();
}

grpc::Status SimulatorServiceImpl::Render(grpc::ServerContext* /*context*/,
                                          const v1::RenderRequest* request,
                                          v1::RenderResponse* response) {
  auto run = [&]() -> absl::Status {
    const absl::Time start = absl::Now();
    if (request->width_px() < 0 || request->height_px() < 0) {
      return absl::InvalidArgumentError("width_px and height_px must be >= 0");
    }
    ASSIGN_OR_RETURN(const FrameEncoding encoding,
                     FrameEncodingFrom(request->rgb_encoding(), request->depth_encoding(),
                                       "rgb_encoding", "depth_encoding"));
    ASSIGN_OR_RETURN(SessionManager::Lease lease, sessions_.Acquire(request->session_id()));
    RETURN_IF_ERROR(RenderFrame(lease, request->width_px(), request->height_px(),
                                request->include_instance_ids(), encoding,
                                response->mutable_frame()));
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  };
  return GuardedStatus("Render", run);
}

grpc::Status SimulatorServiceImpl::StreamFrames(grpc::ServerContext* context,
                                                const v1::StreamFramesRequest* request,
                                                grpc::ServerWriter<v1::RenderResponse>* writer) {
  if (request->width_px() < 0 || request->height_px() < 0 || request->max_frames() < 0) {
    return ToGrpcStatus(
        absl::InvalidArgumentError("width_px, height_px and max_frames must be >= 0"));
  }
  const absl::StatusOr<FrameEncoding> encoding = FrameEncodingFrom(
      request->rgb_encoding(), request->depth_encoding(), "rgb_encoding", "depth_encoding");
  if (!encoding.ok()) return ToGrpcStatus(encoding.status());
  // One frame per control period (0.2 s) of wall time, until cancelled or max_frames.
  const absl::Duration period = absl::Milliseconds(200);
  absl::Time next = absl::Now();
  // One response message for the stream: its image buffers are reused frame to frame.
  v1::RenderResponse response;
  for (int n = 0; request->max_frames() == 0 || n < request->max_frames(); ++n) {
    if (context->IsCancelled()) break;
    {
      const grpc::Status s = GuardedStatus("StreamFrames", [&]() -> absl::Status {
        const absl::Time start = absl::Now();
        ASSIGN_OR_RETURN(SessionManager::Lease lease, sessions_.Acquire(request->session_id()));
        RETURN_IF_ERROR(RenderFrame(lease, request->width_px(), request->height_px(), false,
                                    *encoding, response.mutable_frame()));
        response.set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
        return absl::OkStatus();
      });
      if (!s.ok()) return s;
    }
    if (!writer->Write(response)) break;
    next += period;
    absl::SleepFor(next - absl::Now());
  }
  return grpc::Status::OK;
}

grpc::Status SimulatorServiceImpl::GetGroundTruth(grpc::ServerContext* /*context*/,
                                                  const v1::GetGroundTruthRequest* request,
                                                  v1::GetGroundTruthResponse* response) {
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(SessionManager::Lease lease, sessions_.Acquire(request->session_id()));
    ASSIGN_OR_RETURN(const GroundTruth gt, lease.world().GetGroundTruth());
    for (const ObjectState& o : gt.objects) ToProtoObjectState(o, response->add_objects());
    ToProtoJointState(gt.joints, response->mutable_joint_state());
    response->set_held_object_id(gt.held_object_id);
    response->set_sim_time_s(gt.joints.sim_time_s);
    response->set_step_index(gt.control_step);
    for (const Zone& z : gt.zones) *response->add_zones() = ToProtoZone(z);
    response->set_target_id(gt.target_object_id);
    return absl::OkStatus();
  };
  return GuardedStatus("GetGroundTruth", run);
}

grpc::Status SimulatorServiceImpl::ScorePlacement(grpc::ServerContext* /*context*/,
                                                  const v1::ScorePlacementRequest* request,
                                                  v1::ScorePlacementResponse* response) {
  auto run = [&]() -> absl::Status {
    Category zone = Category::kUnknown;
    if (!request->zone().empty()) {
      zone = CategoryFromName(request->zone());
      if (zone == Category::kUnknown) {
        return absl::InvalidArgumentError(absl::StrCat(
            "zone: unknown zone '", request->zone(), "' (toys, blocks or tools)"));
      }
    }
    ASSIGN_OR_RETURN(SessionManager::Lease lease, sessions_.Acquire(request->session_id()));
    ASSIGN_OR_RETURN(const PlacementScore score, lease.world().ScorePlacement(request->object_id()));
    if (zone == Category::kUnknown) zone = score.category;
    response->set_zone(CategoryName(zone));
    response->set_iou(zone == Category::kUnknown ? 0.0
                                                 : score.zone_iou[static_cast<int>(zone) - 1]);
    response->set_in_correct_zone(score.placed_in_correct_zone && zone == score.category);
    response->set_removed(score.removed);
    return absl::OkStatus();
  };
  return GuardedStatus("ScorePlacement", run);
}

grpc::Status SimulatorServiceImpl::KeepAlive(grpc::ServerContext* /*context*/,
                                             const v1::KeepAliveRequest* request,
                                             v1::KeepAliveResponse* response) {
  return GuardedStatus("KeepAlive", [&]() -> absl::Status {
    RETURN_IF_ERROR(sessions_.Touch(request->session_id()));
    response->set_idle_timeout_s(absl::ToDoubleSeconds(sessions_.idle_timeout()));
    response->set_simulator_instance(instance_);
    return absl::OkStatus();
  });
}

grpc::Status SimulatorServiceImpl::CloseSession(grpc::ServerContext* /*context*/,
                                                const v1::CloseSessionRequest* request,
                                                v1::CloseSessionResponse* /*response*/) {
  return GuardedStatus("CloseSession", [&]() -> absl::Status {
    RETURN_IF_ERROR(sessions_.CloseSession(request->session_id()));
    PublishLiveSessions(sessions_.SessionIds());
    std::lock_guard<std::mutex> lock(cameras_mu_);
    cameras_.erase(request->session_id());
    return absl::OkStatus();
  });
}

}  // namespace clasp::sim
