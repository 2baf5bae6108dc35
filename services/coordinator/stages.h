#pragma once
// The coordinator's view of the other services: abstract stage interfaces the closed loop
// (Algorithm 1) drives. The lead implements them with gRPC clients; tests use in-process
// fakes. Every call takes an absolute deadline and a cancellation token and must return by the
// deadline (DEADLINE_EXCEEDED) or soon after cancellation (CANCELLED). UNAVAILABLE means
// "transient, worth retrying"; the loop retries it with backoff. Implementations must be safe to
// call from several threads at once (the ASYNC policy calls the perception, reasoner and judger
// from background workers while the controller executes).

#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/execution_outcome.h"
#include "services/common/grasp.h"
#include "services/common/scene.h"
#include "services/coordinator/cancel.h"

namespace clasp::coordinator {

// One RGB-D capture of the table with its calibration and the category zones.
struct Frame {
  std::string image_id;  // opaque reference to the stored images, unique per capture
  cv::Mat rgb;           // CV_8UC3, RGB order
  cv::Mat depth;         // CV_32FC1 metres along the optical axis, NaN invalid; may be empty
  CameraModel camera;    // intrinsics and X_BC (camera optical frame in the base frame B)
  std::vector<Zone> zones;
  absl::Time stamp = absl::InfinitePast();
  double server_compute_s = 0.0;  // the camera service's reported compute time; 0 = unknown
};

// Perception's answer: the scene and the objects that match the instruction.
struct PerceptionResult {
  Scene scene;
  // ObjectInstance::id values in `scene` that match the instruction, best first. Empty means the
  // target was not found (the loop's "P = none").
  std::vector<int> candidate_ids;
  std::string image_id;  // the frame the scene was perceived from
  double server_compute_s = 0.0;  // the perception service's reported compute time; 0 = unknown
};

// One diagnosis from the judger, handed back to the reasoner (the loop's F).
struct Feedback {
  int attempt = 0;  // 1-based attempt whose outcome was judged
  Verdict verdict = Verdict::kUnspecified;
  std::string rationale;
  GraspCorrection correction;
  // The judged grasp and the scene it was reasoned on: the reasoner's memory of failed
  // grasps is kept in that scene's image.
  GraspDecision decision;
  std::shared_ptr<const Scene> before;
  // What the judged motion came to by the arm's own signals (issue 11).
  ExecutionOutcome execution_outcome = ExecutionOutcome::kUnspecified;
};
// Every diagnosis so far for the current object, oldest first.
using FeedbackMemory = std::vector<Feedback>;

// Phases of one pick-and-place motion, in execution order.
enum class MotionPhase {
  kApproach = 0,  // above the grasp point, gripper open
  kDescend,
  kClose,
  kLift,
  kTransport,  // carrying toward the zone
  kPlace,      // lowering into the zone
  kRelease,
  kRetreat,  // back up and away from the zone
  kSleep,    // back at the sleep pose, clear of the camera's view
};
const char* MotionPhaseName(MotionPhase phase);

struct PhaseReport {
  MotionPhase phase = MotionPhase::kApproach;
  absl::Time start = absl::InfinitePast();
  absl::Time end = absl::InfinitePast();
  bool ok = true;
  // Opening between the finger pads at the phase's end, metres; NaN if not reported.
  double jaw_opening_m = std::numeric_limits<double>::quiet_NaN();
};

// Outcome of ExecuteGrasp. `success` means the motion was carried out (reached, closed, carried,
// released), whether or not the jaws held the object: a missed grasp must come back as success
// = true with final_finger_opening_m ~ 0 so the judger diagnoses it and its feedback reaches the
// next attempt. success = false is for a motion that could not be carried out (target
// unreachable, IK failure, pre-empted); the loop then moves on to its next attempt without
// feedback (Algorithm 1: "if not ExecuteGrasp: continue").
struct ExecutionResult {
  bool success = false;
  double final_finger_opening_m = 0.0;  // each finger's distance from the centre after closing
  std::vector<PhaseReport> phases;
  std::string message;
  double server_compute_s = 0.0;  // the controller's reported time for the call; 0 = unknown
  // What the motion came to by the arm's own signals, as the controller decided it (issue 11:
  // closed on nothing, slipped in lift or transport, release blocked, motion stopped), and the
  // phase that decided it; kUnspecified when the controller does not report one (then
  // ExecutionOutcomeName infers it from the fields above). A slip or a blocked release is
  // never kCompleted, whatever `success` says about the motion.
  ExecutionOutcome outcome = ExecutionOutcome::kUnspecified;
  std::optional<MotionPhase> outcome_phase;
};

// Where in the zone ExecuteGrasp puts the object, beyond the zone itself.
struct PlaceHints {
  // The perceived target, from the frame the decision was made on (may be null): the
  // controller then puts the object's centre, not the grasp point, on the place point.
  const ObjectInstance* target = nullptr;
  // Place point (x, y) in the base frame inside the zone; unset = the zone centre.
  std::optional<Eigen::Vector2d> p_BPlace_xy;
};

// Progress notifications during ExecuteGrasp. They run on the controller's calling thread and
// must return quickly (post work elsewhere); they are only called during the ExecuteGrasp call.
// Either may be empty.
struct ExecutionCallbacks {
  // After each phase completes.
  std::function<void(const PhaseReport&)> on_phase;
  // Once, when the object has been lifted and transport begins; carries the finger opening
  // measured after closing (0 means the jaws closed on nothing). In sort-the-table the ASYNC
  // policy starts planning the next object here.
  std::function<void(double finger_opening_m)> on_transport_started;
};

class Camera {
 public:
  virtual ~Camera() = default;
  // Captures one frame. UNAVAILABLE if the camera (or simulator) does not answer.
  virtual absl::StatusOr<Frame> Capture(absl::Time deadline, const CancelToken& cancel) = 0;
};

class Perception {
 public:
  virtual ~Perception() = default;
  // Perceives `frame` and ranks the objects matching `instruction` ("put the hammer in the tools
  // zone" → hammers; "put every object in its zone" → every object). A missing target is an OK
  // result with no candidates (NOT_FOUND is accepted too and means the same).
  virtual absl::StatusOr<PerceptionResult> Perceive(const Frame& frame,
                                                    const std::string& instruction,
                                                    absl::Time deadline,
                                                    const CancelToken& cancel) = 0;
};

class Reasoner {
 public:
  virtual ~Reasoner() = default;
  // A grasp for object `target_id` of `scene` (pixels of the scene's image) and its destination
  // zone, using every earlier diagnosis in `memory`. INVALID_ARGUMENT for an unknown target_id.
  virtual absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                               const std::string& instruction,
                                               const FeedbackMemory& memory, absl::Time deadline,
                                               const CancelToken& cancel) = 0;
};

