#include "tests/coordinator/fake_stages.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "services/common/language/instruction.h"
#include "services/common/robot/wx250s.h"
#include "services/coordinator/placement.h"

namespace clasp::coordinator::fakes {
namespace {

// Pixel of a base-frame point in the fake overhead image: 1 px per millimetre.
Eigen::Vector2d ToPixel(const Eigen::Vector2d& p_B) {
  return {320.0 + 1000.0 * p_B.y(), 240.0 + 1000.0 * (p_B.x() - 0.3)};
}

class FakeCamera : public Camera {
 public:
  explicit FakeCamera(std::shared_ptr<FakeWorld> w) : w_(std::move(w)) {}
  absl::StatusOr<Frame> Capture(absl::Time deadline, const CancelToken& cancel) override {
    return w_->Capture(deadline, cancel);
  }

 private:
  std::shared_ptr<FakeWorld> w_;
};

class FakePerception : public Perception {
 public:
  explicit FakePerception(std::shared_ptr<FakeWorld> w) : w_(std::move(w)) {}
  absl::StatusOr<PerceptionResult> Perceive(const Frame& frame, const std::string& instruction,
                                            absl::Time deadline,
                                            const CancelToken& cancel) override {
    return w_->Perceive(frame, instruction, deadline, cancel);
  }

 private:
  std::shared_ptr<FakeWorld> w_;
};

class FakeReasoner : public Reasoner {
 public:
  explicit FakeReasoner(std::shared_ptr<FakeWorld> w) : w_(std::move(w)) {}
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id, const std::string&,
                                       const FeedbackMemory& memory, absl::Time deadline,
                                       const CancelToken& cancel) override {
    return w_->Reason(scene, target_id, memory, deadline, cancel);
  }

 private:
  std::shared_ptr<FakeWorld> w_;
};

class FakeJudger : public Judger {
 public:
  explicit FakeJudger(std::shared_ptr<FakeWorld> w) : w_(std::move(w)) {}
  absl::StatusOr<Judgement> Judge(const Scene&, const Scene&, const GraspDecision& decision,
                                  double opening_m, const std::vector<Zone>&, absl::Time deadline,
                                  const CancelToken& cancel) override {
    return w_->Judge(decision, opening_m, deadline, cancel);
  }

 private:
  std::shared_ptr<FakeWorld> w_;
};

class FakeController : public Controller {
 public:
  explicit FakeController(std::shared_ptr<FakeWorld> w) : w_(std::move(w)) {}
  absl::StatusOr<ExecutionResult> ExecuteGrasp(const GraspDecision& decision, const CameraModel&,
                                               const cv::Mat&, const Zone& zone, const PlaceHints&,
                                               const ExecutionCallbacks& callbacks,
                                               absl::Time deadline,
                                               const CancelToken& cancel) override {
    return w_->Execute(decision, zone, callbacks, deadline, cancel);
  }
  absl::Status Sleep(absl::Time deadline, const CancelToken& cancel) override {
    return w_->Sleep(deadline, cancel);
  }
  absl::Status Stop() override { return w_->Stop(); }
  absl::StatusOr<ArmReading> ReadArm(absl::Time) override { return w_->ReadArm(); }

 private:
  std::shared_ptr<FakeWorld> w_;
};

}  // namespace

std::vector<Zone> DefaultZones() {
  std::vector<Zone> zones;
  const Category categories[] = {Category::kToys, Category::kBlocks, Category::kTools};
  for (int i = 0; i < 3; ++i) {
    Zone z;
    z.category = categories[i];
    z.name = CategoryName(categories[i]);
    z.center_B = Eigen::Vector2d(0.15 + 0.15 * i, 0.30);
    z.size_m = Eigen::Vector2d(0.12, 0.12);
    zones.push_back(z);
  }
  return zones;
}

std::vector<FakeObject> RowOfObjects(int n, int first_class) {
  std::vector<FakeObject> objects;
  for (int i = 0; i < n; ++i) {
    FakeObject o;
    o.id = i + 1;
    o.object_class = static_cast<ObjectClass>((first_class - 1 + i) % kNumObjectClasses + 1);
    o.p_B = Eigen::Vector2d(0.20 + 0.02 * i, -0.10 + 0.01 * (i % 3));
    o.width_m = 0.02 + 0.002 * i;
    objects.push_back(o);
  }
  return objects;
}

