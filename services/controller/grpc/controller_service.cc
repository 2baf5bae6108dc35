#include "services/controller/grpc/controller_service.h"

#include <algorithm>
#include <atomic>
#include <optional>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "google/protobuf/util/time_util.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/robot/kinematics.h"
#include "services/common/status_macros.h"
#include "services/controller/controller_metrics.h"

namespace clasp::controller {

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
  // The guard's stop arrives once, on the report of the phase it ended.
  void Note(const PhaseReport& report) {
    if (!report.stop) return;
    stop_ = report.stop;
    CountMotionStop(*report.stop);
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

// An ExecuteGrasp request translated and checked: what its motion needs.
struct GraspRequest {
  GraspPlaceCommand command;
  PlannerConfig planner;  // the service's, with the request's zone
  BaseGrasp base;         // Pix2Base's grasp, reported in the first phase event
};

// A request's speed_scale: 0 (unset) is full speed; INVALID_ARGUMENT outside (0, 1].
absl::StatusOr<double> SpeedScale(double requested) {
  const double speed = requested == 0.0 ? 1.0 : requested;
  if (!(speed > 0.0 && speed <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("speed_scale must be in (0, 1], got ", requested));
  }
  return speed;
}

// Translates and validates an ExecuteGrasp request: INVALID_ARGUMENT naming the field for a
// malformed one, and the planner's refusals (ValidateGraspPlaceCommand).
absl::StatusOr<GraspRequest> FromProtoGraspRequest(const v1::ExecuteGraspRequest& request,
                                                   const ControllerServiceOptions& options) {
  ASSIGN_OR_RETURN(const GraspDecision decision, FromProtoDecision(request.decision(), "decision"));
  if (!request.has_camera()) return absl::InvalidArgumentError("camera is required");
  ASSIGN_OR_RETURN(const CameraModel camera, FromProtoCamera(request.camera(), "camera"));
  cv::Mat depth;
  if (request.has_depth() && !request.depth().data().empty()) {
    ASSIGN_OR_RETURN(depth, FromProtoDepth(request.depth(), "depth"));
  }
  if (!request.has_place_zone()) return absl::InvalidArgumentError("place_zone is required");
  ASSIGN_OR_RETURN(const Zone zone, FromProtoZone(request.place_zone(), "place_zone"));
  ASSIGN_OR_RETURN(const double speed, SpeedScale(request.speed_scale()));
  // Optional: the target's footprint, so that its centre (not the grasp point) is placed.
  std::optional<ImageFootprint> footprint;
  if (request.has_target_footprint()) {
    const v1::TargetFootprint& f = request.target_footprint();
    if (!f.has_centroid_px()) {
      return absl::InvalidArgumentError("target_footprint.centroid_px is required");
    }
    footprint = ImageFootprint{Eigen::Vector2d(f.centroid_px().u_px(), f.centroid_px().v_px()),
                               f.principal_angle_rad(), f.length_m(), f.width_m()};
  }
  GraspRequest out;
  ASSIGN_OR_RETURN(out.command,
                   GraspPlaceCommandFromDecision(decision, camera, depth, options.pix2base,
                                                 std::nullopt, &out.base, footprint));
  out.command.zone = zone.name;
  out.command.velocity_scale = speed;
  if (request.has_place_point_base_m()) {
    const Eigen::Vector2d p(request.place_point_base_m().x(), request.place_point_base_m().y());
    if (!p.allFinite()) {
      return absl::InvalidArgumentError("place_point_base_m must be finite");
    }
    out.command.p_BPlace_xy = p;  // ValidateGraspPlaceCommand checks that it lies in the zone
  }
  out.planner = options.planner;
  out.planner.zones = {zone};
  RETURN_IF_ERROR(ValidateGraspPlaceCommand(out.command, out.planner));
  return out;
}

v1::GripperSense ToProtoGripperSense(ArmState::GripperSense sense) {
  switch (sense) {
    case ArmState::GripperSense::kClosing:
      return v1::GRIPPER_SENSE_CLOSING;
    case ArmState::GripperSense::kHoldingObject:
      return v1::GRIPPER_SENSE_HOLDING;
    case ArmState::GripperSense::kClosedEmpty:
      return v1::GRIPPER_SENSE_CLOSED_EMPTY;
    case ArmState::GripperSense::kUnknown:
      break;
  }
  return v1::GRIPPER_SENSE_UNSPECIFIED;
}

// The ExecuteGrasp event of one phase report; `pad_thickness_m` turns the finger position
// into the jaw opening.
v1::ExecuteGraspEvent ToProtoGraspEvent(const PhaseReport& report, double pad_thickness_m) {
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
  event.set_jaw_opening_m(std::max(0.0, 2.0 * (report.state.finger_position_m - pad_thickness_m)));
  if (report.stop) *event.mutable_stop() = ToProtoStop(*report.stop);
  if (report.event == PhaseReport::Event::kFinished) {
    // The enums match numerically (services/common/execution_outcome.h).
    event.set_outcome(static_cast<v1::ExecutionOutcome>(static_cast<int>(report.outcome)));
    event.set_outcome_phase(ToProtoPhase(report.outcome_phase));
  }
  if (report.close_finger_position_m > 0.0) {
    event.set_close_jaw_opening_m(
        std::max(0.0, 2.0 * (report.close_finger_position_m - pad_thickness_m)));
  }
  event.set_gripper_sense(ToProtoGripperSense(report.state.gripper_sense));
  return event;
}

// The plan's grasp point and placement, carried by the first event of an ExecuteGrasp; the
// object's placed centre lies on the table (z = table_z_m).
void AddPlanToEvent(const BaseGrasp& base, const Placement& place, double table_z_m,
                    v1::ExecuteGraspEvent* event) {
  event->mutable_grasp_point_base_m()->set_x(base.p_BG.x());
  event->mutable_grasp_point_base_m()->set_y(base.p_BG.y());
  event->mutable_grasp_point_base_m()->set_z(base.p_BG.z());
  event->set_grasp_yaw_rad(base.yaw_rad);
  event->mutable_place_point_base_m()->set_x(place.p_BRelease.x());
  event->mutable_place_point_base_m()->set_y(place.p_BRelease.y());
  event->mutable_place_point_base_m()->set_z(place.p_BRelease.z());
  event->set_place_yaw_rad(place.yaw_rad);
  if (place.p_BObject_xy) {
    event->mutable_object_center_place_base_m()->set_x(place.p_BObject_xy->x());
    event->mutable_object_center_place_base_m()->set_y(place.p_BObject_xy->y());
    event->mutable_object_center_place_base_m()->set_z(table_z_m);
  }
}

void ToProtoFault(const ServoFault& f, v1::ServoFault* out) {
  out->set_servo_id(f.servo_id);
  out->set_servo(f.servo);
  out->set_joint(f.joint);
  out->set_hardware_error_status(static_cast<uint32_t>(f.hardware_error_status));
  out->set_description(f.description);
  out->set_torque_enabled(f.torque_enabled);
}

ArmRegistryOptions RegistryOptions(const ControllerServiceOptions& options) {
  ArmRegistryOptions out;
  out.default_session = options.default_session;
  out.arm_idle_timeout = options.arm_idle_timeout;
  out.executor = options.executor;
  return out;
}

}  // namespace

ControllerServiceImpl::ControllerServiceImpl(ArmFactory factory, ControllerServiceOptions options)
    : options_(std::move(options)), arms_(std::move(factory), RegistryOptions(options_)) {}

absl::StatusOr<ArmRegistry::Lease> ControllerServiceImpl::AcquireArm(
    const std::string& session_id) {
  return arms_.Acquire(options_.ignore_session_ids ? std::string() : session_id);
}

absl::StatusOr<ExecutionResult> ControllerServiceImpl::RunMotion(
    grpc::ServerContext* context, const ArmRegistry::Lease& lease, const PlannerConfig& planner,
    const ArmRegistry::Motion& motion) {
  CancelWatcher watcher(context);
  RunControl control;
  control.cancel = watcher.flag();
  if (context->deadline() != std::chrono::system_clock::time_point::max()) {
    control.deadline = absl::FromChrono(context->deadline());
  }
  const absl::Time start = absl::Now();
  absl::StatusOr<ExecutionResult> result = arms_.RunMotion(lease, planner, control, motion);
  CountExecution(result, absl::Now() - start);
  return result;
}

grpc::Status ControllerServiceImpl::ExecuteGrasp(
    grpc::ServerContext* context, const v1::ExecuteGraspRequest* request,
    grpc::ServerWriter<v1::ExecuteGraspEvent>* writer) {
  const absl::Time start = absl::Now();
  auto run = [&]() -> absl::Status {
    // Everything is translated and validated before the arm is touched.
    ASSIGN_OR_RETURN(const GraspRequest grasp, FromProtoGraspRequest(*request, options_));
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    bool first = true;
    Placement placement;
    StopTrailer trailer(context);
    auto on_phase = [&](const PhaseReport& report) {
      trailer.Note(report);
      v1::ExecuteGraspEvent event = ToProtoGraspEvent(report, grasp.planner.finger_pad_thickness_m);
      if (first) {
        AddPlanToEvent(grasp.base, placement, options_.pix2base.table_z_m, &event);
        first = false;
      }
      event.set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
      writer->Write(event);
    };
    ASSIGN_OR_RETURN(const ExecutionResult result,
                     RunMotion(context, lease, grasp.planner,
                               [&](MotionController& mc, const RunControl& control) {
                                 return mc.ExecuteGraspAndPlace(
                                     grasp.command, on_phase, control,
                                     [&](const MotionPlan& plan) { placement = plan.placement; });
                               }));
    (void)result;
    return absl::OkStatus();
  };
  return GuardedStatus("ExecuteGrasp", run);
}

grpc::Status ControllerServiceImpl::MoveTo(grpc::ServerContext* context,
                                           const v1::MoveToRequest* request,
                                           v1::MoveToResponse* response) {
  const absl::Time start = absl::Now();
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const double speed, SpeedScale(request->speed_scale()));
    ArmRegistry::Motion motion;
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
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    ASSIGN_OR_RETURN(const ExecutionResult result,
                     RunMotion(context, lease, options_.planner, motion));
    ToProtoArmState(result.final_state, response->mutable_joint_state());
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  };
  return GuardedStatus("MoveTo", run);
}