// What the judger is told about the executed motion besides the two scenes (issue 11).
struct ExecutionEvidence {
  double final_finger_opening_m = 0.0;  // jaw opening after closing, metres
  ExecutionOutcome outcome = ExecutionOutcome::kUnspecified;
  std::string message;  // the controller's words for it; may be empty
};

class Judger {
 public:
  virtual ~Judger() = default;
  // Judge with what the arm reported about the motion. By default the outcome is not passed
  // on (a judger that cannot take it) and the judgement is marked with it.
  virtual absl::StatusOr<Judgement> JudgeExecution(const Scene& before, const Scene& after,
                                                   const GraspDecision& decision,
                                                   const ExecutionEvidence& execution,
                                                   const std::vector<Zone>& zones,
                                                   absl::Time deadline, const CancelToken& cancel) {
    absl::StatusOr<Judgement> j =
        Judge(before, after, decision, execution.final_finger_opening_m, zones, deadline, cancel);
    if (j.ok()) j->execution_outcome = execution.outcome;
    return j;
  }
  // Compares the scene before the attempt with the scene after it, given the decision that was
  // executed and the finger opening (metres) measured after closing; `zones` as captured.
  virtual absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after,
                                          const GraspDecision& decision,
                                          double final_finger_opening_m,
                                          const std::vector<Zone>& zones, absl::Time deadline,
                                          const CancelToken& cancel) = 0;
};