FakeWorld::FakeWorld(std::vector<FakeObject> objects, std::vector<Zone> zones,
                     FakeLatencies latencies, uint64_t seed)
    : zones_(std::move(zones)), latencies_(latencies), objects_(std::move(objects)), rng_(seed) {}

RobotStages FakeWorld::MakeStages(const std::string& robot_name) {
  RobotStages s;
  s.robot_name = robot_name;
  auto self = shared_from_this();
  s.camera = std::make_shared<FakeCamera>(self);
  s.perception = std::make_shared<FakePerception>(self);
  s.reasoner = std::make_shared<FakeReasoner>(self);
  s.judger = std::make_shared<FakeJudger>(self);
  s.controller = std::make_shared<FakeController>(self);
  return s;
}

void FakeWorld::InjectFailures(FakeStage stage, int count, absl::StatusCode code) {
  std::lock_guard<std::mutex> lock(mu_);
  injected_[stage] = {count, code};
}

void FakeWorld::OverrideVerdicts(std::deque<Verdict> verdicts) {
  std::lock_guard<std::mutex> lock(mu_);
  verdict_overrides_ = std::move(verdicts);
}

FakeStats FakeWorld::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_;
}

FakeObject FakeWorld::object(int id) const {
  std::lock_guard<std::mutex> lock(mu_);
  for (const FakeObject& o : objects_) {
    if (o.id == id) return o;
  }
  return FakeObject{};
}

std::vector<FakeObject> FakeWorld::objects() const {
  std::lock_guard<std::mutex> lock(mu_);
  return objects_;
}

absl::Status FakeWorld::TakeInjected(FakeStage stage) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = injected_.find(stage);
  if (it == injected_.end() || it->second.first <= 0) return absl::OkStatus();
  --it->second.first;
  return absl::Status(it->second.second, "injected failure");
}

absl::Status FakeWorld::Wait(const Latency& l, absl::Time deadline, const CancelToken& cancel) {
  absl::Duration d;
  {
    std::lock_guard<std::mutex> lock(mu_);
    std::uniform_real_distribution<double> u(absl::ToDoubleSeconds(l.min),
                                             absl::ToDoubleSeconds(l.max));
    d = l.max > l.min ? absl::Seconds(u(rng_)) : l.min;
  }
  // Honour the deadline like a real stage: give up when it comes first.
  const absl::Time now = absl::Now();
  const bool late = now + d > deadline;
  if (!cancel.SleepFor(late ? std::max(absl::ZeroDuration(), deadline - now) : d)) {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.cancelled_calls;
    return absl::CancelledError("fake stage cancelled");
  }
  if (late) return absl::DeadlineExceededError("fake stage ran past its deadline");
  return absl::OkStatus();
}

absl::StatusOr<Frame> FakeWorld::Capture(absl::Time deadline, const CancelToken& cancel) {
  if (absl::Status s = TakeInjected(FakeStage::kCapture); !s.ok()) return s;
  if (absl::Status s = Wait(latencies_.capture, deadline, cancel); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mu_);
  ++stats_.captures;
  Frame f;
  f.image_id = absl::StrCat("img-", next_image_++);
  f.rgb = cv::Mat(4, 4, CV_8UC3, cv::Scalar(0, 0, 0));
  f.depth = cv::Mat(4, 4, CV_32FC1, cv::Scalar(0.5));
  f.camera.intrinsics = IntrinsicsFromFov(640, 480, 1.0);
  f.zones = zones_;
  f.stamp = absl::Now();
  snapshots_[f.image_id] = objects_;
  return f;
}

absl::StatusOr<PerceptionResult> FakeWorld::Perceive(const Frame& frame,
                                                     const std::string& instruction,
                                                     absl::Time deadline,
                                                     const CancelToken& cancel) {
  if (absl::Status s = TakeInjected(FakeStage::kPerceive); !s.ok()) return s;
  if (absl::Status s = Wait(latencies_.perceive, deadline, cancel); !s.ok()) return s;
  const language::TaskIntent intent = language::ReadTaskIntent(instruction);
  std::lock_guard<std::mutex> lock(mu_);
  ++stats_.perceives;
  auto it = snapshots_.find(frame.image_id);
  if (it == snapshots_.end()) {
    return absl::InvalidArgumentError(absl::StrCat("unknown image_id ", frame.image_id));
  }
  PerceptionResult r;
  r.image_id = frame.image_id;
  r.scene.camera = frame.camera;
  r.scene.zones = frame.zones;
  for (const FakeObject& fo : it->second) {
    // Held objects are in the gripper, not on the table.
    if (!fo.present || fo.held) continue;
    ObjectInstance o;
    o.id = fo.id;
    o.best_class = fo.object_class;
    o.best_score = 0.9;
    o.p_BCentroid = Eigen::Vector3d(fo.p_B.x(), fo.p_B.y(), 0.02);
    o.centroid_px = ToPixel(fo.p_B);
    o.principal_angle_rad = 0.1 * fo.id;
    o.width_m = fo.width_m;
    r.scene.objects.push_back(o);
    if (intent.kind == language::TaskKind::kSortTable ||
        intent.target_class == ObjectClass::kUnknown || intent.target_class == fo.object_class) {
      r.candidate_ids.push_back(fo.id);
    }
  }
  return r;
}

