#include "services/controller/grpc/controller_service.h"

#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "google/protobuf/util/time_util.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/robot/kinematics.h"
#include "services/common/status_macros.h"

namespace clasp::controller {

// One arm: its backend, serialised calls, and the motion controller of the running motion.
struct ControllerServiceImpl::ArmSlot {
  std::unique_ptr<Arm> arm;
  absl::Time last_used;  // guarded by slots_mu_
  std::mutex run_mu;     // held for the length of one motion
  std::mutex active_mu;  // guards `active`
  MotionController* active = nullptr;
};

namespace {

void ToProtoContact(const ArmContact& c, v1::ArmContact* out) {
  out->set_link(c.link);
  out->set_other(c.other);
  out->set_other_object_id(c.other_object_id);
  out->set_max_normal_force_n(c.max_normal_force_n);
  out->mutable_position_base_m()->set_x(c.p_BContact.x());
  out->mutable_position_base_m()->set_y(c.p_BContact.y());
  out->mutable_position_base_m()->set_z(c.p_BContact.z());
}

void ToProtoArmState(const ArmState& s, v1::JointState* out) {
  ToProtoJoints(s.position_rad, out->mutable_position_rad());
  ToProtoJoints(s.velocity_rad_s, out->mutable_velocity_rad_s());
  ToProtoJoints(s.effort_n_m, out->mutable_effort_n_m());
  out->clear_stalled();
  for (bool stalled : s.stalled) out->add_stalled(stalled);
  out->clear_contacts();
  for (const ArmContact& c : s.contacts) ToProtoContact(c, out->add_contacts());
  out->set_contact_stop(s.contact_stop);
  out->set_finger_position_m(s.finger_position_m);
  out->set_finger_velocity_m_s(s.finger_velocity_m_s);
  out->set_torque_enabled(s.torque_enabled);
}

v1::Phase ToProtoPhase(PhaseKind kind) {
  const int k = static_cast<int>(kind);
  return (k >= 1 && k <= 10) ? static_cast<v1::Phase>(k) : v1::PHASE_UNSPECIFIED;
}

v1::MotionStop ToProtoStop(const MotionStop& stop) {
  v1::MotionStop out;
  out.set_reason(stop.reason == MotionStop::Reason::kTorqueLimit
                     ? v1::STOP_REASON_TORQUE_LIMIT
                     : v1::STOP_REASON_UNEXPECTED_CONTACT);
  out.set_phase(ToProtoPhase(stop.phase));
  if (stop.contact) ToProtoContact(*stop.contact, out.mutable_contact());
  if (stop.joint >= 0 && stop.joint < robot::kNumArmJoints) {
    out.set_joint(std::string(robot::Wx250s().joints[stop.joint].name));
    out.set_effort_n_m(stop.effort_n_m);
  }
  return out;
}

// Remembers the guard's stop from the phase reports and, when the call ends, hands it to the
// client in the trailing metadata (the only place a unary call that ends ABORTED can carry
// it).
class StopTrailer {
 public:
  explicit StopTrailer(grpc::ServerContext* context) : context_(context) {}
  ~StopTrailer() {
    if (stop_) {
      context_->AddTrailingMetadata(std::string(kMotionStopTrailerKey),
                                    ToProtoStop(*stop_).SerializeAsString());
    }
  }
  void Note(const PhaseReport& report) {
    if (report.stop) stop_ = report.stop;
  }
  PhaseCallback callback() {
    return [this](const PhaseReport& report) { Note(report); };
  }

 private:
  grpc::ServerContext* const context_;
  std::optional<MotionStop> stop_;
};

// Mirrors the call's cancellation into the executor's flag (sync gRPC has no callback).
class CancelWatcher {
 public:
  explicit CancelWatcher(grpc::ServerContext* context)
      : thread_([this, context] {
          while (!done_.load()) {
            if (context->IsCancelled()) {
              cancelled_.store(true);
              return;
            }
            absl::SleepFor(absl::Milliseconds(10));
          }
        }) {}
  ~CancelWatcher() {
    done_.store(true);
    thread_.join();
  }
  const std::atomic<bool>* flag() const { return &cancelled_; }