grpc::Status ControllerServiceImpl::Sleep(grpc::ServerContext* context,
                                          const v1::SleepRequest* request,
                                          v1::SleepResponse* response) {
  const absl::Time start = absl::Now();
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    StopTrailer trailer(context);
    ASSIGN_OR_RETURN(const ExecutionResult result,
                     RunMotion(context, lease, options_.planner,
                               [&trailer](MotionController& mc, const RunControl& control) {
                                 return mc.Sleep(1.0, trailer.callback(), control);
                               }));
    ToProtoArmState(result.final_state, response->mutable_joint_state());
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  };
  return GuardedStatus("Sleep", run);
}

grpc::Status ControllerServiceImpl::GetJointState(grpc::ServerContext* /*context*/,
                                                  const v1::GetJointStateRequest* request,
                                                  v1::GetJointStateResponse* response) {
  const absl::Time start = absl::Now();
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    ASSIGN_OR_RETURN(const ArmState state, lease.arm().ReadState());
    ToProtoArmState(state, response->mutable_joint_state());
    *response->mutable_x_base_fingertip() = ToProtoPose(robot::FingertipPose(state.position_rad));
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  };
  return GuardedStatus("GetJointState", run);
}

grpc::Status ControllerServiceImpl::Stop(grpc::ServerContext* /*context*/,
                                         const v1::StopRequest* request,
                                         v1::StopResponse* response) {
  const absl::Time start = absl::Now();
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    // A running motion halts through its executor (it then ends ABORTED); an idle arm
    // halts directly.
    RETURN_IF_ERROR(arms_.Stop(lease));
    ASSIGN_OR_RETURN(const ArmState state, lease.arm().ReadState());
    ToProtoArmState(state, response->mutable_joint_state());
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  };
  return GuardedStatus("Stop", run);
}

