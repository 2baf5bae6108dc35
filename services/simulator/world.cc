#include "services/simulator/world.h"

#include <ode/ode.h>
#include <ode/threading_impl.h>

#include <algorithm>
#include <atomic>
#include <bitset>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <deque>
#include <limits>
#include <mutex>
#include <numbers>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"
#include "services/common/robot/kinematics.h"
#include "services/common/status_macros.h"
#include "services/simulator/placement_scoring.h"
#include "services/simulator/scene_layout.h"
#include "services/simulator/servo_model.h"
#include "spdlog/spdlog.h"

namespace clasp::sim {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kGravity = 9.81;
// The cell's facts the world is built from (services/common/cell/cell.h).
const cell::Cell& kCell = cell::DefaultCell();
const double kFriction = kCell.contact.friction_coefficient;
const double kPadThickness_m = kCell.gripper.pad.thickness_m;
const double kPadLength_m = kCell.gripper.pad.length_m;
const double kPadWidth_m = kCell.gripper.pad.width_m;
const double kMaxSqueezeForce_n = kCell.gripper.max_squeeze_force_n;
// Paper: damping 0.1 per second; ODE's damping scales velocity every step (PHYSICS.md).
const double kDampingPerStep = 1.0 - std::exp(-0.1 * kPhysicsDt_s);
constexpr int kMaxContactsPerPair = 8;
constexpr double kPadPatchRadius_m = 0.004;
// A contact of stiffness k and damping c per point in ODE's terms: ERP = hk / (hk + c),
// CFM = 1 / (hk + c).
double SpringErp(double k_n_m, double c_n_s_m) {
  return kPhysicsDt_s * k_n_m / (kPhysicsDt_s * k_n_m + c_n_s_m);
}
double SpringCfm(double k_n_m, double c_n_s_m) { return 1.0 / (kPhysicsDt_s * k_n_m + c_n_s_m); }
// Pad compliance (rubber pads; PHYSICS.md): k = 2e4 N/m, c = 20 N s/m per contact point.
const double kPadErp = SpringErp(kCell.contact.pad_stiffness_n_m, kCell.contact.pad_damping_n_s_m);
const double kPadCfm = SpringCfm(kCell.contact.pad_stiffness_n_m, kCell.contact.pad_damping_n_s_m);
constexpr double kFingerMass_kg = 0.03;
constexpr double kFingerCloseSpeed_m_s = 0.15;
constexpr double kFingerOpenSpeed_m_s = 0.3;
constexpr double kFingerOpenForce_n = 10.0;
constexpr double kBalanceKp_n_m = 2000.0;
constexpr double kBalanceKd_n_s_m = 40.0;
constexpr int kContactWindowSteps = 10;
constexpr int kMaxSettleSteps = 1500;
constexpr double kSleepLinear_m_s = 0.002;
constexpr double kSleepAngular_rad_s = 0.02;
constexpr int kSleepSteps = 50;
const double kTableThickness_m = kCell.table.thickness_m;
constexpr double kFloorZ_m = -0.75;
// The arm's links are stiff but not rigid (plastic covers, gear backlash): their contacts are
// springs of kCell.contact.link_stiffness_n_m per contact point (1e5: 1 mm deep is 100 N). A
// kinematic link pressed into the table (ODE makes no contact between the kinematic arm and
// the static table) meets this spring, so that the joints feel the table. A link pressing an
// object against the table is a soft contact of the same rate with the link damping (100
// N s/m, under critical damping for a 60 g object: 2 sqrt(k m) = 155 N s/m): a rigid one would
// ask the solver for an infinite force (the kinematic link does not yield inside the step)
// and fling the object (seed 7300141: a cylinder pressed by the gripper spun to 3130 rad/s).
const double kLinkStiffness_n_m = kCell.contact.link_stiffness_n_m;
const double kLinkErp =
    SpringErp(kCell.contact.link_stiffness_n_m, kCell.contact.link_damping_n_s_m);
const double kLinkCfm =
    SpringCfm(kCell.contact.link_stiffness_n_m, kCell.contact.link_damping_n_s_m);
// An overloaded servo yields by (load - stall torque) / this per physics step (then its load
// falls back to the stall torque). Stiffer than the contacts it yields to, seen from the
// joints (a 1e5 N/m contact 0.4 m out is 1.6e4 N·m/rad), so that yielding converges
// without oscillating; not a servo datasheet figure.
constexpr double kBackDriveStiffness_n_m_rad = 1e5;
// A servo stalls on its load as its rotor feels it: the contact load low-passed with this
// time constant. A rigid touch resolves in one 2 ms physics step as a force spike (it scales
// with 1/dt) that a geared servo's rotor inertia integrates away; a sustained press stalls
// it 20 ms later. Not a datasheet figure: ten physics steps.
constexpr double kServoLoadTau_s = 0.02;
// Divergence: a body outside this box around the table, or faster than these speeds, is no
// longer physics (a dropped object reaches 3.8 m/s at the floor; the arm moves < 2 m/s).
constexpr double kDivergenceMargin_m = 1.0;
constexpr double kDivergenceSpeed_m_s = 10.0;
constexpr double kDivergenceSpin_rad_s = 300.0;

// ODE's own messages (e.g. "LCP internal error, s <= 0" from the Dantzig solver, which then
// carries on) go to the service log, at most one line a second with a count of the others.
void OdeMessage(int errnum, const char* msg, va_list ap) {
  static std::atomic<long> suppressed{0};
  static std::atomic<std::int64_t> last_ns{0};
  const std::int64_t now = absl::GetCurrentTimeNanos();
  std::int64_t last = last_ns.load();
  if (now - last < 1000000000LL || !last_ns.compare_exchange_strong(last, now)) {
    suppressed.fetch_add(1);
    return;
  }
  char text[512];
  std::vsnprintf(text, sizeof(text), msg, ap);
  spdlog::warn("ODE message {}: {} ({} more since the last one)", errnum, text,
               suppressed.exchange(0));
}

void EnsureOdeInit() {
  static std::once_flag once;
  std::call_once(once, [] {
    dInitODE2(0);
    dSetMessageHandler(&OdeMessage);
  });
}

Eigen::Isometry3d PoseOf(const dReal* pos, const dReal* rot) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(pos[0], pos[1], pos[2]);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) X.linear()(r, c) = rot[r * 4 + c];
  return X;
}

void ToOde(const Eigen::Matrix3d& R, dMatrix3 out) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out[r * 4 + c] = R(r, c);
    out[r * 4 + 3] = 0;
  }
}

Eigen::Isometry3d BodyPose(dBodyID b) { return PoseOf(dBodyGetPosition(b), dBodyGetRotation(b)); }
Eigen::Isometry3d GeomPose(dGeomID g) { return PoseOf(dGeomGetPosition(g), dGeomGetRotation(g)); }

void SetBodyPose(dBodyID b, const Eigen::Isometry3d& X) {
  dBodySetPosition(b, X.translation().x(), X.translation().y(), X.translation().z());
  dMatrix3 R;
  ToOde(X.linear(), R);
  dBodySetRotation(b, R);
}

Eigen::Isometry3d Translation(const Eigen::Vector3d& p) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = p;
  return X;
}

Eigen::Isometry3d PlanarPose(double x, double y, double z, double yaw) {
  Eigen::Isometry3d X = Translation(Eigen::Vector3d(x, y, z));
  X.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return X;
}

// What a geom is, for the contact filter and the ground truth.
struct GeomInfo {
  enum Kind { kTable, kFloor, kArm, kFingerLeft, kFingerRight, kObject } kind = kTable;
  int object = -1;
  ArmLink link = ArmLink::kBase;  // kArm, kFingerLeft, kFingerRight
};

// Contact bookkeeping: the other body of an arm contact as an index (table, floor, objects).
constexpr int kOtherTable = 0;
constexpr int kOtherFloor = 1;
constexpr int kNumOthers = 2 + kMaxObjects;
using TouchSet = std::array<std::bitset<kNumOthers>, kNumArmLinks>;

// One contact joint that touches the arm, read back after the step (ODE fills `fb`).
struct ArmContactJoint {
  dJointFeedback fb{};
  ArmLink link = ArmLink::kBase;
  int other = kOtherTable;
  // The arm part is the joint's first body (ODE's f1/t1), else its second; the base has no
  // body: its force is minus the force on the other body.
  bool arm_is_body1 = false;
  Eigen::Vector3d p_BC = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal_on_arm = Eigen::Vector3d::Zero();
};

// A kinematic link pressed into the table: the spring force on the link.
struct TablePress {
  int joint = 0;  // the link's joint index
  Eigen::Vector3d p_BC = Eigen::Vector3d::Zero();
  Eigen::Vector3d f_B = Eigen::Vector3d::Zero();
};

struct ContactAggregate {
  double max_force_n = -1.0;  // < 0: no contact this control step
  Eigen::Vector3d p_BC = Eigen::Vector3d::Zero();
};

// Geometry to render for one geom.
struct VisualGeom {
  dGeomID geom = nullptr;
  PartSpec spec;  // shape (kind, sizes, vertices, faces) and colour
  int instance_id = 0;
};