 private:
  std::atomic<bool> cancelled_{false};
  std::atomic<bool> done_{false};
  std::thread thread_;
};

}  // namespace

ControllerServiceImpl::ControllerServiceImpl(ArmFactory factory, ControllerServiceOptions options)
    : factory_(std::move(factory)), options_(std::move(options)) {}

ControllerServiceImpl::~ControllerServiceImpl() {
  std::lock_guard<std::mutex> lock(slots_mu_);
  for (auto& [id, slot] : slots_) slot->arm->Release().IgnoreError();
}

absl::StatusOr<std::shared_ptr<ControllerServiceImpl::ArmSlot>> ControllerServiceImpl::Slot(
    const std::string& session_id) {
  const std::string id = session_id.empty() ? options_.default_session : session_id;
  // Simulator ids are short ("session-12"); a long one is refused before it is echoed.
  constexpr size_t kMaxSessionIdBytes = 128;
  if (id.size() > kMaxSessionIdBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("sim_session_id: ", id.size(), " bytes, at most ", kMaxSessionIdBytes));
  }
  std::vector<std::shared_ptr<ArmSlot>> idle;  // released after the lock
  absl::StatusOr<std::shared_ptr<ArmSlot>> found;
  {
    std::lock_guard<std::mutex> lock(slots_mu_);
    const absl::Time now = absl::Now();
    if (options_.arm_idle_timeout > absl::ZeroDuration()) {
      // Only slots no call holds (a running motion holds its slot).
      for (auto it = slots_.begin(); it != slots_.end();) {
        if (it->first != id && it->second.use_count() == 1 &&
            now - it->second->last_used > options_.arm_idle_timeout) {
          idle.push_back(std::move(it->second));
          it = slots_.erase(it);
        } else {
          ++it;
        }
      }
    }
    if (auto it = slots_.find(id); it != slots_.end()) {
      found = it->second;
    } else if (absl::StatusOr<std::unique_ptr<Arm>> arm = factory_(id); arm.ok()) {
      auto slot = std::make_shared<ArmSlot>();
      slot->arm = std::move(arm).value();
      slots_[id] = slot;
      found = std::move(slot);
    } else {
      found = arm.status();
    }
    if (found.ok()) (*found)->last_used = now;
  }
  for (const std::shared_ptr<ArmSlot>& slot : idle) slot->arm->Release().IgnoreError();
  return found;
}

absl::StatusOr<ExecutionResult> ControllerServiceImpl::RunMotion(
    grpc::ServerContext* context, ArmSlot& slot, const PlannerConfig& planner,
    const std::function<absl::StatusOr<ExecutionResult>(MotionController&, const RunControl&)>&
        motion) {
  std::unique_lock<std::mutex> run(slot.run_mu, std::try_to_lock);
  if (!run.owns_lock()) {
    return absl::FailedPreconditionError("the arm is busy with another motion");
  }
  MotionController controller(slot.arm.get(), planner, options_.executor);
  {
    std::lock_guard<std::mutex> lock(slot.active_mu);
    slot.active = &controller;
  }
  CancelWatcher watcher(context);
  RunControl control;
  control.cancel = watcher.flag();
  if (context->deadline() != std::chrono::system_clock::time_point::max()) {
    control.deadline = absl::FromChrono(context->deadline());
  }
  absl::StatusOr<ExecutionResult> result = motion(controller, control);
  {
    std::lock_guard<std::mutex> lock(slot.active_mu);
    slot.active = nullptr;
  }
  return result;
}

