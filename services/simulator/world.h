#pragma once
// The simulated tabletop: an ODE world with the table (surface at z = 0 of the base frame B),
// the WidowX 250S as kinematic link bodies following a servo model, two dynamic prismatic
// fingers driven by force-limited motors, objects from the catalogue, three category zones,
// ground truth, placement scoring and camera rendering. Physics settings and their reasons:
// services/simulator/PHYSICS.md.
//
// Threading: a World is not thread-safe; one thread at a time (SessionManager enforces it).
// Any thread may use it: each public method makes sure ODE's per-thread data exists.
//
// Instance ids (render and ground truth): objects 1..99 (object index + 1), arm base 100,
// arm links 101..106 (waist .. wrist_rotate), fingers 110 (left, +y of the gripper) and 111,
// table 200, zones 201 (toys), 202 (blocks), 203 (tools).

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Geometry"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "services/common/camera.h"
#include "services/common/cell/cell.h"
#include "services/common/robot/arm_command.h"
#include "services/common/robot/wx250s.h"
#include "services/common/scene.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/render/renderer.h"
#include "services/simulator/sensing.h"

namespace clasp::sim {

inline constexpr double kPhysicsDt_s = 0.002;        // 500 Hz
inline constexpr int kPhysicsStepsPerControl = 100;  // 5 Hz control
inline constexpr double kControlDt_s = kPhysicsDt_s * kPhysicsStepsPerControl;
inline constexpr int kMaxObjects = 10;
inline constexpr int kInstanceArmBase = 100;
inline constexpr int kInstanceFingerLeft = 110;
inline constexpr int kInstanceFingerRight = 111;
inline constexpr int kInstanceTable = 200;
inline constexpr int kInstanceZoneFirst = 201;

// Episode kinds and their control-step budgets (paper: 80 grasp-type, 120 put-on/stack-type).
// kTask: a coordinator task of several attempts or objects, with no step budget (the task
// has its own deadline).
enum class EpisodeKind { kGrasp = 0, kPutOn = 1, kTask = 2 };
int StepBudget(EpisodeKind kind);

// One explicitly placed object: class name (ObjectClassName), footprint centre on the table
// in B (metres) and yaw about +z (radians).
struct ObjectSpec {
  std::string class_name;
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = 0.0;
};

// What Reset builds. With `objects` non-empty the scene is exactly those objects. Otherwise a
// scene is generated from `seed`: the classes in `class_names` (in that order) if given,
// else `num_objects` distinct random classes (0 = a random count in 1..10); positions
// uniformly in the spawn area in front of the arm, random yaw, no interpenetration.
struct ResetRequest {
  std::vector<ObjectSpec> objects;
  std::uint64_t seed = 0;
  int num_objects = 0;
  std::vector<std::string> class_names;
  // Name of the task's target class (optional; must name a class present in the scene).
  std::string target_class;
  EpisodeKind episode = EpisodeKind::kGrasp;
  // Sensing conditions of the episode (sensing.h, docs/SENSING.md) and the seed of their
  // draws (0 = derived from `seed`).
  SensingProfile sensing = SensingProfile::kIdeal;
  std::uint64_t sensing_seed = 0;
};

// One control step's goal (joint position goals within the wx250s limits, the gripper, and
// guarded motion): defined once for the simulator and the controller's arm backends
// (services/common/robot/arm_command.h).
using robot::ArmGoal;
using robot::GripperCommand;

// What an arm link touched during a control step.
enum class ArmLink {
  kBase = 0,
  kWaist,
  kShoulder,
  kElbow,
  kForearmRoll,
  kWristAngle,
  kWristRotate,
  kFingerLeft,
  kFingerRight
};
inline constexpr int kNumArmLinks = 9;
std::string_view ArmLinkName(ArmLink link);

struct ArmContact {
  ArmLink link = ArmLink::kBase;
  // The other body: an object (its id, index + 1, and class), or with other_object_id 0 the
  // floor (other_is_floor) or the table.
  int other_object_id = 0;
  ObjectClass other_class = ObjectClass::kUnknown;
  bool other_is_floor = false;
  double max_normal_force_n = 0.0;
  Eigen::Vector3d p_BContact = Eigen::Vector3d::Zero();  // at the largest force
};

// Arm state after a step.
struct JointState {
  robot::JointVector position_rad = robot::JointVector::Zero();
  robot::JointVector velocity_rad_s = robot::JointVector::Zero();
  robot::JointVector goal_rad = robot::JointVector::Zero();
  // Each finger's distance from the gripper centre line (finger frames), metres; and the
  // mean of the two. The free gap between the pads is (left + right) - the pad thickness.
  double finger_left_m = 0.0;
  double finger_right_m = 0.0;
  double finger_position_m = 0.0;
  double finger_velocity_m_s = 0.0;
  double squeeze_force_n = 0.0;  // force limit of the closing motor this step
  // Load torque on each joint about its axis from the arm's contacts and the gripper's load
  // (the links' own weight is not modelled), N·m: the mean over the control step's last
  // kContactWindowSteps physics steps (as a servo's filtered present current).
  robot::JointVector effort_n_m = robot::JointVector::Zero();
  // A joint's servo stalled at its torque limit during the step (StallTorque_n_m).
  std::array<bool, robot::kNumArmJoints> stalled{};
  // Every (link, other body) pair in contact during the step.
  std::vector<ArmContact> contacts;
  // The command's guard stopped the arm (ArmGoal.stop_on_contact).
  bool contact_stop = false;
  // An arm link (not a finger pad) touched the table during the last control step.
  bool arm_touching_table = false;
  double sim_time_s = 0.0;
};

struct StepResult {
  JointState joints;
  int control_step = 0;  // steps taken in this episode, including this one
  int steps_remaining = 0;
};

// Ground truth for one object.
struct ObjectState {
  int id = 0;  // object index + 1, also its instance id
  ObjectClass object_class = ObjectClass::kUnknown;
  std::string class_name;
  Eigen::Isometry3d X_BO = Eigen::Isometry3d::Identity();  // object frame O in B
  Eigen::Vector3d p_BCm = Eigen::Vector3d::Zero();         // centre of mass in B
  Eigen::Vector3d v_BCm = Eigen::Vector3d::Zero();         // m/s
  bool touching_left_finger = false;
  bool touching_right_finger = false;
  bool touching_table = false;
  bool held = false;      // both fingers in contact and not touching the table
  bool was_held = false;  // held at the end of some earlier control step of this episode
  // Lost while held: it was held, and neither pad touches it any more after a control step
  // whose gripper command was not kOpen (slipped, knocked out, fell).
  bool dropped = false;
  // Let go on purpose: held, then no longer held after a step that opened the gripper.
  bool released = false;
  // Off the table: below its surface, outside its edge, or more than kMaxHeightAboveTable_m
  // above it.
  bool off_table = false;
  double lift_m = 0.0;  // centre-of-mass height above its height at episode start
};

struct GroundTruth {
  std::vector<ObjectState> objects;
  std::vector<Zone> zones;
  int held_object_id = 0;    // 0 if none
  int target_object_id = 0;  // first object of the target class, 0 if none named
  int control_step = 0;
  int step_budget = 0;
  JointState joints;
};

// Placement of one object relative to the zones. Footprint = the object's geoms projected on
// the table plane; IoU computed on a 0.5 mm grid.
struct PlacementScore {
  int object_id = 0;
  Category category = Category::kUnknown;  // of the object's class
  std::array<double, 3> zone_iou{};        // toys, blocks, tools
  double correct_zone_iou = 0.0;
  Eigen::Vector2d footprint_center_B = Eigen::Vector2d::Zero();
  double footprint_area_m2 = 0.0;
  bool removed = false;  // off the table (on the floor)
  bool held = false;
  // Footprint centre inside the zone of its category, on the table, not held.
  bool placed_in_correct_zone = false;
};

// An object this far above the table is off it (nothing the arm lifts gets near).
inline constexpr double kMaxHeightAboveTable_m = 1.0;

// Stall torque of each joint's servo(s), N·m, at the WidowX's 12 V supply: XM430-W350
// 4.1 N·m (ROBOTIS e-Manual, XM430-W350 specifications: 4.1 N·m at 12.0 V, 2.3 A) on waist,
// forearm_roll and wrist_angle; two of them on shoulder and elbow (a shadow servo each,
// shared/reference/widowx250s.md); XL430-W250 1.5 N·m (e-Manual, XL430-W250: 1.5 N·m at
// 12.0 V, 1.4 A) on wrist_rotate.
double StallTorque_n_m(int joint);

// How the simulated arm's servos meet resistance.
enum class ArmModel {
  // Torque-limited position servos: contacts load the joints, and a joint whose load would
  // exceed its stall torque stops (the default).
  kServoLimited = 0,
  // Ideal kinematic joints with unlimited torque (the model before issue 12), kept for the
  // bench's before/after comparison and for tests that need it.
  kUnlimited = 1,
};

struct WorldOptions {
  ArmModel arm_model = ArmModel::kServoLimited;
};

// The scene Reset builds for a request without explicit objects: the classes (class_names,
// or num_objects distinct seeded random classes) at seeded random poses in the spawn area.
// Uniform rejection sampling with a 6 mm gap between footprints first (most scenes);
// when that finds no room, a seeded shuffled 4 mm x 15 degree grid of candidates with the gap
// shrinking to 3 mm and then 1 mm, then also the reachable strip beyond the spawn area (to
// x 0.54 m), then that grid column by column from the robot outward (PHYSICS.md). Objects
// keep clear of the robot at its sleep pose.
// Deterministic for a seed. INVALID_ARGUMENT for bad class names or counts;
// RESOURCE_EXHAUSTED if even the densest pass finds no room (measured: never for up to 10
// of the 15 classes, tests/simulator).
absl::StatusOr<std::vector<ObjectSpec>> GenerateLayout(const ResetRequest& request);

// The cell the world is built from (services/common/cell): table, spawn area, zones, pads,
// squeeze, camera mount and contact parameters.
using cell::TableLayout;
const TableLayout& DefaultTableLayout();
// The three zones (toys, blocks, tools), within reach, clear of the spawn area.
std::vector<Zone> DefaultZones();

// The default calibrated overhead camera: a pinhole above the workspace looking down at
// (0.28, 0, 0), image right = base -y, tilted by tilt_rad about the camera's x axis toward
// the arm. INVALID_ARGUMENT naming the field for a size of 0 or > 4096 or a tilt outside
// [0, 10 degrees].
absl::StatusOr<CameraModel> DefaultCamera(int width_px, int height_px, double tilt_rad = 0.0);

class World {
 public:
  // An empty world (table and arm at the sleep pose, no objects). Reset before stepping.
  explicit World(WorldOptions options = {});
  ~World();
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  // Builds a new scene, settles it (objects come to rest, up to 3 s of simulated time, not
  // counted in the episode) and starts an episode: arm at the sleep pose, gripper open,
  // step count 0. Returns the objects' states. INVALID_ARGUMENT naming the field for unknown
  // class names, more than 10 objects, non-finite or off-table poses, explicit objects that
  // overlap each other or the robot (its base and the arm at the sleep pose), or an absent
  // target class. A generated scene always fits (GenerateLayout's documented search). On
  // error the previous scene is left untouched. Reset also clears a diverged scene.
  absl::StatusOr<std::vector<ObjectState>> Reset(const ResetRequest& request);