struct ConvexData {
  std::vector<dReal> points;
  std::vector<dTriIndex> indices;
  dTriMeshDataID data = nullptr;
};

// Debian's ODE is built without ODE_EXT_mt_collisions: the trimesh colliders share global
// caches, so collision detection of all worlds is serialised by this mutex (the solver step,
// the bulk of the time, runs in parallel).
std::mutex& CollisionMutex() {
  static std::mutex* const mu = new std::mutex();
  return *mu;
}

struct SimObject {
  ObjectClass object_class = ObjectClass::kUnknown;
  const ObjectModel* model = nullptr;
  dBodyID body = nullptr;
  Eigen::Isometry3d X_BodyO = Eigen::Isometry3d::Identity();  // O in the body (COM) frame
  double start_cm_z = 0.0;
  // Physics steps (within the contact window) in which each contact was seen.
  int touch_left = 0, touch_right = 0, touch_table = 0;
  bool held = false;
  bool was_held = false;
  bool gripped = false;  // both pads touched it in the last contact window
  bool released = false;
  bool dropped = false;
  int slow_steps = 0;
  std::vector<dGeomID> geoms;
  double friction = kFriction;  // Coulomb mu of its surfaces (sensing.h ObjectVariation)
};

// All ODE state of one scene. Built fresh by each Reset.
class Sim {
 public:
  explicit Sim(WorldOptions options = {});
  ~Sim();
  Sim(const Sim&) = delete;
  Sim& operator=(const Sim&) = delete;

  void AddObject(ObjectClass c, const Eigen::Isometry3d& X_BO,
                 const ObjectVariation* variation = nullptr);
  void PhysicsStep();
  // Steps until the objects rest (or the cap); the arm holds still.
  void Settle();
  void SetGoal(const robot::JointVector& goal, const GripperCommand& gripper, bool guarded);
  // Some object geom of `index` intersects the robot (base, links, pads).
  bool TouchesRobot(int index) const;
  // Axis-aligned boxes (in B) around the robot's geoms at the sleep pose.
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> RobotBounds() const;
  // Non-empty once a body's state is non-finite or implausible (which body, where).
  const std::string& diverged() const { return diverged_; }
  JointState State() const;
  ObjectState ObjectStateOf(int index) const;
  void EndControlStep();  // updates held / was_held
  std::vector<render::Shape> Shapes() const;
  Eigen::Isometry3d ObjectPose(int index) const {
    return BodyPose(objects_[index].body) * objects_[index].X_BodyO;
  }
  void SetObjectPose(int index, const Eigen::Isometry3d& X_BO);
  int num_objects() const { return static_cast<int>(objects_.size()); }
  const SimObject& object(int i) const { return objects_[i]; }
  double time_s() const { return time_s_; }
  void ResetEpisodeClock() {
    time_s_ = 0.0;
    for (auto& o : objects_) {
      o.start_cm_z = dBodyGetPosition(o.body)[2];
      o.was_held = false;
      o.held = false;
      o.gripped = false;
      o.released = false;
      o.dropped = false;
    }
  }

 private:
  static void NearCallback(void* data, dGeomID a, dGeomID b);
  void Collide(dGeomID a, dGeomID b);
  // Coulomb mu of a contact: an object's own (sensing.h) against the table, a pad or a link;
  // the geometric mean of two objects' (the usual combination rule, e.g. Bullet's and
  // Gazebo's); kFriction between anything else.
  double ContactFriction(const GeomInfo* a, const GeomInfo* b) const {
    const double mu_a = a->kind == GeomInfo::kObject ? objects_[a->object].friction : kFriction;
    const double mu_b = b->kind == GeomInfo::kObject ? objects_[b->object].friction : kFriction;
    if (mu_a == mu_b) return mu_a;
    if (a->kind == GeomInfo::kObject && b->kind == GeomInfo::kObject) return std::sqrt(mu_a * mu_b);
    return a->kind == GeomInfo::kObject ? mu_a : mu_b;
  }
  GeomInfo* NewInfo(GeomInfo::Kind kind, int object = -1, ArmLink link = ArmLink::kBase) {
    infos_.push_back(GeomInfo{kind, object, link});
    return &infos_.back();
  }
  dGeomID MakeGeom(const PartSpec& part);
  // Poses the links at q with the velocities that carry them to q_next in one physics step;
  // returns the link poses at q_next.
  robot::LinkPoses UpdateArmBodies(const robot::JointVector& q, const robot::JointVector& q_next);
  void BuildArm();
  void NoteContact(ArmLink link, int other, double force_n, const Eigen::Vector3d& p_BC);
  // Joint load torques from this physics step's contact feedback and table presses (links at
  // q_next).
  robot::JointVector JointLoads(const robot::LinkPoses& poses) const;
  void CheckDivergence();

  dWorldID world_ = nullptr;
  // Each world steps with its own (single-threaded) threading implementation: ODE's default
  // one is a process-wide object, and two worlds stepped on two threads corrupt it.
  dThreadingImplementationID threading_ = nullptr;
  dSpaceID space_ = nullptr;
  dJointGroupID contacts_ = nullptr;
  std::deque<GeomInfo> infos_;
  std::deque<ConvexData> convex_;
  std::vector<VisualGeom> visuals_;
  std::vector<SimObject> objects_;
  std::array<dBodyID, robot::kNumArmJoints> links_{};
  std::array<dBodyID, 2> fingers_{};
  std::array<dJointID, 2> sliders_{};
  double pad_centre_x_ = 0.0;  // pad centre along the gripper link's x
  robot::JointVector q_ = robot::Wx250s().sleep_pose_rad;
  robot::JointVector v_ = robot::JointVector::Zero();
  robot::JointVector goal_ = robot::Wx250s().sleep_pose_rad;
  GripperCommand gripper_{GripperCommand::Mode::kOpen, 1.0};
  double squeeze_force_n_ = 0.0;
  double time_s_ = 0.0;
  int step_in_control_ = 0;

  const WorldOptions options_;
  std::vector<dGeomID> arm_geoms_;  // base, link boxes and pads
  // This physics step's arm contact joints and table presses (stable addresses: ODE writes
  // the feedback during dWorldStep).
  std::deque<ArmContactJoint> arm_joints_;
  std::vector<TablePress> table_presses_;
  // Load torques of the last physics step, and as the servos feel them (low-passed over
  // kServoLoadTau_s; they react to it in the next step).
  robot::JointVector load_n_m_ = robot::JointVector::Zero();
  robot::JointVector servo_load_n_m_ = robot::JointVector::Zero();
  robot::JointVector effort_sum_n_m_ = robot::JointVector::Zero();
  int effort_samples_ = 0;
  std::array<bool, robot::kNumArmJoints> stalled_{};
  std::array<std::array<ContactAggregate, kNumOthers>, kNumArmLinks> arm_contacts_{};
  TouchSet touching_now_{};       // this physics step
  TouchSet touching_at_start_{};  // the last physics step of the previous control step
  bool guarded_ = false;          // this control step's stop_on_contact
  bool contact_stop_ = false;
  std::string diverged_;
};

Sim::Sim(WorldOptions options) : options_(options) {
  EnsureOdeThreadData();
  world_ = dWorldCreate();
  threading_ = dThreadingAllocateSelfThreadedImplementation();
  dWorldSetStepThreadingImplementation(world_, dThreadingImplementationGetFunctions(threading_),
                                       threading_);
  space_ = dSimpleSpaceCreate(nullptr);
  contacts_ = dJointGroupCreate(0);
  dWorldSetGravity(world_, 0, 0, -kGravity);
  dWorldSetERP(world_, 0.2);
  dWorldSetCFM(world_, 1e-9);
  dWorldSetLinearDamping(world_, kDampingPerStep);
  dWorldSetAngularDamping(world_, kDampingPerStep);
  dWorldSetContactSurfaceLayer(world_, 0.0002);
  dWorldSetContactMaxCorrectingVel(world_, 0.5);
  dWorldSetAutoDisableFlag(world_, 1);
  dWorldSetAutoDisableLinearThreshold(world_, 0.002);
  dWorldSetAutoDisableAngularThreshold(world_, 0.02);
  dWorldSetAutoDisableSteps(world_, 50);
  dWorldSetAutoDisableTime(world_, 0);

  // Table: a static box whose top is z = 0; a floor plane below catches fallen objects.
  const TableLayout& t = DefaultTableLayout();
  const Eigen::Vector2d size = t.table_max - t.table_min;
  const Eigen::Vector2d centre = 0.5 * (t.table_max + t.table_min);
  dGeomID table = dCreateBox(space_, size.x(), size.y(), kTableThickness_m);
  dGeomSetPosition(table, centre.x(), centre.y(), -kTableThickness_m / 2);
  dGeomSetData(table, NewInfo(GeomInfo::kTable));
  PartSpec table_visual;
  table_visual.kind = GeomKind::kBox;
  table_visual.box_size_m = Eigen::Vector3d(size.x(), size.y(), kTableThickness_m);
  table_visual.rgb = cv::Vec3b{185, 160, 125};
  visuals_.push_back({table, table_visual, kInstanceTable});
  dGeomID floor = dCreatePlane(space_, 0, 0, 1, kFloorZ_m);
  dGeomSetData(floor, NewInfo(GeomInfo::kFloor));
  BuildArm();
}