grpc::Status ControllerServiceImpl::ExecuteGrasp(
    grpc::ServerContext* context, const v1::ExecuteGraspRequest* request,
    grpc::ServerWriter<v1::ExecuteGraspEvent>* writer) {
  auto run = [&]() -> absl::Status {
    // Everything is translated and validated before the arm is touched.
    ASSIGN_OR_RETURN(const GraspDecision decision,
                     FromProtoDecision(request->decision(), "decision"));
    if (!request->has_camera()) return absl::InvalidArgumentError("camera is required");
    ASSIGN_OR_RETURN(const CameraModel camera, FromProtoCamera(request->camera(), "camera"));
    cv::Mat depth;
    if (request->has_depth() && !request->depth().data().empty()) {
      ASSIGN_OR_RETURN(depth, FromProtoDepth(request->depth(), "depth"));
    }
    if (!request->has_place_zone()) return absl::InvalidArgumentError("place_zone is required");
    ASSIGN_OR_RETURN(const Zone zone, FromProtoZone(request->place_zone(), "place_zone"));
    const double speed = request->speed_scale() == 0.0 ? 1.0 : request->speed_scale();
    if (!(speed > 0.0 && speed <= 1.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("speed_scale must be in (0, 1], got ", request->speed_scale()));
    }
    // Optional: the target's footprint, so that its centre (not the grasp point) is placed.
    std::optional<ImageFootprint> footprint;
    if (request->has_target_footprint()) {
      const v1::TargetFootprint& f = request->target_footprint();
      if (!f.has_centroid_px()) {
        return absl::InvalidArgumentError("target_footprint.centroid_px is required");
      }
      footprint = ImageFootprint{Eigen::Vector2d(f.centroid_px().u_px(), f.centroid_px().v_px()),
                                 f.principal_angle_rad(), f.length_m(), f.width_m()};
    }
    BaseGrasp base;
    ASSIGN_OR_RETURN(GraspPlaceCommand command,
                     GraspPlaceCommandFromDecision(decision, camera, depth, options_.pix2base,
                                                   std::nullopt, &base, footprint));
    command.zone = zone.name;
    command.velocity_scale = speed;
    if (request->has_place_point_base_m()) {
      const Eigen::Vector2d p(request->place_point_base_m().x(), request->place_point_base_m().y());
      if (!p.allFinite()) {
        return absl::InvalidArgumentError("place_point_base_m must be finite");
      }
      command.p_BPlace_xy = p;  // ValidateGraspPlaceCommand checks that it lies in the zone
    }
    PlannerConfig planner = options_.planner;
    planner.zones = {zone};
    RETURN_IF_ERROR(ValidateGraspPlaceCommand(command, planner));

    ASSIGN_OR_RETURN(std::shared_ptr<ArmSlot> slot, Slot(request->sim_session_id()));
    bool first = true;
    Placement placement;
    const double pad = planner.finger_pad_thickness_m;
    StopTrailer trailer(context);
    auto on_phase = [&](const PhaseReport& report) {
      trailer.Note(report);
      v1::ExecuteGraspEvent event;
      event.set_phase(ToProtoPhase(report.kind));
      event.set_status(report.event == PhaseReport::Event::kStarted ? v1::PHASE_STATUS_STARTED
                       : report.success                             ? v1::PHASE_STATUS_SUCCEEDED
                                                                    : v1::PHASE_STATUS_FAILED);
      *event.mutable_time() =
          google::protobuf::util::TimeUtil::NanosecondsToTimestamp(absl::ToUnixNanos(absl::Now()));
      ToProtoArmState(report.state, event.mutable_joint_state());
      event.set_message(report.detail);
      event.set_object_grasped(report.object_grasped);
      event.set_finger_position_m(report.state.finger_position_m);
      event.set_jaw_opening_m(std::max(0.0, 2.0 * (report.state.finger_position_m - pad)));
      if (report.stop) *event.mutable_stop() = ToProtoStop(*report.stop);
      if (first) {
        event.mutable_grasp_point_base_m()->set_x(base.p_BG.x());
        event.mutable_grasp_point_base_m()->set_y(base.p_BG.y());
        event.mutable_grasp_point_base_m()->set_z(base.p_BG.z());
        event.set_grasp_yaw_rad(base.yaw_rad);
        const Placement& place = placement;
        event.mutable_place_point_base_m()->set_x(place.p_BRelease.x());
        event.mutable_place_point_base_m()->set_y(place.p_BRelease.y());
        event.mutable_place_point_base_m()->set_z(place.p_BRelease.z());
        event.set_place_yaw_rad(place.yaw_rad);
        if (place.p_BObject_xy) {
          event.mutable_object_center_place_base_m()->set_x(place.p_BObject_xy->x());
          event.mutable_object_center_place_base_m()->set_y(place.p_BObject_xy->y());
          event.mutable_object_center_place_base_m()->set_z(options_.pix2base.table_z_m);
        }
        first = false;
      }
      writer->Write(event);
    };
    ASSIGN_OR_RETURN(
        const ExecutionResult result,
        RunMotion(context, *slot, planner, [&](MotionController& mc, const RunControl& control) {
          return mc.ExecuteGraspAndPlace(command, on_phase, control, [&](const MotionPlan& plan) {
            placement = plan.placement;
          });
        }));
    (void)result;
    return absl::OkStatus();
  };
  return GuardedStatus("ExecuteGrasp", run);
}

