// clasp-controller: arm motion (Pix2Base, grasp-and-place trajectories, safety envelope) for
// simulated WidowX 250S arms (one per simulator session) or one real arm on its Dynamixel bus.

#include <cstdio>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "services/common/auth/bearer_tokens.h"
#include "services/common/cell/cell.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/controller/dynamixel/dynamixel_arm.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/serialized_arm.h"
#include "services/controller/grpc/sim_arm.h"
#include "spdlog/spdlog.h"

ABSL_FLAG(int, port, 50052, "Port to listen on (0 = any free port)");
ABSL_FLAG(std::string, arm, "sim", "Arm backend: sim (a simulator session) or dynamixel");
ABSL_FLAG(std::string, sim, "127.0.0.1:50051", "--arm=sim: the simulator service address");
ABSL_FLAG(std::string, sim_session, "", "--arm=sim: session driven when a request names none");
ABSL_FLAG(std::string, serial, "/dev/ttyDXL", "--arm=dynamixel: serial port of the U2D2");
ABSL_FLAG(int, baud, 1000000, "--arm=dynamixel: bus baud rate");
ABSL_FLAG(std::string, release_policy, "sleep",
          "--arm=dynamixel: what the controller does with the arm when it shuts down (SIGTERM): "
          "sleep (lower to the sleep pose over 3 s, then torque off; a faulted arm is held), "
          "hold (torque stays on where it is), off (torque off at once: the arm falls)");
ABSL_FLAG(absl::Duration, control_period, absl::Milliseconds(20),
          "--arm=dynamixel: control period (the simulator always steps 0.2 s, 5 Hz)");
ABSL_FLAG(absl::Duration, sim_arm_idle_timeout, clasp::controller::kSimArmIdleTimeout,
          "--arm=sim: a session's arm unused this long is released (its step stream closed); it "
          "reconnects on its next use");
ABSL_FLAG(bool, sim_real_time, false,
          "--arm=sim: pace the simulated arm in wall time (one 0.2 s step per 0.2 s, like the "
          "real arm) instead of as fast as the simulator steps; for watching and timing tests");
ABSL_FLAG(double, velocity_scale, 0.5, "Scale of the arm's velocity limits (pi rad/s), (0, 1]");
// The real arm's fingertip floor until robot files carry a real cell (issue 15): hard pads on
// a table whose height is only as good as its calibration. The simulated arm uses the cell's.
constexpr double kRealArmMinFingertipHeight_m = 0.01;
ABSL_FLAG(double, min_fingertip_height_m, -1.0,
          "Lowest fingertip height above the table, metres (default: the cell's floor for "
          "--arm=sim, whose soft pads can touch the table; 0.01 for the real arm)");
ABSL_FLAG(double, finger_pad_thickness_m, clasp::cell::DefaultCell().gripper.pad.inward_m(),
          "Each finger pad's thickness inward of its finger frame, metres (default: the cell's, "
          "half its pad thickness)");

ABSL_FLAG(bool, guard_motion, false,
          "Guarded motion: stop the arm and end the call ABORTED on an unexpected contact or a "
          "joint stalled at its torque limit (services/controller/README.md)");
ABSL_FLAG(double, pad_contact_min_force_n, 0.5,
          "Guarded motion: a finger pad touching another object with less normal force (N) "
          "while carrying does not stop the arm");

ABSL_FLAG(
    std::string, auth_tokens_file, "",
    "Bearer tokens the motion RPCs (ExecuteGrasp, MoveTo, Sleep, Stop) require, one per "
    "line: the coordinator's --controller_token_file (docs/SECURITY.md); needs "
    "--tls_cert_file. GetJointState, GetArmFaults and health stay open. Empty = no token check");

using namespace clasp::controller;  // NOLINT