Sim::~Sim() {
  EnsureOdeThreadData();
  dJointGroupDestroy(contacts_);
  dSpaceDestroy(space_);  // destroys the geoms too
  for (ConvexData& d : convex_) dGeomTriMeshDataDestroy(d.data);
  dWorldSetStepThreadingImplementation(world_, nullptr, nullptr);
  dWorldDestroy(world_);
  dThreadingFreeImplementation(threading_);
}

dGeomID Sim::MakeGeom(const PartSpec& part) {
  switch (part.kind) {
    case GeomKind::kBox:
      return dCreateBox(space_, part.box_size_m.x(), part.box_size_m.y(), part.box_size_m.z());
    case GeomKind::kSphere:
      return dCreateSphere(space_, part.radius_m);
    case GeomKind::kCylinder:
      return dCreateCylinder(space_, part.radius_m, part.length_m);
    case GeomKind::kCapsule:
      return dCreateCapsule(space_, part.radius_m, part.length_m);
    case GeomKind::kConvex: {
      // Convex hulls collide as triangle meshes: ODE 0.16's convex-box collider lets a hull
      // resting on the table spin (PHYSICS.md); OPCODE's trimesh-box contacts are stable.
      ConvexData& d = convex_.emplace_back();
      for (const auto& v : part.vertices_m) d.points.insert(d.points.end(), {v.x(), v.y(), v.z()});
      for (const auto& f : part.faces) {
        for (size_t i = 1; i + 1 < f.size(); ++i) {
          d.indices.insert(d.indices.end(),
                           {static_cast<dTriIndex>(f[0]), static_cast<dTriIndex>(f[i]),
                            static_cast<dTriIndex>(f[i + 1])});
        }
      }
      d.data = dGeomTriMeshDataCreate();
      dGeomTriMeshDataBuildDouble(d.data, d.points.data(), 3 * sizeof(dReal),
                                  static_cast<int>(part.vertices_m.size()), d.indices.data(),
                                  static_cast<int>(d.indices.size()), 3 * sizeof(dTriIndex));
      return dCreateTriMesh(space_, d.data, nullptr, nullptr, nullptr);
    }
  }
  return nullptr;
}

// A link's collision box in the link frame: size, centre, rotation about y.
struct LinkBox {
  int link;
  Eigen::Vector3d size;
  Eigen::Vector3d centre;
  double pitch;
};

// The arm's links as boxes, from the arm's joint offsets and the cell's gripper.
std::vector<LinkBox> ArmLinkBoxes(const robot::ArmDescription& arm) {
  const Eigen::Vector3d upper = arm.joints[robot::kElbow].origin_m;
  const double upper_len = upper.norm();
  const double fore1 = arm.joints[robot::kForearmRoll].origin_m.x();
  const double fore2 = arm.joints[robot::kWristAngle].origin_m.x();
  const double wrist = arm.joints[robot::kWristRotate].origin_m.x();
  // Palm up to ee_arm (0.043 m from wrist_rotate); the pads hang below it.
  const cell::PalmGeometry& palm = kCell.gripper.palm;
  const double palm_len = arm.wrist_to_fingertip_m - kPadLength_m - palm.gap_above_pads_m;
  return {
      {robot::kWaist, {0.09, 0.09, 0.035}, {0, 0, 0.018}, 0.0},
      {robot::kShoulder, {0.035, 0.045, upper_len}, upper / 2, std::atan2(upper.x(), upper.z())},
      {robot::kElbow, {fore1, 0.04, 0.035}, {fore1 / 2, 0, 0}, 0.0},
      {robot::kForearmRoll, {fore2, 0.035, 0.03}, {fore2 / 2, 0, 0}, 0.0},
      {robot::kWristAngle, {wrist, 0.035, 0.035}, {wrist / 2, 0, 0}, 0.0},
      {robot::kWristRotate, {palm_len, palm.span_m, palm.thickness_m}, {palm_len / 2, 0, 0}, 0.0},
  };
}

void Sim::BuildArm() {
  const robot::ArmDescription& arm = robot::Wx250s();
  // Static base column (instance 100).
  PartSpec base;
  base.kind = GeomKind::kBox;
  base.box_size_m = Eigen::Vector3d(0.12, 0.12, 0.072);
  base.rgb = cv::Vec3b{40, 40, 45};
  dGeomID base_geom = MakeGeom(base);
  dGeomSetPosition(base_geom, 0, 0, 0.036);
  dGeomSetData(base_geom, NewInfo(GeomInfo::kArm, -1, ArmLink::kBase));
  visuals_.push_back({base_geom, base, kInstanceArmBase});
  arm_geoms_.push_back(base_geom);

  pad_centre_x_ = arm.wrist_to_fingertip_m - kPadLength_m / 2;
  const std::vector<LinkBox> boxes = ArmLinkBoxes(arm);
  const robot::LinkPoses poses = robot::ForwardKinematics(q_);
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    links_[i] = dBodyCreate(world_);
    SetBodyPose(links_[i], poses.X_BL[i]);
    dBodySetKinematic(links_[i]);
  }
  for (const LinkBox& lb : boxes) {
    PartSpec spec;
    spec.kind = GeomKind::kBox;
    spec.box_size_m = lb.size;
    spec.rgb = cv::Vec3b{30, 30, 35};
    dGeomID g = MakeGeom(spec);
    dGeomSetBody(g, links_[lb.link]);
    dGeomSetOffsetPosition(g, lb.centre.x(), lb.centre.y(), lb.centre.z());
    dMatrix3 R;
    ToOde(Eigen::AngleAxisd(lb.pitch, Eigen::Vector3d::UnitY()).toRotationMatrix(), R);
    dGeomSetOffsetRotation(g, R);
    dGeomSetData(g, NewInfo(GeomInfo::kArm, -1, static_cast<ArmLink>(lb.link + 1)));
    visuals_.push_back({g, spec, kInstanceArmBase + 1 + lb.link});
    arm_geoms_.push_back(g);
  }

  // Fingers: dynamic pads on slider joints along the gripper's y axis, created open.
  const Eigen::Isometry3d& X_BG = poses.X_BL[robot::kWristRotate];
  const double s_open = arm.gripper.finger_max_m;
  for (int k = 0; k < 2; ++k) {
    const double side = k == 0 ? 1.0 : -1.0;
    fingers_[k] = dBodyCreate(world_);
    Eigen::Isometry3d X_GFinger = Translation(Eigen::Vector3d(pad_centre_x_, side * s_open, 0));
    SetBodyPose(fingers_[k], X_BG * X_GFinger);
    dMass m;
    dMassSetBoxTotal(&m, kFingerMass_kg, kPadLength_m, kPadThickness_m, kPadWidth_m);
    dBodySetMass(fingers_[k], &m);
    dBodySetAutoDisableFlag(fingers_[k], 0);
    dBodySetGravityMode(fingers_[k], 0);  // carried by the gripper; gravity is irrelevant
    PartSpec pad;
    pad.kind = GeomKind::kBox;
    pad.box_size_m = Eigen::Vector3d(kPadLength_m, kPadThickness_m, kPadWidth_m);
    pad.rgb = cv::Vec3b{70, 70, 80};
    dGeomID g = MakeGeom(pad);
    dGeomSetBody(g, fingers_[k]);
    dGeomSetData(g, NewInfo(k == 0 ? GeomInfo::kFingerLeft : GeomInfo::kFingerRight, -1,
                            k == 0 ? ArmLink::kFingerLeft : ArmLink::kFingerRight));
    visuals_.push_back({g, pad, k == 0 ? kInstanceFingerLeft : kInstanceFingerRight});
    arm_geoms_.push_back(g);
    sliders_[k] = dJointCreateSlider(world_, nullptr);
    dJointAttach(sliders_[k], fingers_[k], links_[robot::kWristRotate]);
    const Eigen::Vector3d axis = side * X_BG.linear().col(1);
    dJointSetSliderAxis(sliders_[k], axis.x(), axis.y(), axis.z());
    // Slider position 0 = open; negative closes.
    dJointSetSliderParam(sliders_[k], dParamLoStop, arm.gripper.finger_min_m - s_open);
    dJointSetSliderParam(sliders_[k], dParamHiStop, 0.0);
    dJointSetSliderParam(sliders_[k], dParamStopERP, 0.2);
  }
}