absl::StatusOr<GraspDecision> FakeWorld::Reason(const Scene& scene, int target_id,
                                                const FeedbackMemory& memory, absl::Time deadline,
                                                const CancelToken& cancel) {
  if (absl::Status s = TakeInjected(FakeStage::kReason); !s.ok()) return s;
  if (absl::Status s = Wait(latencies_.reason, deadline, cancel); !s.ok()) return s;
  const ObjectInstance* o = FindObject(scene, target_id);
  if (o == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat("target_id ", target_id, " not in scene"));
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.reasons;
    stats_.reason_memory_sizes.push_back(static_cast<int>(memory.size()));
  }
  // Centre grasp across the principal axis, shifted by every correction so far.
  Eigen::Vector2d centre = o->centroid_px;
  double angle = o->principal_angle_rad + M_PI / 2;
  double width = o->width_m + 0.01;
  for (const Feedback& f : memory) {
    centre += f.correction.shift_px;
    angle += f.correction.rotate_rad;
    width += f.correction.width_change_m;
  }
  const Eigen::Vector2d dir(std::cos(angle), std::sin(angle));
  GraspDecision g;
  g.target_id = target_id;
  g.target_class = o->best_class;
  g.grasp.p1_px = centre - 10.0 * dir;
  g.grasp.p2_px = centre + 10.0 * dir;
  g.width_m = width;
  g.category = CategoryOf(o->best_class);
  g.zone = CategoryName(g.category);
  g.score = 0.8;
  g.rationale = absl::StrCat("centre grasp with ", memory.size(), " correction(s)");
  g.source = DecisionSource::kAnalytic;
  return g;
}

absl::StatusOr<Judgement> FakeWorld::Judge(const GraspDecision& decision, double opening_m,
                                           absl::Time deadline, const CancelToken& cancel) {
  if (absl::Status s = TakeInjected(FakeStage::kJudge); !s.ok()) return s;
  if (absl::Status s = Wait(latencies_.judge, deadline, cancel); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mu_);
  ++stats_.judges;
  Judgement j;
  if (opening_m > 0.0) {
    j.verdict = Verdict::kSuccess;
    j.rationale = absl::StrCat(ObjectClassName(decision.target_class), " held");
  } else {
    j.verdict = Verdict::kAdjustmentNeeded;
    j.rationale = "jaws closed on nothing: shift toward the centre and rotate";
    j.correction.shift_px = Eigen::Vector2d(3.0, -2.0);
    j.correction.rotate_rad = 0.05;
    j.correction.width_change_m = 0.002;
  }
  if (!verdict_overrides_.empty()) {
    j.verdict = verdict_overrides_.front();
    verdict_overrides_.pop_front();
    j.rationale = absl::StrCat("override: ", j.rationale);
  }
  return j;
}

absl::Status FakeWorld::RunPhase(MotionPhase phase, const Latency& l,
                                 const ExecutionCallbacks& callbacks, ExecutionResult& result,
                                 absl::Time deadline, const CancelToken& cancel) {
  PhaseReport report;
  report.phase = phase;
  report.start = absl::Now();
  absl::Status s = Wait(l, deadline, cancel);
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (s.ok() && stop_requested_) s = absl::AbortedError("stopped");
  }
  report.end = absl::Now();
  report.ok = s.ok();
  result.phases.push_back(report);
  if (callbacks.on_phase) callbacks.on_phase(report);
  return s;
}

