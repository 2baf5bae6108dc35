#pragma once
// In-process fake stages for the coordinator: a scripted table world shared by a fake camera,
// perception, reasoner, judger and controller. Deterministic decisions (a pure function of the
// world state and the feedback memory) with configurable, random latencies, so the STREAMING
// and ASYNC policies can be compared on equal inputs.

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "services/coordinator/stages.h"

namespace clasp::coordinator::fakes {

// What the next ExecuteGrasp on an object does.
enum class GraspScript {
  kPlace,     // grasp holds, object ends at the centre of the given zone
  kMiss,      // jaws close on nothing (opening 0), object stays; motion completes
  kExecFail,  // motion fails after the approach (ExecutionResult.success = false)
  kKnockOff,  // object is knocked off the table during the lift (perception loses it)
  // After the approach the robot breaks: FAILED_PRECONDITION "the world diverged at
  // control step 12 ..." (what a diverged simulator session answers to every call).
  kArmBroken,
};

struct FakeObject {
  int id = 0;
  ObjectClass object_class = ObjectClass::kUnknown;
  Eigen::Vector2d p_B = Eigen::Vector2d::Zero();  // base-frame x, y of the centroid
  double width_m = 0.03;
  bool present = true;
  bool held = false;
  std::deque<GraspScript> script;  // consumed one per ExecuteGrasp; empty means kPlace
};

// Uniform latency in [min, max].
struct Latency {
  absl::Duration min = absl::ZeroDuration();
  absl::Duration max = absl::ZeroDuration();
};
inline Latency Fixed(absl::Duration d) { return {d, d}; }

struct FakeLatencies {
  Latency capture, perceive, reason, judge, sleep;
  // Arm phases, in MotionPhase order.
  Latency approach, descend, close, lift, transport, place, release, retreat;
};

enum class FakeStage { kCapture, kPerceive, kReason, kJudge, kExecute, kSleep };

// Counters and observations, readable after (or during) a run.
struct FakeStats {
  int captures = 0, perceives = 0, reasons = 0, judges = 0, executes = 0, sleeps = 0, stops = 0;
  int cancelled_calls = 0;
  std::vector<int> reason_memory_sizes;  // |memory| at every Reason call, in call order
};

// The three paper zones side by side at y = 0.30 m, 0.12 m squares.
std::vector<Zone> DefaultZones();
// `n` objects (n <= 15), one of each class in enum order starting at `first_class`, laid out
// in a row at y = -0.10 m outside every zone, ids 1..n.
std::vector<FakeObject> RowOfObjects(int n, int first_class = 1);

class FakeWorld : public std::enable_shared_from_this<FakeWorld> {
 public:
  FakeWorld(std::vector<FakeObject> objects, std::vector<Zone> zones, FakeLatencies latencies,
            uint64_t seed = 1);

  // The five fake stages bound to this world.
  RobotStages MakeStages(const std::string& robot_name);

  // The next `count` calls of `stage` fail with `code` (before any latency).
  void InjectFailures(FakeStage stage, int count, absl::StatusCode code);
  // The next judgements return these verdicts instead of the computed ones (oldest first).
  void OverrideVerdicts(std::deque<Verdict> verdicts);

  FakeStats stats() const;
  FakeObject object(int id) const;  // a copy; id must exist
  std::vector<FakeObject> objects() const;
  const std::vector<Zone>& zones() const { return zones_; }

  // Stage bodies (used by the fake stage classes).
  absl::StatusOr<Frame> Capture(absl::Time deadline, const CancelToken& cancel);
  absl::StatusOr<PerceptionResult> Perceive(const Frame& frame, const std::string& instruction,
                                            absl::Time deadline, const CancelToken& cancel);
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const FeedbackMemory& memory, absl::Time deadline,
                                       const CancelToken& cancel);
  absl::StatusOr<Judgement> Judge(const GraspDecision& decision, double opening_m,
                                  absl::Time deadline, const CancelToken& cancel);
  absl::StatusOr<ExecutionResult> Execute(const GraspDecision& decision, const Zone& zone,
                                          const ExecutionCallbacks& callbacks, absl::Time deadline,
                                          const CancelToken& cancel);
  absl::Status Sleep(absl::Time deadline, const CancelToken& cancel);
  absl::Status Stop();
  // The sleep pose with the gripper open once a motion has finished (or Sleep ran); mid-motion
  // (a motion cut short) the shoulder is 0.5 rad off it.
  ArmReading ReadArm() const;

 private:
  // Sleeps a latency drawn from `l`: CANCELLED / DEADLINE_EXCEEDED when cut short.
  absl::Status Wait(const Latency& l, absl::Time deadline, const CancelToken& cancel);
  absl::Status TakeInjected(FakeStage stage);
  absl::Status RunPhase(MotionPhase phase, const Latency& l, const ExecutionCallbacks& callbacks,
                        ExecutionResult& result, absl::Time deadline, const CancelToken& cancel);

  const std::vector<Zone> zones_;
  const FakeLatencies latencies_;

  mutable std::mutex mu_;
  std::vector<FakeObject> objects_;
  std::map<std::string, std::vector<FakeObject>> snapshots_;  // image id -> world at capture
  std::map<FakeStage, std::pair<int, absl::StatusCode>> injected_;
  std::deque<Verdict> verdict_overrides_;
  FakeStats stats_;
  bool stop_requested_ = false;
  bool arm_asleep_ = true;
  int next_image_ = 1;
  std::mt19937_64 rng_;
};

}  // namespace clasp::coordinator::fakes
