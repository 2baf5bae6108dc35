#pragma once
// Pick-and-place with ground-truth grasps through the controller service on simulated arms,
// shared by the ctest (sim_pick_place_test) and the bench (bench/controller/
// sim_pick_place_eval): one object of a class at a seeded random pose on the table; the
// catalogue's grasp becomes an image decision (as the reasoner sends it), the ground-truth
// instance mask a target footprint (as perception describes it), ControllerService executes
// it over SimArm on an in-process SimulatorService, and the simulator scores the placement.

#include <memory>
#include <string>
#include <vector>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/scene.h"

namespace clasp::controller::testing {

struct PickPlaceOptions {
  // Send ExecuteGraspRequest.target_footprint (the object's centre is placed); false: the
  // grasp point goes to the zone centre (the behaviour without the field).
  bool send_footprint = true;
  int camera_px = 512;
  // Print every ExecuteGrasp event.
  bool verbose = false;
};

struct TrialResult {
  ObjectClass object_class = ObjectClass::kUnknown;
  int placement = 0;                                      // index of the seeded placement
  Eigen::Vector3d pose_xy_yaw = Eigen::Vector3d::Zero();  // the object's x, y (m), yaw (rad)
  bool executed = false;                                  // ExecuteGrasp returned OK
  std::string error;                                      // its error otherwise
  bool grasped = false;                                   // CLOSE ended on the object
  bool placed = false;  // the simulator: footprint centre in the correct zone
  double correct_zone_iou = 0.0;
  // Footprint centre (simulator) to the zone centre after the place, metres.
  double center_to_zone_center_m = 0.0;
  // The release the controller reported: fingertip point and predicted object centre (B).
  Eigen::Vector3d place_point_B = Eigen::Vector3d::Zero();
  bool has_predicted_center = false;
  Eigen::Vector2d predicted_center_B = Eigen::Vector2d::Zero();
  bool place_point_in_zone = false;  // the fingertip release point lies in the zone
  int sim_steps = 0;                 // simulator steps (0.2 s control cycles) the trial took
};

struct ClassResult {
  ObjectClass object_class = ObjectClass::kUnknown;
  int placed = 0;
  std::vector<TrialResult> trials;
};

// An in-process simulator + controller server pair. Thread-safe: each trial uses its own
// simulator session (and so its own simulated arm).
class SimPickPlaceRig {
 public:
  static absl::StatusOr<std::unique_ptr<SimPickPlaceRig>> Start();
  ~SimPickPlaceRig();

  // A scene for placement `placement` of `object_class` and the ExecuteGrasp request for it
  // (session open; close it with CloseSession).
  struct Prepared {
    std::string session_id;
    v1::ExecuteGraspRequest request;
    Zone zone;
    Eigen::Isometry3d X_BO = Eigen::Isometry3d::Identity();  // the object at the start
    Eigen::Vector3d p_OCentroid = Eigen::Vector3d::Zero();   // its visible centroid in O
    Eigen::Vector3d pose_xy_yaw = Eigen::Vector3d::Zero();
  };
  absl::StatusOr<Prepared> Prepare(ObjectClass object_class, int placement,
                                   const PickPlaceOptions& options);
  void CloseSession(const std::string& session_id);

  // Clients of the in-process servers.
  v1::SimulatorService::Stub& simulator();
  v1::ControllerService::Stub& controller();
  // The in-process channel both servers answer on (for other clients of them).
  std::shared_ptr<grpc::Channel> channel();

  // Runs placement `placement` (seeded by class and index) of `object_class`. Errors only for
  // failures of the rig itself (simulator calls); a failed grasp or place is a result.
  absl::StatusOr<TrialResult> RunTrial(ObjectClass object_class, int placement,
                                       const PickPlaceOptions& options);

  // All 15 classes x `placements`, spread over `threads` worker threads (classes in
  // parallel), in class order.
  absl::StatusOr<std::vector<ClassResult>> RunAllClasses(int placements,
                                                         const PickPlaceOptions& options,
                                                         int threads);

  struct Impl;

 private:
  explicit SimPickPlaceRig(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// "class placed / tried" lines and a total, for printing.
std::string FormatClassResults(const std::vector<ClassResult>& results);

}  // namespace clasp::controller::testing