absl::StatusOr<ExecutionResult> FakeWorld::Execute(const GraspDecision& decision, const Zone& zone,
                                                   const ExecutionCallbacks& callbacks,
                                                   absl::Time deadline, const CancelToken& cancel) {
  if (absl::Status s = TakeInjected(FakeStage::kExecute); !s.ok()) return s;
  GraspScript script = GraspScript::kPlace;
  double half_width_m = 0.0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.executes;
    stop_requested_ = false;
    arm_asleep_ = false;
    auto it = std::find_if(objects_.begin(), objects_.end(),
                           [&](const FakeObject& o) { return o.id == decision.target_id; });
    if (it == objects_.end() || !it->present) {
      ExecutionResult r;
      r.message = "nothing at the grasp point";
      return r;
    }
    if (!it->script.empty()) {
      script = it->script.front();
      it->script.pop_front();
    }
    half_width_m = 0.5 * it->width_m;
  }
  const auto set_object = [&](auto&& fn) {
    std::lock_guard<std::mutex> lock(mu_);
    for (FakeObject& o : objects_) {
      if (o.id == decision.target_id) fn(o);
    }
  };

  ExecutionResult r;
  if (absl::Status s =
          RunPhase(MotionPhase::kApproach, latencies_.approach, callbacks, r, deadline, cancel);
      !s.ok()) {
    return s;
  }
  if (script == GraspScript::kExecFail) {
    r.message = "target unreachable";
    return r;
  }
  if (script == GraspScript::kArmBroken) {
    return absl::FailedPreconditionError(
        "DESCEND: sim arm step: the world diverged at control step 12 (physics step 40): "
        "scissors (object 1) at (1.2e+06, 0.05, 0.01) m moving at 95 m/s, 12 rad/s; Reset the "
        "scene");
  }
  for (auto [phase, lat] : {std::pair{MotionPhase::kDescend, latencies_.descend},
                            std::pair{MotionPhase::kClose, latencies_.close},
                            std::pair{MotionPhase::kLift, latencies_.lift}}) {
    if (absl::Status s = RunPhase(phase, lat, callbacks, r, deadline, cancel); !s.ok()) return s;
  }
  const bool holds = script == GraspScript::kPlace;
  r.final_finger_opening_m = holds ? half_width_m : 0.0;
  if (holds) set_object([](FakeObject& o) { o.held = true; });
  if (script == GraspScript::kKnockOff) set_object([](FakeObject& o) { o.present = false; });
  if (callbacks.on_transport_started) callbacks.on_transport_started(r.final_finger_opening_m);
  for (auto [phase, lat] : {std::pair{MotionPhase::kTransport, latencies_.transport},
                            std::pair{MotionPhase::kPlace, latencies_.place}}) {
    if (absl::Status s = RunPhase(phase, lat, callbacks, r, deadline, cancel); !s.ok()) return s;
  }
  if (holds) {
    set_object([&](FakeObject& o) {
      o.held = false;
      o.p_B = zone.center_B;
    });
  }
  for (auto [phase, lat] : {std::pair{MotionPhase::kRelease, latencies_.release},
                            std::pair{MotionPhase::kRetreat, latencies_.retreat}}) {
    if (absl::Status s = RunPhase(phase, lat, callbacks, r, deadline, cancel); !s.ok()) return s;
  }
  r.success = true;
  std::lock_guard<std::mutex> lock(mu_);
  arm_asleep_ = true;  // the last phase takes it back to its sleep pose
  return r;
}

absl::Status FakeWorld::Sleep(absl::Time deadline, const CancelToken& cancel) {
  if (absl::Status s = TakeInjected(FakeStage::kSleep); !s.ok()) return s;
  if (absl::Status s = Wait(latencies_.sleep, deadline, cancel); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mu_);
  ++stats_.sleeps;
  arm_asleep_ = true;
  return absl::OkStatus();
}

ArmReading FakeWorld::ReadArm() const {
  const robot::ArmDescription& wx = robot::Wx250s();
  ArmReading arm;
  arm.position_rad.assign(wx.sleep_pose_rad.data(),
                          wx.sleep_pose_rad.data() + robot::kNumArmJoints);
  arm.velocity_rad_s.assign(robot::kNumArmJoints, 0.0);
  arm.finger_position_m = wx.gripper.finger_max_m;
  std::lock_guard<std::mutex> lock(mu_);
  if (!arm_asleep_) arm.position_rad[robot::kShoulder] += 0.5;
  return arm;
}

absl::Status FakeWorld::Stop() {
  std::lock_guard<std::mutex> lock(mu_);
  ++stats_.stops;
  stop_requested_ = true;
  return absl::OkStatus();
}

}  // namespace clasp::coordinator::fakes