void Sim::AddObject(ObjectClass c, const Eigen::Isometry3d& X_BO,
                    const ObjectVariation* variation) {
  const ObjectModel& model = CatalogModel(c);
  SimObject obj;
  if (variation != nullptr) obj.friction = variation->friction;
  obj.object_class = c;
  obj.model = &model;
  obj.body = dBodyCreate(world_);
  // Composite mass in O, then the body frame is O shifted to the centre of mass.
  dMass total;
  dMassSetZero(&total);
  for (const PartSpec& part : model.parts) {
    dMass pm;
    Eigen::Vector3d local_centre = Eigen::Vector3d::Zero();
    switch (part.kind) {
      case GeomKind::kBox:
        dMassSetBoxTotal(&pm, part.mass_kg, part.box_size_m.x(), part.box_size_m.y(),
                         part.box_size_m.z());
        break;
      case GeomKind::kSphere:
        dMassSetSphereTotal(&pm, part.mass_kg, part.radius_m);
        break;
      case GeomKind::kCylinder:
        dMassSetCylinderTotal(&pm, part.mass_kg, 3, part.radius_m, part.length_m);
        break;
      case GeomKind::kCapsule:
        dMassSetCapsuleTotal(&pm, part.mass_kg, 3, part.radius_m, part.length_m);
        break;
      case GeomKind::kConvex: {
        // Inertia of the hull's bounding box about the vertex centroid (an approximation).
        Eigen::Vector3d lo = part.vertices_m[0], hi = part.vertices_m[0];
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (const auto& v : part.vertices_m) {
          lo = lo.cwiseMin(v);
          hi = hi.cwiseMax(v);
          mean += v;
        }
        mean /= static_cast<double>(part.vertices_m.size());
        const Eigen::Vector3d ext = hi - lo;
        dMassSetBoxTotal(&pm, part.mass_kg, ext.x(), ext.y(), ext.z());
        local_centre = mean;
        break;
      }
    }
    const Eigen::Vector3d c_O = part.X_OP * local_centre;
    dMatrix3 R;
    ToOde(part.X_OP.linear(), R);
    dMassRotate(&pm, R);
    dMassTranslate(&pm, c_O.x(), c_O.y(), c_O.z());
    dMassAdd(&total, &pm);
  }
  // A varied mass scales the inertia with it (same shape, denser or lighter fill).
  if (variation != nullptr && variation->mass_scale != 1.0) {
    dMassAdjust(&total, total.mass * variation->mass_scale);
  }
  const Eigen::Vector3d p_OCm(total.c[0], total.c[1], total.c[2]);
  dMassTranslate(&total, -p_OCm.x(), -p_OCm.y(), -p_OCm.z());
  dBodySetMass(obj.body, &total);
  obj.X_BodyO = Translation(-p_OCm);
  SetBodyPose(obj.body, X_BO * Translation(p_OCm));
  const int index = static_cast<int>(objects_.size());
  for (size_t p = 0; p < model.parts.size(); ++p) {
    const PartSpec& part = model.parts[p];
    dGeomID g = MakeGeom(part);
    dGeomSetBody(g, obj.body);
    const Eigen::Isometry3d X_BodyP = obj.X_BodyO * part.X_OP;
    dGeomSetOffsetPosition(g, X_BodyP.translation().x(), X_BodyP.translation().y(),
                           X_BodyP.translation().z());
    dMatrix3 R;
    ToOde(X_BodyP.linear(), R);
    dGeomSetOffsetRotation(g, R);
    dGeomSetData(g, NewInfo(GeomInfo::kObject, index));
    visuals_.push_back({g, part, index + 1});
    if (variation != nullptr && p < variation->part_rgb.size()) {
      visuals_.back().spec.rgb = variation->part_rgb[p];
    }
    obj.geoms.push_back(g);
  }
  objects_.push_back(obj);
}

void Sim::SetObjectPose(int index, const Eigen::Isometry3d& X_BO) {
  SimObject& o = objects_[index];
  SetBodyPose(o.body, X_BO * o.X_BodyO.inverse());
  dBodySetLinearVel(o.body, 0, 0, 0);
  dBodySetAngularVel(o.body, 0, 0, 0);
  dBodyEnable(o.body);
}

void Sim::NearCallback(void* data, dGeomID a, dGeomID b) { static_cast<Sim*>(data)->Collide(a, b); }

// The contact-bookkeeping index of a geom that is not part of the arm.
int OtherIndex(const GeomInfo* info) {
  switch (info->kind) {
    case GeomInfo::kFloor:
      return kOtherFloor;
    case GeomInfo::kObject:
      return 2 + info->object;
    default:
      return kOtherTable;
  }
}

bool IsArm(const GeomInfo* i) {
  return i->kind == GeomInfo::kArm || i->kind == GeomInfo::kFingerLeft ||
         i->kind == GeomInfo::kFingerRight;
}

void Sim::NoteContact(ArmLink link, int other, double force_n, const Eigen::Vector3d& p_BC) {
  touching_now_[static_cast<int>(link)].set(other);
  ContactAggregate& agg = arm_contacts_[static_cast<int>(link)][other];
  if (force_n > agg.max_force_n) {
    agg.max_force_n = force_n;
    agg.p_BC = p_BC;
  }
}

void Sim::Collide(dGeomID a, dGeomID b) {
  const dBodyID ba = dGeomGetBody(a);
  const dBodyID bb = dGeomGetBody(b);
  if (ba != nullptr && ba == bb) return;
  const bool dyn_a = ba != nullptr && !dBodyIsKinematic(ba);
  const bool dyn_b = bb != nullptr && !dBodyIsKinematic(bb);
  const auto* ia = static_cast<const GeomInfo*>(dGeomGetData(a));
  const auto* ib = static_cast<const GeomInfo*>(dGeomGetData(b));
  if (!dyn_a && !dyn_b) {
    // ODE makes no contact between the kinematic arm and the static table. A link pressed
    // into the table meets a stiff spring instead (kLinkStiffness_n_m), which loads the
    // joints; the link itself is not pushed back (its servos stall, see PhysicsStep).
    const bool link_a = ba != nullptr && ia->kind == GeomInfo::kArm;
    const bool link_b = bb != nullptr && ib->kind == GeomInfo::kArm;
    const bool table_a = ia->kind == GeomInfo::kTable, table_b = ib->kind == GeomInfo::kTable;
    if (!((link_a && table_b) || (link_b && table_a))) return;
    dContactGeom g[4];
    const int n = dCollide(a, b, 4, &g[0], sizeof(dContactGeom));
    const GeomInfo* link = link_a ? ia : ib;
    for (int i = 0; i < n; ++i) {
      // ODE's normal pushes the first geom out of the second.
      const Eigen::Vector3d normal(g[i].normal[0], g[i].normal[1], g[i].normal[2]);
      const Eigen::Vector3d f_B = (link_a ? 1.0 : -1.0) * kLinkStiffness_n_m * g[i].depth * normal;
      const Eigen::Vector3d p(g[i].pos[0], g[i].pos[1], g[i].pos[2]);
      table_presses_.push_back({static_cast<int>(link->link) - 1, p, f_B});
      NoteContact(link->link, kOtherTable, f_B.norm(), p);
    }
    return;
  }
  if (IsArm(ia) && IsArm(ib)) return;
  // Disabled (resting) bodies are skipped by the solver: contacts with two disabled bodies
  // need nothing; a disabled body touched by anything else wakes up.
  if ((ba == nullptr || !dBodyIsEnabled(ba)) && (bb == nullptr || !dBodyIsEnabled(bb))) return;

  const bool pad = ia->kind == GeomInfo::kFingerLeft || ia->kind == GeomInfo::kFingerRight ||
                   ib->kind == GeomInfo::kFingerLeft || ib->kind == GeomInfo::kFingerRight;
  // Three well-spread points support a pad face fully; more only grow the LCP (its cost
  // grows with the cube of the rows). ODE's box-box culls to the best spread points.
  dContact raw[kMaxContactsPerPair];
  const int max_contacts = pad ? 3 : kMaxContactsPerPair;
  const int n = dCollide(a, b, max_contacts, &raw[0].geom, sizeof(dContact));
  if (n == 0) return;
  if (ba != nullptr && dyn_a) dBodyEnable(ba);
  if (bb != nullptr && dyn_b) dBodyEnable(bb);

  // A finger pad deforms into a small patch: a single contact point (sphere, capsule) is
  // spread over three points on a circle of radius kPadPatchRadius_m so that the pad resists
  // twisting about the grasp axis (soft-finger model; ODE's point contacts carry no torsional
  // friction). Two or more points already resist it.
  std::vector<dContactGeom> points;
  for (int i = 0; i < n; ++i) {
    if (pad && n == 1) {
      const Eigen::Vector3d normal(raw[i].geom.normal[0], raw[i].geom.normal[1],
                                   raw[i].geom.normal[2]);
      const Eigen::Vector3d t1 = normal.unitOrthogonal();
      const Eigen::Vector3d t2 = normal.cross(t1);
      for (int k = 0; k < 3; ++k) {
        const double angle = 2.0 * std::numbers::pi * k / 3.0;
        const Eigen::Vector3d offset =
            kPadPatchRadius_m * (std::cos(angle) * t1 + std::sin(angle) * t2);
        dContactGeom g = raw[i].geom;
        for (int j = 0; j < 3; ++j) g.pos[j] += offset[j];
        points.push_back(g);
      }
    } else {
      points.push_back(raw[i].geom);
    }
  }
  // The arm's side of the contact, if any (the other side is an object, the table or floor).
  const bool arm_a = IsArm(ia), arm_b = IsArm(ib);
  for (const dContactGeom& g : points) {
    dContact c{};
    c.geom = g;
    c.surface.mode = dContactApprox1;
    if (pad) {
      // Rubber pads: compliant contact (stiffness and damping per contact point, PHYSICS.md).
      c.surface.mode |= dContactSoftERP | dContactSoftCFM;
      c.surface.soft_erp = kPadErp;
      c.surface.soft_cfm = kPadCfm;
    } else if (ia->kind == GeomInfo::kArm || ib->kind == GeomInfo::kArm) {
      c.surface.mode |= dContactSoftERP | dContactSoftCFM;
      c.surface.soft_erp = kLinkErp;
      c.surface.soft_cfm = kLinkCfm;
    }
    c.surface.mu = ContactFriction(ia, ib);
    c.surface.bounce = 0.0;
    dJointID j = dJointCreateContact(world_, contacts_, &c);
    dJointAttach(j, ba, bb);
    if (arm_a || arm_b) {
      // ODE moves a null first body to second place: f1 belongs to the first non-null body.
      ArmContactJoint& acj = arm_joints_.emplace_back();
      const GeomInfo* arm = arm_a ? ia : ib;
      acj.link = arm->link;
      acj.other = OtherIndex(arm_a ? ib : ia);
      const dBodyID arm_body = arm_a ? ba : bb;
      const dBodyID first = ba != nullptr ? ba : bb;
      acj.arm_is_body1 = arm_body != nullptr && arm_body == first;
      acj.p_BC = Eigen::Vector3d(g.pos[0], g.pos[1], g.pos[2]);
      const Eigen::Vector3d normal(g.normal[0], g.normal[1], g.normal[2]);
      acj.normal_on_arm = arm_a ? normal : -normal;
      dJointSetFeedback(j, &acj.fb);
    }
  }

  // Ground-truth bookkeeping for the last physics steps of a control step.
  if (step_in_control_ < kPhysicsStepsPerControl - kContactWindowSteps) return;
  for (const auto& [self, other] : {std::pair{ia, ib}, std::pair{ib, ia}}) {
    if (self->kind != GeomInfo::kObject) continue;
    SimObject& o = objects_[self->object];
    if (other->kind == GeomInfo::kFingerLeft) o.touch_left |= 1;
    if (other->kind == GeomInfo::kFingerRight) o.touch_right |= 1;
    if (other->kind == GeomInfo::kTable || other->kind == GeomInfo::kFloor) o.touch_table |= 1;
  }
}

