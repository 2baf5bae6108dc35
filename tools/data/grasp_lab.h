#pragma once
// The data engine's physics bench: an in-process simulator server and, per grasp attempt, the
// controller as the stack runs it on simulated arms (ControllerService over SimArm: Pix2Base,
// motion plan, executor). A scene is a seeded simulator clutter scene; every attempt runs in a
// fresh session of the same scene (same seed, same classes), so attempts do not disturb each
// other and any attempt can be replayed. The label comes from the simulator's ground truth at
// end of the pick-and-place, which runs whole (ground truth read mid-run would race the
// controller's next phase): the simulator tracks held / dropped / released every step.
//
// Thread-safe: scenes and attempts run in their own sessions and may run concurrently.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "opencv2/core/mat.hpp"
#include "services/common/grasp.h"
#include "services/common/scene.h"
#include "services/perception/perceiver.h"

namespace clasp::data {

// How an executed (or refused) candidate grasp ended, by the simulator's ground truth.
enum class GraspOutcome {
  kSuccess = 0,     // lifted: held off the table by both fingers from LIFT to the release
  kMissed = 1,      // the jaws closed on nothing (the controller's CLOSE report)
  kSlipped = 2,     // the jaws closed on something, but the target was not held up at LIFT
  kCollided = 3,    // the controller's motion guard stopped the arm on an unexpected contact
  kInfeasible = 4,  // refused before motion: a constraint predicate, Pix2Base, IK or the planner
};
inline constexpr int kNumGraspOutcomes = 5;
// "success", "missed", "slipped", "collided", "infeasible".
const char* GraspOutcomeName(GraspOutcome outcome);
// INVALID_ARGUMENT naming `field` for an unknown name.
absl::StatusOr<GraspOutcome> GraspOutcomeFromName(absl::string_view name, absl::string_view field);

// A seeded clutter scene: the simulator's generator places `classes` (one object each, object
// k has id k + 1) from `seed`; the sensing profile's draws are derived from the same seed.
struct SceneRequest {
  std::uint64_t seed = 0;
  std::vector<ObjectClass> classes;
  v1::SensingProfile sensing = v1::SENSING_PROFILE_REALISTIC;
  int camera_px = 320;
};

// One rendered observation of a fresh scene.
struct Observation {
  v1::Frame frame;       // rgb, depth, camera (as reported to perception) and instance ids
  cv::Mat rgb;           // CV_8UC3 RGB
  cv::Mat depth_m;       // CV_32FC1 metres along the optical axis, NaN invalid
  cv::Mat instance_ids;  // CV_32SC1, object k = k + 1
  CameraModel camera;    // intrinsics and X_BC as reported
  Scene scene;           // oracle perception of the frame (object ids = simulator ids)
  // The default perception's view (geometric pathway on RGB-D + calibration, the classifier
  // the lab was started with): what the deployed reasoner sees. Empty without a perceiver.
  Scene prior_scene;
  // prior_scene.objects[i] is simulator object prior_truth_ids[i] (mask IoU >= 0.5), else 0.
  std::vector<int> prior_truth_ids;
  std::vector<double> rest_z_m;  // ground-truth height of each object's frame origin (B), by id-1
};

// What one attempt did, and its label.
struct AttemptResult {
  GraspOutcome outcome = GraspOutcome::kInfeasible;
  bool motion_started = false;   // the controller accepted the request and moved
  bool guard_stopped = false;    // the motion guard stopped the arm
  bool object_grasped = false;   // CLOSE ended with the fingers stalled on something
  double final_opening_m = 0.0;  // jaw opening at the end of CLOSE
  bool lift_reached = false;     // LIFT ended successfully (the arm rose; the target may not)
  // Ground truth at the end of the attempt (tracked by the simulator every physics step).
  bool released = false;     // held off the table, then let go by the opening gripper
  bool dropped = false;      // held, then lost while the gripper was not opening
  bool held_at_end = false;  // still held (a guard stop after the lift)
  bool target_off_table = false;
  std::string message;  // the first failed phase or the controller's error
  // With render_after_failure and a failed attempt: the table after the arm went back to its
  // sleep pose (CV_8UC3 RGB), what the judger's AFTER frame shows. Empty otherwise.
  cv::Mat after_rgb;
};

class GraspLab {
 public:
  // Starts the in-process simulator server. `prior_perceiver`: the default perception for
  // Observation::prior_scene (nullopt: no prior scene).
  static absl::StatusOr<std::unique_ptr<GraspLab>> Start(
      std::optional<perception::Perceiver> prior_perceiver = std::nullopt);
  ~GraspLab();

  // Resets a fresh session to `scene`, renders and perceives it (oracle), then closes it.
  // Errors: the simulator's (INVALID_ARGUMENT for a bad scene, ...).
  absl::StatusOr<Observation> Observe(const SceneRequest& scene);

  // Executes `decision` (reasoned on `obs`, which must be an observation of `scene`) in a fresh
  // session of `scene` (pick and place into the decision's zone) and labels it by the ground truth
  // of simulator object `truth_id` (the decision's target_id may be a perceived id). A grasp the
  // controller refuses is kInfeasible, not an error; errors are failures of the bench itself. With
  // `render_after_failure`, a failed attempt also sends the arm to sleep and renders
  // AttemptResult::after_rgb.
  absl::StatusOr<AttemptResult> Attempt(const SceneRequest& scene, const Observation& obs,
                                        const GraspDecision& decision, int truth_id,
                                        bool render_after_failure = false);

 private:
  GraspLab() = default;
  absl::StatusOr<std::string> NewSession(const SceneRequest& scene, std::vector<Zone>* zones);
  void CloseSession(const std::string& session);
  struct Servers;
  std::unique_ptr<Servers> servers_;
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  perception::Perceiver oracle_;
  std::optional<perception::Perceiver> prior_;
};

}  // namespace clasp::data
