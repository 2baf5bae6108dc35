#pragma once
// Grasp trials in the simulator for the reasoner and judger measurements: an in-process
// simulator server and, per attempt, a controller (ControllerService over SimArm, i.e. the real
// controller path: Pix2Base, motion plan, executor); scenes from the simulator's own
// seeded clutter generator; oracle perception of the rendered frame; execution of a decision
// with the simulator's ground truth read at the end of LIFT and at the end of the attempt.
// Ground truth is used only to score, never to decide.
//
// Thread-safe: trials in separate sessions may run concurrently from several threads.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/grasp.h"
#include "services/common/scene.h"
#include "services/perception/perceiver.h"

namespace clasp::simtrial {

// One rendered, perceived observation of a session.
struct Observation {
  v1::Frame frame;  // rgb, depth, camera (the controller gets camera + depth of this frame)
  Scene scene;      // oracle perception of the frame (object ids = simulator ids)
};

// Simulator ground truth of one object, reduced to what the scores need.
struct ObjectTruth {
  bool present = false;     // the object exists in the session
  bool held = false;        // both fingers touch it and it is off the table
  bool off_table = false;   // fell off the table
  bool dropped = false;     // was held at some step and is not any more
  double z_m = 0.0;         // height of its frame origin above the table
  Eigen::Vector2d xy_m = Eigen::Vector2d::Zero();
  double yaw_rad = 0.0;
  bool in_correct_zone = false;  // ScorePlacement: footprint centre in its category's zone
};

struct ExecutionOutcome {
  bool motion_ok = false;        // the ExecuteGrasp stream ended OK
  // The controller's motion guard stopped the arm (unexpected contact or a torque limit):
  // a real, failed attempt; the arm was then sent to sleep (motion_ok if that worked).
  bool guard_stopped = false;
  std::string message;           // first failed phase or the stream's error
  bool object_grasped = false;   // controller's CLOSE report (fingers stalled on something)
  double final_opening_m = 0.0;  // jaw opening at the end of CLOSE (what the judger gets)
  bool lift_reached = false;     // a LIFT end event arrived
  ObjectTruth at_lift;           // target ground truth right after LIFT ended
  ObjectTruth at_end;            // ... after the whole attempt (release, retreat, sleep)
};

class SimTrialBench {
 public:
  // Starts the simulator server on 127.0.0.1:0 (each Execute runs its own controller with the
  // simulated-arm settings the controller defines for SimArm). `camera_px`: observation size.
  static absl::StatusOr<std::unique_ptr<SimTrialBench>> Start(int camera_px = 512);
  ~SimTrialBench();

  // A new session with a generated scene: `classes` in that order, positions and yaws from the
  // simulator's generator seeded with `seed`; TASK episode (no step budget). Returns the id.
  absl::StatusOr<std::string> NewClutterScene(std::uint64_t seed,
                                              const std::vector<ObjectClass>& classes);
  // Renders the session and perceives it with the oracle backend (instance ids + classes from
  // the simulator), zones from the session.
  absl::StatusOr<Observation> Observe(const std::string& session);
  // Executes `decision` (on `obs`) through ControllerService, placing into the zone of the
  // decision's category; reads the target's ground truth after LIFT and at the end.
  absl::StatusOr<ExecutionOutcome> Execute(const std::string& session, const Observation& obs,
                                           const GraspDecision& decision);
  absl::StatusOr<ObjectTruth> Truth(const std::string& session, int object_id);
  void Close(const std::string& session);

  const std::vector<Zone>& zones() const { return zones_; }
  int camera_px() const { return camera_px_; }

 private:
  SimTrialBench() = default;
  struct Servers;
  std::unique_ptr<Servers> servers_;
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  perception::Perceiver perceiver_;
  std::vector<Zone> zones_;
  int camera_px_ = 512;
};

// A scene's class list for trial `trial` of target class `target`: the target first, then
// `clutter` distinct other classes drawn from `seed` (the order the simulator places them in
// is by size, so the target is not privileged).
std::vector<ObjectClass> ClutterClasses(ObjectClass target, int clutter, std::uint64_t seed);

// The grasp rotated by `rotate_rad` about its centre, shifted by `shift_px` and with contacts
// spread by `width_scale` about the centre (image geometry only).
ImageGrasp TransformGrasp(const ImageGrasp& g, const Eigen::Vector2d& shift_px, double rotate_rad,
                          double width_scale = 1.0);

}  // namespace clasp::simtrial