grpc::Status ControllerServiceImpl::MoveTo(grpc::ServerContext* context,
                                           const v1::MoveToRequest* request,
                                           v1::MoveToResponse* response) {
  auto run = [&]() -> absl::Status {
    const double speed = request->speed_scale() == 0.0 ? 1.0 : request->speed_scale();
    if (!(speed > 0.0 && speed <= 1.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("speed_scale must be in (0, 1], got ", request->speed_scale()));
    }
    std::function<absl::StatusOr<ExecutionResult>(MotionController&, const RunControl&)> motion;
    StopTrailer trailer(context);
    if (request->has_joints()) {
      ASSIGN_OR_RETURN(const robot::JointVector q,
                       FromProtoJoints(request->joints().position_rad(), "joints.position_rad"));
      motion = [q, speed, &trailer](MotionController& mc, const RunControl& control) {
        return mc.MoveToJoints(q, speed, trailer.callback(), control);
      };
    } else if (request->has_fingertip_pose()) {
      ASSIGN_OR_RETURN(const Eigen::Isometry3d X_BF,
                       FromProtoPose(request->fingertip_pose(), "fingertip_pose"));
      motion = [X_BF, speed, &trailer](MotionController& mc, const RunControl& control) {
        return mc.MoveToPose(X_BF, speed, trailer.callback(), control);
      };
    } else {
      return absl::InvalidArgumentError("target: set joints or fingertip_pose");
    }
    ASSIGN_OR_RETURN(std::shared_ptr<ArmSlot> slot, Slot(request->sim_session_id()));
    ASSIGN_OR_RETURN(const ExecutionResult result,
                     RunMotion(context, *slot, options_.planner, motion));
    ToProtoArmState(result.final_state, response->mutable_joint_state());
    return absl::OkStatus();
  };
  return GuardedStatus("MoveTo", run);
}

grpc::Status ControllerServiceImpl::Sleep(grpc::ServerContext* context,
                                          const v1::SleepRequest* request,
                                          v1::SleepResponse* response) {
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(std::shared_ptr<ArmSlot> slot, Slot(request->sim_session_id()));
    StopTrailer trailer(context);
    ASSIGN_OR_RETURN(const ExecutionResult result,
                     RunMotion(context, *slot, options_.planner,
                               [&trailer](MotionController& mc, const RunControl& control) {
                                 return mc.Sleep(1.0, trailer.callback(), control);
                               }));
    ToProtoArmState(result.final_state, response->mutable_joint_state());
    return absl::OkStatus();
  };
  return GuardedStatus("Sleep", run);
}

grpc::Status ControllerServiceImpl::GetJointState(grpc::ServerContext* /*context*/,
                                                  const v1::GetJointStateRequest* request,
                                                  v1::GetJointStateResponse* response) {
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(std::shared_ptr<ArmSlot> slot, Slot(request->sim_session_id()));
    ASSIGN_OR_RETURN(const ArmState state, slot->arm->ReadState());
    ToProtoArmState(state, response->mutable_joint_state());
    *response->mutable_x_base_fingertip() = ToProtoPose(robot::FingertipPose(state.position_rad));
    return absl::OkStatus();
  };
  return GuardedStatus("GetJointState", run);
}

grpc::Status ControllerServiceImpl::Stop(grpc::ServerContext* /*context*/,
                                         const v1::StopRequest* request,
                                         v1::StopResponse* response) {
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(std::shared_ptr<ArmSlot> slot, Slot(request->sim_session_id()));
    {
      // A running motion halts through its executor (it then ends ABORTED); an idle arm
      // halts directly.
      std::lock_guard<std::mutex> lock(slot->active_mu);
      if (slot->active != nullptr) {
        RETURN_IF_ERROR(slot->active->Stop());
      } else {
        RETURN_IF_ERROR(slot->arm->Halt());
      }
    }
    ASSIGN_OR_RETURN(const ArmState state, slot->arm->ReadState());
    ToProtoArmState(state, response->mutable_joint_state());
    return absl::OkStatus();
  };
  return GuardedStatus("Stop", run);
}

}  // namespace clasp::controller