robot::LinkPoses Sim::UpdateArmBodies(const robot::JointVector& q,
                                      const robot::JointVector& q_next) {
  const robot::LinkPoses now = robot::ForwardKinematics(q);
  const robot::LinkPoses next = robot::ForwardKinematics(q_next);
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    // Exact pose now; the velocity that carries it to the next pose in one step, so that
    // contacts see the motion.
    SetBodyPose(links_[i], now.X_BL[i]);
    const Eigen::Vector3d v =
        (next.X_BL[i].translation() - now.X_BL[i].translation()) / kPhysicsDt_s;
    const Eigen::AngleAxisd aa(next.X_BL[i].linear() * now.X_BL[i].linear().transpose());
    const Eigen::Vector3d w = aa.angle() * aa.axis() / kPhysicsDt_s;
    dBodySetLinearVel(links_[i], v.x(), v.y(), v.z());
    dBodySetAngularVel(links_[i], w.x(), w.y(), w.z());
  }
  return next;
}

robot::JointVector Sim::JointLoads(const robot::LinkPoses& poses) const {
  // Every contact is a force at a point on the link that carries it; the pads are carried by
  // the gripper (wrist_rotate) link. Only contact forces load the joints: the fingers' own
  // motor, stop and inertial forces stay inside the gripper (its servo's business).
  const robot::ArmDescription& arm = robot::Wx250s();
  robot::JointVector tau = robot::JointVector::Zero();
  // A force on link `link` loads joint j for every j up to it (joint j carries links j..5).
  auto add = [&](int link, const Eigen::Vector3d& p_B, const Eigen::Vector3d& f_B) {
    for (int j = 0; j <= link; ++j) {
      const Eigen::Vector3d axis = poses.X_BL[j].linear() * arm.joints[j].axis;
      tau[j] += axis.dot((p_B - poses.X_BL[j].translation()).cross(f_B));
    }
  };
  for (const ArmContactJoint& c : arm_joints_) {
    if (c.link == ArmLink::kBase) continue;  // static
    const bool pad = c.link == ArmLink::kFingerLeft || c.link == ArmLink::kFingerRight;
    const dReal* f = c.arm_is_body1 ? c.fb.f1 : c.fb.f2;
    add(pad ? robot::kWristRotate : static_cast<int>(c.link) - 1, c.p_BC,
        Eigen::Vector3d(f[0], f[1], f[2]));
  }
  for (const TablePress& press : table_presses_) add(press.joint, press.p_BC, press.f_B);
  return tau;
}

void Sim::CheckDivergence() {
  const TableLayout& table = DefaultTableLayout();
  const Eigen::Vector3d lo(table.table_min.x() - kDivergenceMargin_m,
                           table.table_min.y() - kDivergenceMargin_m,
                           kFloorZ_m - kDivergenceMargin_m);
  const Eigen::Vector3d hi(table.table_max.x() + kDivergenceMargin_m,
                           table.table_max.y() + kDivergenceMargin_m,
                           kMaxHeightAboveTable_m + kDivergenceMargin_m);
  // `name` is called only for the report, so that nothing is formatted on the hot path.
  auto check = [&](dBodyID body, auto name) {
    const dReal* p = dBodyGetPosition(body);
    const dReal* v = dBodyGetLinearVel(body);
    const dReal* w = dBodyGetAngularVel(body);
    const Eigen::Vector3d pos(p[0], p[1], p[2]);
    const double speed = std::hypot(v[0], v[1], v[2]);
    const double spin = std::hypot(w[0], w[1], w[2]);
    // Below the table's top (z = 0) a body has fallen off the table: on the floor plane, which
    // has no edge, a ball may roll on at its own pace far beyond the table's box; only its
    // height, speed and spin still tell physics from a blow-up.
    const bool fallen = pos.z() < 0.0;
    const bool outside_box =
        fallen ? pos.z() < lo.z()
               : (pos.array() < lo.array()).any() || (pos.array() > hi.array()).any();
    if (!std::isfinite(speed) || !std::isfinite(spin) || !pos.allFinite() || outside_box ||
        speed > kDivergenceSpeed_m_s || spin > kDivergenceSpin_rad_s) {
      diverged_ = absl::StrFormat("%s at (%.4g, %.4g, %.4g) m moving at %.4g m/s, %.4g rad/s",
                                  name(), pos.x(), pos.y(), pos.z(), speed, spin);
      return false;
    }
    return true;
  };
  for (int i = 0; i < num_objects(); ++i) {
    if (!check(objects_[i].body, [&] {
          return absl::StrCat(ObjectClassName(objects_[i].object_class), " (object ", i + 1, ")");
        })) {
      return;
    }
  }
  for (int k = 0; k < 2; ++k) {
    if (!check(fingers_[k], [k] {
          return std::string(ArmLinkName(k == 0 ? ArmLink::kFingerLeft : ArmLink::kFingerRight));
        })) {
      return;
    }
  }
}