grpc::Status ControllerServiceImpl::GetArmFaults(grpc::ServerContext* /*context*/,
                                                 const v1::GetArmFaultsRequest* request,
                                                 v1::GetArmFaultsResponse* response) {
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    ASSIGN_OR_RETURN(const ArmHealth health, lease.arm().ReadHealth());
    response->set_connected(health.connected);
    response->set_last_error(health.last_error);
    for (const ServoFault& f : health.faults) ToProtoFault(f, response->add_faults());
    return absl::OkStatus();
  };
  return GuardedStatus("GetArmFaults", run);
}

grpc::Status ControllerServiceImpl::RebootServo(grpc::ServerContext* /*context*/,
                                                const v1::RebootServoRequest* request,
                                                v1::RebootServoResponse* response) {
  auto run = [&]() -> absl::Status {
    if (request->servo_id() < 0 || request->servo_id() > 252) {
      return absl::InvalidArgumentError(
          absl::StrCat("servo_id: ", request->servo_id(), " is not 0 (all faulted) or 1-252"));
    }
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    // A running motion is stopped first: a rebooted servo drops its torque. Halting a faulted
    // arm may itself fail (that is why it is being rebooted): not an error here.
    arms_.Stop(lease).IgnoreError();
    ASSIGN_OR_RETURN(const std::vector<int> rebooted, lease.arm().RebootServo(request->servo_id()));
    for (int id : rebooted) response->add_rebooted_servo_ids(id);
    absl::StatusOr<ArmHealth> health = lease.arm().ReadHealth();
    if (health.ok()) {
      for (const ServoFault& f : health->faults) ToProtoFault(f, response->add_faults());
    }
    return absl::OkStatus();
  };
  return GuardedStatus("RebootServo", run);
}

grpc::Status ControllerServiceImpl::ReconnectArm(grpc::ServerContext* /*context*/,
                                                 const v1::ReconnectArmRequest* request,
                                                 v1::ReconnectArmResponse* response) {
  auto run = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const ArmRegistry::Lease lease, AcquireArm(request->sim_session_id()));
    arms_.Stop(lease).IgnoreError();  // as in RebootServo
    RETURN_IF_ERROR(lease.arm().Reconnect());
    ASSIGN_OR_RETURN(const ArmState state, lease.arm().ReadState());
    ToProtoArmState(state, response->mutable_joint_state());
    return absl::OkStatus();
  };
  return GuardedStatus("ReconnectArm", run);
}

}  // namespace clasp::controller
