#include "services/controller/grpc/sim_arm.h"

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"

namespace clasp::controller {
namespace {

ArmState FromProtoState(const v1::JointState& j) {
  ArmState s;
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    if (i < j.position_rad_size()) s.position_rad[i] = j.position_rad(i);
    if (i < j.velocity_rad_s_size()) s.velocity_rad_s[i] = j.velocity_rad_s(i);
    if (i < j.effort_n_m_size()) s.effort_n_m[i] = j.effort_n_m(i);
    if (i < j.stalled_size()) s.stalled[i] = j.stalled(i);
  }
  s.contacts.reserve(j.contacts_size());
  for (const v1::ArmContact& c : j.contacts()) {
    ArmContact& out = s.contacts.emplace_back();
    out.link = c.link();
    out.other = c.other();
    out.other_object_id = c.other_object_id();
    out.max_normal_force_n = c.max_normal_force_n();
    out.p_BContact =
        Eigen::Vector3d(c.position_base_m().x(), c.position_base_m().y(), c.position_base_m().z());
  }
  s.contact_stop = j.contact_stop();
  s.finger_position_m = j.finger_position_m();
  s.finger_velocity_m_s = j.finger_velocity_m_s();
  s.torque_enabled = true;
  s.stamp = absl::Now();
  return s;
}

std::chrono::system_clock::time_point Deadline(absl::Duration d) {
  return std::chrono::system_clock::now() + absl::ToChronoMilliseconds(d);
}

}  // namespace

SimArm::SimArm(std::shared_ptr<grpc::Channel> channel, std::string session_id,
               absl::Duration call_timeout)
    : stub_(v1::SimulatorService::NewStub(channel)),
      session_id_(std::move(session_id)),
      call_timeout_(call_timeout) {}

SimArm::~SimArm() {
  std::lock_guard<std::mutex> lock(mu_);
  CloseStreamLocked();
}

absl::Status SimArm::Connect() {
  std::lock_guard<std::mutex> lock(mu_);
  // The session must exist: read its state once.
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline(call_timeout_));
  v1::GetGroundTruthRequest req;
  req.set_session_id(session_id_);
  v1::GetGroundTruthResponse resp;
  const grpc::Status s = stub_->GetGroundTruth(&ctx, req, &resp);
  if (!s.ok()) {
    return absl::Status(FromGrpcStatus(s).code(),
                        absl::StrCat("simulator session '", session_id_, "': ", s.error_message()));
  }
  last_state_ = FromProtoState(resp.joint_state());
  have_state_ = true;
  return absl::OkStatus();
}

absl::StatusOr<ArmState> SimArm::ReadState() {
  std::lock_guard<std::mutex> lock(mu_);
  if (!have_state_) return absl::FailedPreconditionError("sim arm: not connected");
  return last_state_;
}

absl::Status SimArm::OpenStreamLocked() {
  if (stream_ != nullptr) return absl::OkStatus();
  stream_context_ = std::make_unique<grpc::ClientContext>();
  stream_ = stub_->StreamSteps(stream_context_.get());
  if (stream_ == nullptr) return absl::UnavailableError("sim arm: cannot open StreamSteps");
  return absl::OkStatus();
}

void SimArm::CloseStreamLocked() {
  if (stream_ == nullptr) return;
  stream_->WritesDone();
  stream_context_->TryCancel();
  stream_->Finish().ok();
  stream_.reset();
  stream_context_.reset();
}

absl::Status SimArm::StepLocked(const ArmGoal& goal) {
  RETURN_IF_ERROR(OpenStreamLocked());
  v1::StepRequest req;
  req.set_session_id(session_id_);
  ToProtoJoints(goal.position_rad, req.mutable_command()->mutable_position_rad());
  switch (goal.gripper.mode) {
    case GripperCommand::Mode::kOpen:
      req.mutable_command()->set_gripper(v1::GRIPPER_MODE_OPEN);
      break;
    case GripperCommand::Mode::kClose:
      req.mutable_command()->set_gripper(v1::GRIPPER_MODE_CLOSE);
      break;
    default:
      req.mutable_command()->set_gripper(v1::GRIPPER_MODE_UNSPECIFIED);
      break;
  }
  req.mutable_command()->set_gripper_effort_fraction(goal.gripper.effort_fraction);
  req.mutable_command()->set_stop_on_contact(goal.stop_on_contact);
  v1::StepResponse resp;
  if (!stream_->Write(req) || !stream_->Read(&resp)) {
    // The stream ended: report the simulator's reason, and reopen on the next goal.
    const grpc::Status s = stream_->Finish();
    stream_.reset();
    stream_context_.reset();
    const absl::Status status =
        s.ok() ? absl::UnavailableError("simulator closed the stream") : FromGrpcStatus(s);
    return absl::Status(status.code(), absl::StrCat("sim arm step: ", status.message()));
  }
  last_state_ = FromProtoState(resp.joint_state());
  have_state_ = true;
  last_gripper_ = goal.gripper;
  last_guarded_ = goal.stop_on_contact;
  return absl::OkStatus();
}

absl::Status SimArm::WriteGoal(const ArmGoal& goal) {
  if (!goal.position_rad.allFinite() || !std::isfinite(goal.gripper.effort_fraction)) {
    return absl::InvalidArgumentError("sim arm: goal has non-finite values");
  }
  std::lock_guard<std::mutex> lock(mu_);
  return StepLocked(goal);
}

absl::Status SimArm::Halt() {
  std::lock_guard<std::mutex> lock(mu_);
  if (!have_state_) return absl::FailedPreconditionError("sim arm: not connected");
  // Hold the present position for one control step, keeping the gripper's command and the
  // guard (a halted arm that touches something new still reports it).
  ArmGoal hold;
  hold.position_rad = last_state_.position_rad;
  hold.gripper = last_gripper_;
  hold.stop_on_contact = last_guarded_;
  return StepLocked(hold);
}

absl::Status SimArm::Release() {
  std::lock_guard<std::mutex> lock(mu_);
  CloseStreamLocked();
  return absl::OkStatus();
}

}  // namespace clasp::controller