// What the arm reports about itself (its own encoders, no ground truth): enough to tell
// whether it rests at its sleep pose with nothing in its gripper.
struct ArmReading {
  std::vector<double> position_rad;    // the six arm joints, chain order
  std::vector<double> velocity_rad_s;  // same order; may be empty
  double finger_position_m = 0.0;      // each finger's distance from the gripper centre
};

class Controller {
 public:
  virtual ~Controller() = default;
  // The arm's current reading. UNIMPLEMENTED when this controller cannot report one (then a
  // task interrupted by a coordinator restart cannot be resumed on it).
  virtual absl::StatusOr<ArmReading> ReadArm(absl::Time /*deadline*/) {
    return absl::UnimplementedError("this controller reports no arm state");
  }
  // Picks the object at decision.grasp (pixels of the image described by `camera` and `depth`,
  // projected to the base frame inside the controller: Pix2Base) and places it in `zone`.
  // `place` refines where in the zone the object goes.
  // Reports progress through `callbacks`. OK with success = false for a failed motion,
  // including one the controller's guard stopped (an unexpected contact or a stalled joint:
  // `message` names it, e.g. "unexpected contact: forearm_roll touched banana (id 3) with
  // 4.2 N during TRANSPORT"); an error status only when the controller refused the motion
  // before moving (FAILED_PRECONDITION, OUT_OF_RANGE: no phase was reported), when the robot
  // or the controller is broken or unreachable (after a phase report: e.g. a diverged
  // simulator session's FAILED_PRECONDITION; the task then fails with it), or when the call
  // was cancelled / ran out of time.
  virtual absl::StatusOr<ExecutionResult> ExecuteGrasp(
      const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
      const Zone& zone, const PlaceHints& place, const ExecutionCallbacks& callbacks,
      absl::Time deadline, const CancelToken& cancel) = 0;
  // Moves the arm to its sleep pose (Algorithm 1: ArmSleep).
  virtual absl::Status Sleep(absl::Time deadline, const CancelToken& cancel) = 0;
  // Halts any motion at once. Callable from any thread, also while ExecuteGrasp runs.
  virtual absl::Status Stop() = 0;
};

// The stages of one robot. All five must be set.
struct RobotStages {
  std::string robot_name;
  std::shared_ptr<Camera> camera;
  std::shared_ptr<Perception> perception;
  std::shared_ptr<Reasoner> reasoner;
  std::shared_ptr<Judger> judger;
  std::shared_ptr<Controller> controller;
  // The phase after which the arm no longer hides the placed object from the camera: under
  // ASYNC, Q is captured then, while the rest of the motion finishes. An overhead camera
  // sees past the arm only once it is back at its sleep pose.
  MotionPhase view_clear_after = MotionPhase::kRelease;
  // Applies a task's TaskSpec::setup before its loop starts (a simulated robot resets its
  // world to the task's scene). Null: the robot takes no setup.
  std::function<absl::Status(const std::string& setup, absl::Time deadline)> prepare;
  // The robot's world is the one a previous coordinator process left (a real table; a
  // simulator session re-attached after a restart): a task that process was running may
  // resume here, from a fresh observation, if the arm rests asleep with nothing held. False
  // (a new simulator session): such tasks fail with the reason.
  bool world_kept_across_restart = false;

  // INVALID_ARGUMENT naming the first empty field.
  absl::Status Validate() const;
};

}  // namespace clasp::coordinator