  // Advances one control step (100 physics steps of 2 ms): the joints track the goals within
  // their velocity and acceleration limits, the gripper follows its command.
  // INVALID_ARGUMENT naming the joint for non-finite or out-of-limit goals or a bad effort;
  // FAILED_PRECONDITION before the first Reset or once the episode's step budget is spent
  // (nothing changes then), and when a body's state becomes non-finite or implausible
  // (diverged(): the step stops there and every later call but Reset fails with it).
  absl::StatusOr<StepResult> StepControl(const ArmGoal& command);

  absl::StatusOr<GroundTruth> GetGroundTruth() const;

  // Why the scene diverged (control step, physics step and the body), or empty.
  const std::string& diverged() const;

  // Placement score of one object (NOT_FOUND for an unknown id), or all objects.
  absl::StatusOr<PlacementScore> ScorePlacement(int object_id) const;
  absl::StatusOr<std::vector<PlacementScore>> ScoreAllPlacements() const;

  // Teleports an object (test and scripted-setup aid; zero velocity). NOT_FOUND for an
  // unknown id, INVALID_ARGUMENT for a non-finite pose.
  absl::Status SetObjectPose(int object_id, const Eigen::Isometry3d& X_BO);

  // Everything visible, as renderer shapes in B (table, zones, arm, fingers, objects).
  // Rendering itself: RenderWorld in world_render.h (target clasp_simulator_view).
  std::vector<render::Shape> RenderShapes() const;

  // Simulated seconds since the episode started.
  double episode_time_s() const;

  // The episode's sensing draws (profile, seed, per-object friction, mass and colour, the
  // calibration error); the ideal profile's before the first Reset.
  const EpisodeSensing& sensing() const;

  // The camera as calibration reports it to perception: `true_camera` with the episode's
  // calibration error (the ideal profile: `true_camera` itself).
  CameraModel ReportedCamera(const CameraModel& true_camera) const;

  // Applies the episode's camera conditions (depth noise, quantisation and dropout, colour
  // noise, exposure and white balance) in place to a frame rendered by `true_camera`; each call
  // is a new frame with fresh noise (frames are numbered from the Reset, so an episode's
  // frames are reproducible). Does nothing under the ideal profile. INVALID_ARGUMENT naming
  // the field for a frame not of the camera's size (render::ApplySensorModel).
  absl::Status ApplySensing(const CameraModel& true_camera, render::RenderedFrame& frame);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Makes sure ODE is initialised and the calling thread has its ODE data (idempotent).
void EnsureOdeThreadData();

}  // namespace clasp::sim