void Sim::PhysicsStep() {
  const robot::ArmDescription& arm = robot::Wx250s();
  if (step_in_control_ == 0) {
    // A new control step: its contact report, effort and stall flags start empty.
    for (auto& row : arm_contacts_) row.fill(ContactAggregate{});
    touching_at_start_ = touching_now_;
    effort_sum_n_m_.setZero();
    effort_samples_ = 0;
    stalled_.fill(false);
    contact_stop_ = false;
  }
  // Servo model: every joint tracks its goal within its velocity and acceleration limits.
  // A servo-limited joint whose load exceeds its stall torque cannot move against it: it is
  // back-driven to its stall torque (below) and restarts from rest, as a position-controlled
  // Dynamixel at its current limit.
  const bool limited = options_.arm_model == ArmModel::kServoLimited;
  robot::JointVector q_next, v_next;
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    const ServoState s = StepServo({q_[i], v_[i]}, goal_[i], arm.joints[i].max_velocity_rad_s,
                                   arm.joints[i].max_acceleration_rad_s2, kPhysicsDt_s);
    q_next[i] = s.position_rad;
    v_next[i] = s.velocity_rad_s;
    const double load = servo_load_n_m_[i];
    const double excess_n_m = std::abs(load) - StallTorque_n_m(i);
    if (limited && excess_n_m > 0.0 && load * (q_next[i] - q_[i]) <= 0.0) {
      // Overloaded while pushing against the load (or holding): the servo is back-driven
      // along the load until the load is down to its stall torque.
      const double yield_rad = std::min(excess_n_m / kBackDriveStiffness_n_m_rad,
                                        arm.joints[i].max_velocity_rad_s * kPhysicsDt_s);
      q_next[i] = q_[i] + std::copysign(yield_rad, load);
      v_next[i] = 0.0;
      stalled_[i] = true;
    }
  }
  const robot::LinkPoses poses_next = UpdateArmBodies(q_, q_next);

  // Gripper motors: force-limited velocity servos; closing adds a PD balance term that keeps
  // the jaw pair centred on the gripper.
  const double s_open = arm.gripper.finger_max_m;
  const double sl = s_open + dJointGetSliderPosition(sliders_[0]);
  const double sr = s_open + dJointGetSliderPosition(sliders_[1]);
  const double offset = 0.5 * (sl - sr);
  const double offset_rate =
      0.5 * (dJointGetSliderPositionRate(sliders_[0]) - dJointGetSliderPositionRate(sliders_[1]));
  if (gripper_.mode == GripperCommand::Mode::kClose) {
    const double f = gripper_.effort_fraction * kMaxSqueezeForce_n;
    const double balance =
        std::clamp(kBalanceKp_n_m * offset + kBalanceKd_n_s_m * offset_rate, -0.8 * f, 0.8 * f);
    squeeze_force_n_ = f;
    for (int k = 0; k < 2; ++k) {
      dJointSetSliderParam(sliders_[k], dParamVel, -kFingerCloseSpeed_m_s);
      dJointSetSliderParam(sliders_[k], dParamFMax, k == 0 ? f + balance : f - balance);
    }
  } else {
    squeeze_force_n_ = 0.0;
    for (int k = 0; k < 2; ++k) {
      dJointSetSliderParam(sliders_[k], dParamVel, kFingerOpenSpeed_m_s);
      dJointSetSliderParam(sliders_[k], dParamFMax, kFingerOpenForce_n);
    }
  }

  if (step_in_control_ == kPhysicsStepsPerControl - kContactWindowSteps) {
    for (SimObject& o : objects_) o.touch_left = o.touch_right = o.touch_table = 0;
  }
  arm_joints_.clear();
  table_presses_.clear();
  for (auto& row : touching_now_) row.reset();
  {
    std::lock_guard<std::mutex> lock(CollisionMutex());
    dSpaceCollide(space_, this, &Sim::NearCallback);
  }
  dWorldStep(world_, kPhysicsDt_s);

  // What the arm felt: contact forces (ODE's feedback) and the joint loads they make.
  auto vec = [](const dReal* v) { return Eigen::Vector3d(v[0], v[1], v[2]); };
  for (const ArmContactJoint& c : arm_joints_) {
    Eigen::Vector3d f_on_arm;
    if (c.link == ArmLink::kBase) {
      f_on_arm = -vec(c.fb.f1);  // the base has no body: f1 is on the other body
    } else {
      f_on_arm = vec(c.arm_is_body1 ? c.fb.f1 : c.fb.f2);
    }
    NoteContact(c.link, c.other, std::max(0.0, f_on_arm.dot(c.normal_on_arm)), c.p_BC);
  }
  load_n_m_ = limited ? JointLoads(poses_next) : robot::JointVector::Zero();
  servo_load_n_m_ +=
      (kPhysicsDt_s / (kServoLoadTau_s + kPhysicsDt_s)) * (load_n_m_ - servo_load_n_m_);
  if (step_in_control_ >= kPhysicsStepsPerControl - kContactWindowSteps) {
    effort_sum_n_m_ += load_n_m_;
    ++effort_samples_;
  }
  dJointGroupEmpty(contacts_);
  q_ = q_next;
  v_ = v_next;

  // The guard of a stop_on_contact command: a new contact of a moving link other than the
  // pads stops every joint where it is for the rest of the control step. Not a trip: the
  // fixed base (it does not move into anything), the payload (an object between both pads
  // that touches the wrist is carried, not hit), and a stall (a servo yielding to a load it
  // is moving away from is no collision; it is reported).
  if (guarded_ && !contact_stop_) {
    auto payload = touching_now_[static_cast<int>(ArmLink::kFingerLeft)] &
                   touching_now_[static_cast<int>(ArmLink::kFingerRight)];
    payload.reset(kOtherTable);
    payload.reset(kOtherFloor);
    bool trip = false;
    for (int link = static_cast<int>(ArmLink::kWaist);
         link <= static_cast<int>(ArmLink::kWristRotate) && !trip; ++link) {
      trip = (touching_now_[link] & ~touching_at_start_[link] & ~payload).any();
    }
    contact_stop_ = trip;
  }
  if (contact_stop_) {
    goal_ = q_;
    v_.setZero();
  }
  time_s_ += kPhysicsDt_s;
  // Sleeping: an object slower than the thresholds for kSleepSteps steps is disabled (the
  // solver skips it) until something enabled touches it (see Collide).
  for (SimObject& o : objects_) {
    if (!dBodyIsEnabled(o.body)) continue;
    const dReal* v = dBodyGetLinearVel(o.body);
    const dReal* w = dBodyGetAngularVel(o.body);
    const bool slow =
        v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < kSleepLinear_m_s * kSleepLinear_m_s &&
        w[0] * w[0] + w[1] * w[1] + w[2] * w[2] < kSleepAngular_rad_s * kSleepAngular_rad_s;
    o.slow_steps = slow ? o.slow_steps + 1 : 0;
    if (o.slow_steps >= kSleepSteps) {
      dBodySetLinearVel(o.body, 0, 0, 0);
      dBodySetAngularVel(o.body, 0, 0, 0);
      dBodyDisable(o.body);
      o.slow_steps = 0;
    }
  }
  CheckDivergence();
  step_in_control_ = (step_in_control_ + 1) % kPhysicsStepsPerControl;
}

void Sim::Settle() {
  for (int step = 0; step < kMaxSettleSteps; ++step) {
    PhysicsStep();
    if (!diverged_.empty()) return;
    if (step < 100) continue;
    bool resting = true;
    for (const SimObject& o : objects_) {
      if (!dBodyIsEnabled(o.body)) continue;
      const dReal* v = dBodyGetLinearVel(o.body);
      const dReal* w = dBodyGetAngularVel(o.body);
      if (std::hypot(v[0], v[1], v[2]) > 2e-3 || std::hypot(w[0], w[1], w[2]) > 2e-2) {
        resting = false;
      }
    }
    if (resting) break;
  }
  // Re-align the control-step phase so that episodes start on a boundary.
  step_in_control_ = 0;
}

void Sim::SetGoal(const robot::JointVector& goal, const GripperCommand& gripper, bool guarded) {
  goal_ = goal;
  guarded_ = guarded;
  if (gripper.mode != GripperCommand::Mode::kHold) gripper_ = gripper;
}

bool Sim::TouchesRobot(int index) const {
  std::lock_guard<std::mutex> lock(CollisionMutex());
  for (dGeomID g : objects_[index].geoms) {
    for (dGeomID a : arm_geoms_) {
      dContactGeom c;
      if (dCollide(g, a, 1, &c, sizeof(dContactGeom)) > 0) return true;
    }
  }
  return false;
}

std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> Sim::RobotBounds() const {
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> boxes;
  for (dGeomID a : arm_geoms_) {
    dReal aabb[6];
    dGeomGetAABB(a, aabb);
    boxes.emplace_back(Eigen::Vector3d(aabb[0], aabb[2], aabb[4]),
                       Eigen::Vector3d(aabb[1], aabb[3], aabb[5]));
  }
  return boxes;
}

JointState Sim::State() const {
  const double s_open = robot::Wx250s().gripper.finger_max_m;
  JointState s;
  s.position_rad = q_;
  s.velocity_rad_s = v_;
  s.goal_rad = goal_;
  s.finger_left_m = s_open + dJointGetSliderPosition(sliders_[0]);
  s.finger_right_m = s_open + dJointGetSliderPosition(sliders_[1]);
  s.finger_position_m = 0.5 * (s.finger_left_m + s.finger_right_m);
  s.finger_velocity_m_s =
      0.5 * (dJointGetSliderPositionRate(sliders_[0]) + dJointGetSliderPositionRate(sliders_[1]));
  s.squeeze_force_n = squeeze_force_n_;
  if (effort_samples_ > 0) s.effort_n_m = effort_sum_n_m_ / effort_samples_;
  s.stalled = stalled_;
  s.contact_stop = contact_stop_;
  for (int link = 0; link < kNumArmLinks; ++link) {
    for (int other = 0; other < kNumOthers; ++other) {
      const ContactAggregate& agg = arm_contacts_[link][other];
      if (agg.max_force_n < 0.0) continue;
      ArmContact c;
      c.link = static_cast<ArmLink>(link);
      c.other_object_id = other >= 2 ? other - 1 : 0;
      if (c.other_object_id > 0) c.other_class = objects_[c.other_object_id - 1].object_class;
      c.other_is_floor = other == kOtherFloor;
      c.max_normal_force_n = agg.max_force_n;
      c.p_BContact = agg.p_BC;
      s.contacts.push_back(c);
      const bool pad = c.link == ArmLink::kFingerLeft || c.link == ArmLink::kFingerRight;
      if (other == kOtherTable && !pad && c.link != ArmLink::kBase) s.arm_touching_table = true;
    }
  }
  s.sim_time_s = time_s_;
  return s;
}