namespace {

// --arm=sim: one simulated arm per simulator session, over --sim; sets the executor and
// planner for it. The error to print when a flag is out of range.
absl::StatusOr<ArmFactory> SimArmFactory(ControllerServiceOptions& options) {
  auto channel = clasp::MakeChannel(absl::GetFlag(FLAGS_sim));
  options.executor.pacing = absl::GetFlag(FLAGS_sim_real_time) ? ExecutorOptions::Pacing::kRealTime
                                                               : ExecutorOptions::Pacing::kBackend;
  options.executor.empty_grasp_margin_m = kSimEmptyGraspMargin_m;
  options.planner.control_period = absl::Milliseconds(200);
  options.arm_idle_timeout = absl::GetFlag(FLAGS_sim_arm_idle_timeout);
  if (options.arm_idle_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("--sim_arm_idle_timeout must be > 0");
  }
  return ArmFactory([channel](const std::string& session) -> absl::StatusOr<std::unique_ptr<Arm>> {
    if (session.empty()) {
      return absl::InvalidArgumentError(
          "sim_session_id: name the simulator session to drive (or start with "
          "--sim_session)");
    }
    auto arm = std::make_unique<SimArm>(channel, session);
    RETURN_IF_ERROR(arm->Connect());
    return arm;
  });
}

// The real arm until the first call takes it into the ArmRegistry (which releases it when the
// server stops). If no call ever did, the shutdown torque policy (--release_policy) is applied
// here, when the factory goes.
struct PendingArm {
  std::unique_ptr<Arm> arm;
  ~PendingArm() {
    if (arm != nullptr) arm->Release().IgnoreError();
  }
};

// --arm=dynamixel: the one real arm on --serial, opened and checked now: a missing port or a
// silent servo is a startup error, not a surprise at the first motion. Sets the executor and
// planner for it; the error to print when it cannot be opened.
absl::StatusOr<ArmFactory> DynamixelArmFactory(ControllerServiceOptions& options) {
  DynamixelArmOptions arm_options;
  arm_options.device = absl::GetFlag(FLAGS_serial);
  arm_options.baud = absl::GetFlag(FLAGS_baud);
  arm_options.control_period = absl::GetFlag(FLAGS_control_period);
  const std::string policy = absl::GetFlag(FLAGS_release_policy);
  if (policy == "sleep") {
    arm_options.release_policy = ReleasePolicy::kSleepThenTorqueOff;
  } else if (policy == "hold") {
    arm_options.release_policy = ReleasePolicy::kHold;
  } else if (policy == "off") {
    arm_options.release_policy = ReleasePolicy::kTorqueOff;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("--release_policy must be sleep, hold or off, got '", policy, "'"));
  }
  const clasp::robot::JointVector sleep = clasp::robot::Wx250s().sleep_pose_rad;
  for (int j = 0; j < clasp::robot::kNumArmJoints; ++j) arm_options.sleep_pose_rad[j] = sleep[j];
  options.planner.control_period = arm_options.control_period;
  options.executor.pacing = ExecutorOptions::Pacing::kRealTime;
  options.ignore_session_ids = true;  // one arm, whatever a request's sim_session_id says
  ASSIGN_OR_RETURN(std::unique_ptr<DynamixelArm> opened, DynamixelArm::Open(arm_options));
  auto arm = std::make_shared<PendingArm>();
  arm->arm = std::make_unique<SerializedArm>(std::move(opened));
  RETURN_IF_ERROR(arm->arm->Connect());
  return ArmFactory([arm](const std::string&) -> absl::StatusOr<std::unique_ptr<Arm>> {
    if (arm->arm == nullptr) return absl::FailedPreconditionError("the real arm is already in use");
    return std::move(arm->arm);
  });
}

// The motion RPCs' token check from --auth_tokens_file (none when it is empty). Every method
// but GetJointState and GetArmFaults (read-only) is guarded, so that a motion RPC added later
// is guarded too; RebootServo and ReconnectArm move servos and are guarded.
absl::StatusOr<clasp::ServiceTokens> MotionTokensFromFlags() {
  return clasp::ServiceTokensFromFile(absl::GetFlag(FLAGS_auth_tokens_file), "--auth_tokens_file",
                                      {"GetJointState", "GetArmFaults"});
}

}  // namespace

int main(int argc, char** argv) {
  clasp::BlockTerminationSignals();
  clasp::InitBinary(argc, argv, "clasp-controller",
                    "clasp-controller: arm motion for the simulated or the real WidowX 250S\n"
                    "Usage: clasp-controller [--port=50052] (--arm=sim --sim=ADDR | "
                    "--arm=dynamixel --serial=/dev/ttyUSB0 --baud=1000000)");
  // Flags first: a bad token file must not leave the real arm opened.
  absl::StatusOr<clasp::ServiceTokens> tokens = MotionTokensFromFlags();
  if (!tokens.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(tokens.status().message()).c_str());
    return 1;
  }

  const std::string backend = absl::GetFlag(FLAGS_arm);
  ControllerServiceOptions options;
  options.default_session = absl::GetFlag(FLAGS_sim_session);
  options.planner.finger_pad_thickness_m = absl::GetFlag(FLAGS_finger_pad_thickness_m);
  const double scale = absl::GetFlag(FLAGS_velocity_scale);
  if (!(scale > 0.0 && scale <= 1.0)) {
    std::fprintf(stderr, "error: --velocity_scale must be in (0, 1], got %g\n", scale);
    return 1;
  }
  options.planner.envelope.velocity_scale = scale;
  options.executor.guard_motion = absl::GetFlag(FLAGS_guard_motion);
  options.executor.pad_contact_min_force_n = absl::GetFlag(FLAGS_pad_contact_min_force_n);
  if (absl::Status s = ValidateExecutorOptions(options.executor); !s.ok()) {
    std::fprintf(stderr, "error: --pad_contact_min_force_n: %s\n",
                 std::string(s.message()).c_str());
    return 1;
  }

  // The fingertip floor: flat objects (scissors, 2 mm grasp) need the sim's low floor.
  double floor_m = absl::GetFlag(FLAGS_min_fingertip_height_m);
  if (floor_m < 0.0) {
    floor_m = backend == "sim" ? clasp::cell::DefaultCell().floors.min_fingertip_height_m
                               : kRealArmMinFingertipHeight_m;
  }
  if (!(floor_m > 0.0 && floor_m < 0.1)) {
    std::fprintf(stderr, "error: --min_fingertip_height_m must be in (0, 0.1), got %g\n", floor_m);
    return 1;
  }
  options.planner.envelope.min_fingertip_height_m = floor_m;
  options.pix2base.min_fingertip_height_m = floor_m;

  absl::StatusOr<ArmFactory> factory;
  if (backend == "sim") {
    factory = SimArmFactory(options);
  } else if (backend == "dynamixel") {
    factory = DynamixelArmFactory(options);
  } else {
    factory = absl::InvalidArgumentError(
        absl::StrCat("--arm must be sim or dynamixel, got '", backend, "'"));
  }
  if (!factory.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(factory.status().message()).c_str());
    return 1;
  }

  ControllerServiceImpl service(*std::move(factory), options);
  return clasp::RunServer(absl::GetFlag(FLAGS_port), &service, "clasp.v1.ControllerService",
                          "clasp-controller", {}, *std::move(tokens));
}