void Sim::EndControlStep() {
  for (SimObject& o : objects_) {
    const bool gripped = o.touch_left > 0 && o.touch_right > 0;
    o.held = gripped && o.touch_table == 0;
    if (o.held) {
      o.was_held = true;
      o.released = o.dropped = false;
    } else if (o.gripped && !gripped && o.was_held) {
      // Let go: on purpose if the gripper was opening, else lost.
      (gripper_.mode == GripperCommand::Mode::kOpen ? o.released : o.dropped) = true;
    }
    o.gripped = gripped;
  }
}

ObjectState Sim::ObjectStateOf(int index) const {
  const SimObject& o = objects_[index];
  const TableLayout& t = DefaultTableLayout();
  ObjectState s;
  s.id = index + 1;
  s.object_class = o.object_class;
  s.class_name = ObjectClassName(o.object_class);
  s.X_BO = ObjectPose(index);
  const dReal* p = dBodyGetPosition(o.body);
  const dReal* v = dBodyGetLinearVel(o.body);
  s.p_BCm = Eigen::Vector3d(p[0], p[1], p[2]);
  s.v_BCm = Eigen::Vector3d(v[0], v[1], v[2]);
  s.touching_left_finger = o.touch_left > 0;
  s.touching_right_finger = o.touch_right > 0;
  s.touching_table = o.touch_table > 0;
  s.held = o.held;
  s.was_held = o.was_held;
  s.dropped = o.dropped;
  s.released = o.released;
  // Far from the table in any direction (or not finite) is off it.
  const bool outside = !(p[0] >= t.table_min.x() && p[0] <= t.table_max.x() &&
                         p[1] >= t.table_min.y() && p[1] <= t.table_max.y());
  s.off_table = outside || !(p[2] >= -0.02 && p[2] <= kMaxHeightAboveTable_m);
  s.lift_m = p[2] - o.start_cm_z;
  return s;
}

render::Shape ToShape(const PartSpec& spec, const Eigen::Isometry3d& X_BS, int instance) {
  render::Shape s;
  s.X_BS = X_BS;
  s.rgb = spec.rgb;
  s.instance_id = instance;
  switch (spec.kind) {
    case GeomKind::kBox:
      s.kind = render::ShapeKind::kBox;
      s.box_size_m = spec.box_size_m;
      break;
    case GeomKind::kSphere:
      s.kind = render::ShapeKind::kSphere;
      s.radius_m = spec.radius_m;
      break;
    case GeomKind::kCylinder:
      s.kind = render::ShapeKind::kCylinder;
      s.radius_m = spec.radius_m;
      s.length_m = spec.length_m;
      break;
    case GeomKind::kCapsule:
      s.kind = render::ShapeKind::kCapsule;
      s.radius_m = spec.radius_m;
      s.length_m = spec.length_m;
      break;
    case GeomKind::kConvex:
      s.kind = render::ShapeKind::kMesh;
      s.mesh_vertices_m = spec.vertices_m;
      for (const auto& f : spec.faces) {
        for (size_t i = 1; i + 1 < f.size(); ++i)
          s.mesh_triangles.push_back({f[0], f[i], f[i + 1]});
      }
      break;
  }
  return s;
}

std::vector<render::Shape> Sim::Shapes() const {
  std::vector<render::Shape> shapes;
  // Zones: thin coloured boxes lying on the table.
  const std::vector<Zone> zones = DefaultZones();
  const std::array<cv::Vec3b, 3> zone_rgb = {cv::Vec3b{250, 225, 200}, cv::Vec3b{205, 225, 250},
                                             cv::Vec3b{210, 245, 210}};
  for (size_t i = 0; i < zones.size(); ++i) {
    PartSpec spec;
    spec.kind = GeomKind::kBox;
    spec.box_size_m = Eigen::Vector3d(zones[i].size_m.x(), zones[i].size_m.y(), 0.001);
    spec.rgb = zone_rgb[i];
    shapes.push_back(ToShape(
        spec, PlanarPose(zones[i].center_B.x(), zones[i].center_B.y(), 0.0005, zones[i].yaw_rad),
        kInstanceZoneFirst + static_cast<int>(i)));
  }
  for (const VisualGeom& v : visuals_) {
    shapes.push_back(ToShape(v.spec, GeomPose(v.geom), v.instance_id));
  }
  return shapes;
}

}  // namespace

void EnsureOdeThreadData() {
  EnsureOdeInit();
  thread_local bool allocated = false;
  if (!allocated) {
    dAllocateODEDataForThread(dAllocateMaskAll);
    allocated = true;
  }
}

int StepBudget(EpisodeKind kind) {
  switch (kind) {
    case EpisodeKind::kPutOn:
      return 120;
    case EpisodeKind::kTask:
      return std::numeric_limits<int>::max();
    default:
      return 80;
  }
}

// These three may be called from other files' static initialisers: through DefaultCell(),
// not the file-scope kCell reference (which may not be bound yet then).
const TableLayout& DefaultTableLayout() { return cell::DefaultCell().table; }

std::vector<Zone> DefaultZones() { return cell::DefaultCell().zones; }

absl::StatusOr<CameraModel> DefaultCamera(int width_px, int height_px, double tilt_rad) {
  if (!std::isfinite(tilt_rad) || tilt_rad < 0.0 || tilt_rad > 10.0 * kPi / 180 + 1e-12) {
    return absl::InvalidArgumentError(
        absl::StrCat("tilt_rad: ", tilt_rad, " outside [0, 10 degrees]"));
  }
  CameraModel camera;
  const cell::CameraMount& mount = cell::DefaultCell().camera;
  camera.intrinsics = IntrinsicsFromFov(width_px, height_px, mount.horizontal_fov_rad);
  RETURN_IF_ERROR(ValidateIntrinsics(camera.intrinsics));
  const Eigen::Vector3d p_BEye =
      mount.look_at_B +
      mount.distance_m * Eigen::Vector3d(-std::sin(tilt_rad), 0.0, std::cos(tilt_rad));
  camera.X_BC = LookAt(p_BEye, mount.look_at_B, mount.up_B);
  return camera;
}

const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>& RobotBoundsAtSleep() {
  static const auto* const bounds = [] {
    EnsureOdeThreadData();
    const Sim probe;
    return new std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>(probe.RobotBounds());
  }();
  return *bounds;
}

double StallTorque_n_m(int joint) {
  constexpr double kXm430W350_n_m = 4.1;
  constexpr double kXl430W250_n_m = 1.5;
  switch (joint) {
    case robot::kShoulder:
    case robot::kElbow:
      return 2.0 * kXm430W350_n_m;
    case robot::kWristRotate:
      return kXl430W250_n_m;
    default:
      return kXm430W350_n_m;
  }
}

std::string_view ArmLinkName(ArmLink link) {
  switch (link) {
    case ArmLink::kBase:
      return "base";
    case ArmLink::kWaist:
      return "waist";
    case ArmLink::kShoulder:
      return "shoulder";
    case ArmLink::kElbow:
      return "elbow";
    case ArmLink::kForearmRoll:
      return "forearm_roll";
    case ArmLink::kWristAngle:
      return "wrist_angle";
    case ArmLink::kWristRotate:
      return "wrist_rotate";
    case ArmLink::kFingerLeft:
      return "finger_left";
    case ArmLink::kFingerRight:
      return "finger_right";
  }
  return "unknown";
}

struct World::Impl {
  explicit Impl(WorldOptions o) : options(o), sim(std::make_unique<Sim>(o)) {}
  WorldOptions options;
  std::unique_ptr<Sim> sim;
  bool has_scene = false;
  int control_step = 0;
  int budget = 0;
  int target_object_id = 0;
  std::string diverged;      // why the scene diverged, "" while it has not
  EpisodeSensing sensing;    // this episode's sensing draws
  std::uint64_t frames = 0;  // frames ApplySensing has produced this episode

  absl::Status Usable() const {
    if (!has_scene) return absl::FailedPreconditionError("no scene: call Reset first");
    if (!diverged.empty()) return absl::FailedPreconditionError(diverged);
    return absl::OkStatus();
  }
};

World::World(WorldOptions options) : impl_(std::make_unique<Impl>(options)) {}
World::~World() { EnsureOdeThreadData(); }

double World::episode_time_s() const { return impl_->sim->time_s(); }

const std::string& World::diverged() const { return impl_->diverged; }

absl::StatusOr<std::vector<ObjectState>> World::Reset(const ResetRequest& request) {
  EnsureOdeThreadData();
  const TableLayout& t = DefaultTableLayout();
  const bool generated = request.objects.empty();
  std::vector<ObjectSpec> specs = request.objects;
  if (generated) {
    ASSIGN_OR_RETURN(specs, GenerateLayout(request));
  } else if (specs.size() > kMaxObjects) {
    return absl::InvalidArgumentError(
        absl::StrCat("objects: ", specs.size(), " objects, at most ", kMaxObjects));
  }
  // Every scene, generated or explicit, passes the same checks.
  std::vector<ObjectClass> classes;
  std::vector<FootprintBox> boxes;
  for (size_t i = 0; i < specs.size(); ++i) {
    const ObjectSpec& s = specs[i];
    const ObjectClass c = ObjectClassFromName(s.class_name);
    if (c == ObjectClass::kUnknown) {
      return absl::InvalidArgumentError(
          absl::StrCat("objects[", i, "].class_name: unknown class '", s.class_name, "'"));
    }
    if (!std::isfinite(s.x_m) || !std::isfinite(s.y_m) || !std::isfinite(s.yaw_rad)) {
      return absl::InvalidArgumentError(
          absl::StrCat("objects[", i, "]: pose (x_m, y_m, yaw_rad) not finite"));
    }
    const FootprintBox box = FootprintOf(CatalogModel(c), s.x_m, s.y_m, s.yaw_rad, 0.0);
    if (!InsideRect(box, t.table_min, t.table_max)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("objects[%d]: pose (x_m %.3f, y_m %.3f) puts the %s off the table", i,
                          s.x_m, s.y_m, s.class_name));
    }
    for (size_t j = 0; j < boxes.size(); ++j) {
      if (Overlap(box, boxes[j])) {
        return absl::InvalidArgumentError(
            absl::StrCat("objects[", i, "]: footprint overlaps objects[", j, "]"));
      }
    }
    boxes.push_back(box);
    classes.push_back(c);
  }
  int target_id = 0;
  if (!request.target_class.empty()) {
    const ObjectClass c = ObjectClassFromName(request.target_class);
    for (size_t i = 0; i < classes.size() && target_id == 0; ++i) {
      if (classes[i] == c) target_id = static_cast<int>(i) + 1;
    }
    if (c == ObjectClass::kUnknown || target_id == 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("target_class: '", request.target_class, "' is not a class in the scene"));
    }
  }

  // Build the new scene aside; swap it in only when complete.
  EpisodeSensing sensing =
      DrawEpisodeSensing(request.sensing, EffectiveSensingSeed(request.sensing_seed, request.seed),
                         classes, kFriction);
  const bool varied = request.sensing != SensingProfile::kIdeal;
  auto sim = std::make_unique<Sim>(impl_->options);
  for (size_t i = 0; i < specs.size(); ++i) {
    sim->AddObject(classes[i], PlanarPose(specs[i].x_m, specs[i].y_m, 0.0005, specs[i].yaw_rad),
                   varied ? &sensing.objects[i] : nullptr);
  }
  // An object inside the robot is flung out by the first contact (PHYSICS.md, "Scenes that
  // cannot break").
  for (int i = 0; i < sim->num_objects(); ++i) {
    if (sim->TouchesRobot(i)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "objects[%d]: the %s at (x_m %.3f, y_m %.3f) overlaps the robot (its base or the arm "
          "at the sleep pose)",
          i, specs[i].class_name, specs[i].x_m, specs[i].y_m));
    }
  }
  sim->Settle();
  if (!sim->diverged().empty()) {
    const std::string why = absl::StrCat("the scene diverged while settling: ", sim->diverged());
    if (generated) return absl::InternalError(why);
    return absl::InvalidArgumentError(absl::StrCat("objects: ", why));
  }
  sim->ResetEpisodeClock();
  impl_->sim = std::move(sim);
  impl_->has_scene = true;
  impl_->diverged.clear();
  impl_->control_step = 0;
  impl_->budget = StepBudget(request.episode);
  impl_->target_object_id = target_id;
  impl_->sensing = std::move(sensing);
  impl_->frames = 0;
  std::vector<ObjectState> states;
  for (int i = 0; i < impl_->sim->num_objects(); ++i)
    states.push_back(impl_->sim->ObjectStateOf(i));
  return states;
}

absl::StatusOr<StepResult> World::StepControl(const ArmGoal& command) {
  EnsureOdeThreadData();
  if (!impl_->has_scene) {
    return absl::FailedPreconditionError("no scene: call Reset before StepControl");
  }
  RETURN_IF_ERROR(impl_->Usable());
  if (impl_->control_step >= impl_->budget) {
    return absl::FailedPreconditionError(
        absl::StrCat("step budget of ", impl_->budget, " control steps exhausted"));
  }
  const robot::ArmDescription& arm = robot::Wx250s();
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    const double q = command.position_rad[i];
    const robot::JointDescription& j = arm.joints[i];
    if (!std::isfinite(q) || q < j.lower_rad || q > j.upper_rad) {
      return absl::InvalidArgumentError(
          absl::StrFormat("position_rad[%d] (%s): %g outside [%.4f, %.4f]", i, std::string(j.name),
                          q, j.lower_rad, j.upper_rad));
    }
  }
  const double effort = command.gripper.effort_fraction;
  if (command.gripper.mode == GripperCommand::Mode::kClose &&
      (!std::isfinite(effort) || effort < 0.0 || effort > 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("gripper.effort_fraction: ", effort, " outside [0, 1]"));
  }
  Sim& sim = *impl_->sim;
  sim.SetGoal(command.position_rad, command.gripper, command.stop_on_contact);
  for (int k = 0; k < kPhysicsStepsPerControl; ++k) {
    sim.PhysicsStep();
    if (!sim.diverged().empty()) {
      // Nothing after this is physics: every later call reports it until the next Reset.
      impl_->diverged =
          absl::StrCat("the world diverged at control step ", impl_->control_step + 1,
                       " (physics step ", k + 1, "): ", sim.diverged(), "; Reset the scene");
      spdlog::error("{}", impl_->diverged);
      return absl::FailedPreconditionError(impl_->diverged);
    }
  }
  sim.EndControlStep();
  ++impl_->control_step;
  StepResult result;
  result.joints = sim.State();
  result.control_step = impl_->control_step;
  result.steps_remaining = impl_->budget - impl_->control_step;
  return result;
}

absl::StatusOr<GroundTruth> World::GetGroundTruth() const {
  EnsureOdeThreadData();
  RETURN_IF_ERROR(impl_->Usable());
  GroundTruth gt;
  for (int i = 0; i < impl_->sim->num_objects(); ++i) {
    gt.objects.push_back(impl_->sim->ObjectStateOf(i));
    if (gt.objects.back().held && gt.held_object_id == 0) gt.held_object_id = i + 1;
  }
  gt.zones = DefaultZones();
  gt.target_object_id = impl_->target_object_id;
  gt.control_step = impl_->control_step;
  gt.step_budget = impl_->budget;
  gt.joints = impl_->sim->State();
  return gt;
}

absl::StatusOr<PlacementScore> World::ScorePlacement(int object_id) const {
  EnsureOdeThreadData();
  RETURN_IF_ERROR(impl_->Usable());
  if (object_id < 1 || object_id > impl_->sim->num_objects()) {
    return absl::NotFoundError(absl::StrCat("object_id: no object ", object_id));
  }
  const int index = object_id - 1;
  const ObjectState state = impl_->sim->ObjectStateOf(index);
  const ObjectModel& model = *impl_->sim->object(index).model;
  PlacementScore score;
  score.object_id = object_id;
  score.category = CategoryOf(model.object_class);
  score.removed = state.off_table;
  score.held = state.held;
  score.footprint_center_B = state.X_BO.translation().head<2>();
  // Off the table (wherever it is): removed, in no zone; nothing to rasterise.
  if (score.removed) return score;
  ScoreFootprintInZones(model, state.X_BO, DefaultZones(), DefaultTableLayout(), &score);
  return score;
}

absl::StatusOr<std::vector<PlacementScore>> World::ScoreAllPlacements() const {
  std::vector<PlacementScore> out;
  for (int id = 1; id <= impl_->sim->num_objects(); ++id) {
    ASSIGN_OR_RETURN(PlacementScore s, ScorePlacement(id));
    out.push_back(s);
  }
  return out;
}

absl::Status World::SetObjectPose(int object_id, const Eigen::Isometry3d& X_BO) {
  EnsureOdeThreadData();
  RETURN_IF_ERROR(impl_->Usable());
  if (object_id < 1 || object_id > impl_->sim->num_objects()) {
    return absl::NotFoundError(absl::StrCat("object_id: no object ", object_id));
  }
  if (!X_BO.matrix().allFinite()) {
    return absl::InvalidArgumentError("X_BO: pose has non-finite entries");
  }
  impl_->sim->SetObjectPose(object_id - 1, X_BO);
  return absl::OkStatus();
}

const EpisodeSensing& World::sensing() const { return impl_->sensing; }

CameraModel World::ReportedCamera(const CameraModel& true_camera) const {
  if (impl_->sensing.profile == SensingProfile::kIdeal) return true_camera;
  CameraModel reported = true_camera;
  reported.X_BC = true_camera.X_BC * impl_->sensing.X_CtrueCreported;
  return reported;
}

absl::Status World::ApplySensing(const CameraModel& true_camera, render::RenderedFrame& frame) {
  if (impl_->sensing.profile == SensingProfile::kIdeal) return absl::OkStatus();
  const SensingConditions& c = ConditionsFor(impl_->sensing.profile);
  const std::uint64_t n = impl_->frames++;
  return render::ApplySensorModel(c.depth, FrameColourModel(c, impl_->sensing.seed, n), true_camera,
                                  FrameNoiseSeed(impl_->sensing.seed, n), frame);
}

std::vector<render::Shape> World::RenderShapes() const {
  EnsureOdeThreadData();
  return impl_->sim->Shapes();
}

}  // namespace clasp::sim
