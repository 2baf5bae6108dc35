#pragma once
// clasp-eval's trial runner: every CLASP service in this process (tools/in_process_stack.h),
// one simulator session per worker, and per trial the closed loop (Algorithm 1,
// services/coordinator/closed_loop.h) run directly on stages chosen for the configuration
// under test (tools/eval/eval_stages.h). Every success figure is read from the simulator's
// ground truth (ScorePlacement) after the loop; the loop's own verdicts are recorded beside it.
//
// Thread-safe: Run may be called from several threads at once (each takes a free session).

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "grpcpp/channel.h"
#include "opencv2/core.hpp"
#include "services/common/grasp.h"
#include "services/common/scene.h"
#include "services/reasoner/reasoner_config.h"
#include "tools/eval/eval_stages.h"

namespace clasp {
class GrpcServer;
class InProcessStack;
namespace reasoner {
class ReasonerServiceImpl;
}
}  // namespace clasp

namespace clasp::eval {

enum class SensingProfile { kIdeal = 0, kRealistic = 1 };
const char* SensingProfileName(SensingProfile p);  // "ideal", "realistic"

// Which grasp planner the loop's reasoner stage is.
enum class Method {
  kClasp = 0,         // the analytic reasoner (antipodal + semantic energy, H, memory)
  kCentroidAxis = 1,  // baseline: mask centroid, jaws across the principal axis
  kGeometryOnly = 2,  // baseline: the antipodal search with lambda_sem = 0 (no semantics)
  kVlm = 3,           // the reasoner's VLM backend (needs an endpoint)
};
const char* MethodName(Method m);

// Planted faults (tests): a grasp off the object; a judger that always says SUCCESS; a
// perception that reports the target in its zone after the first attempt.
enum class Fault { kNone = 0, kBadGrasp = 1, kPlantedVerdict = 2, kPlantedPlacement = 3 };

struct TrialSpec {
  std::string experiment;  // "ablation", "methods", "categorisation", "sort", "faults"
  std::string config;      // the configuration's row name, e.g. "P+R+H+J"
  // Components (paper Table III; R, the reasoner, is always on).
  bool perception_prior = true;  // P: the reasoner sees the depth image
  bool judger = true;            // J: the judger's diagnosis reaches the reasoner
  bool heuristic = true;         // H: the judger's correction steers the next grasp
  Method method = Method::kClasp;
  bool oracle_perception = false;
  std::vector<Fault> faults;
  bool sort = false;  // sort-the-table instead of pick-and-place
  // Pick-and-place: the target is scene_classes[0]; the rest is clutter. Sort: all of them.
  std::vector<ObjectClass> scene_classes;
  uint64_t seed = 1;
  int max_attempts = 3;
  SensingProfile profile = SensingProfile::kIdeal;
  bool keep_images = false;  // keep the first before-frame and the final frame
};

struct AttemptRow {
  int attempt = 0;  // 1-based
  bool executed = false;
  bool execution_success = false;
  bool claimed_placed = false;  // the loop's PlacementOK
  bool judged = false;
  Verdict verdict = Verdict::kUnspecified;
  bool truth_known = false;  // a ground-truth reading follows this attempt
  AttemptTruth truth;
  std::string zone;  // where the loop placed (empty: none)
};

struct TrialResult {
  TrialSpec spec;
  // Non-empty: the loop (or the harness) ended the trial with an error status, e.g. the
  // reasoner's "no feasible grasp"; such a trial is a failure, never a success.
  std::string error;
  bool claimed_success = false;  // LoopResult::succeeded
  bool truth_success = false;    // ground truth: in its category's zone (all objects, sort)
  double iou = 0.0;              // placement IoU of the target with its zone (mean, sort)
  bool removed = false;          // target off the table
  int attempts_used = 0;
  std::string chosen_zone;   // first decision's zone
  std::string correct_zone;  // the target's category's zone
  int objects_total = 1;
  int objects_placed = 0;  // ground truth
  // Success had the budget been 1, 2, 3 attempts (pick only; from per-attempt truth).
  bool success_within[3] = {false, false, false};
  std::vector<AttemptRow> attempts;
  double elapsed_s = 0.0;
  std::string summary;
  GraspDecision first_decision;
  cv::Mat before_rgb;  // keep_images
  cv::Mat after_rgb;
};

struct HarnessOptions {
  int sessions = 2;  // simulator sessions (= parallel trials)
  int camera_px = 512;
  std::string perception_model;            // classifier model file; empty = untrained
  std::optional<reasoner::VlmConfig> vlm;  // set: Method::kVlm is runnable
};

class EvalHarness {
 public:
  static absl::StatusOr<std::unique_ptr<EvalHarness>> Start(const HarnessOptions& options);
  ~EvalHarness();
  EvalHarness(const EvalHarness&) = delete;
  EvalHarness& operator=(const EvalHarness&) = delete;

  // Runs one trial to completion. A trial that fails inside the system is an OK result with
  // truth_success = false (or `error` set when the stack itself broke); INVALID_ARGUMENT
  // for a malformed spec; FAILED_PRECONDITION for kVlm without an endpoint.
  absl::StatusOr<TrialResult> Run(const TrialSpec& spec);
  bool vlm_available() const { return vlm_server_ != nullptr; }

 private:
  EvalHarness() = default;
  struct Session;
  Session* Acquire();
  void Release(Session* s);

  HarnessOptions options_;
  std::unique_ptr<InProcessStack> stack_;
  std::unique_ptr<reasoner::ReasonerServiceImpl> geometry_reasoner_;
  std::unique_ptr<GrpcServer> geometry_server_;
  std::unique_ptr<reasoner::ReasonerServiceImpl> vlm_reasoner_;
  std::unique_ptr<GrpcServer> vlm_server_;
  std::shared_ptr<grpc::Channel> geometry_channel_;
  std::shared_ptr<grpc::Channel> vlm_channel_;
  std::mutex mu_;
  std::vector<std::unique_ptr<Session>> sessions_;
  std::vector<Session*> free_;
  std::condition_variable free_cv_;
};

// The instruction of a trial: "put the <class> in its zone" or "put every object in its zone".
std::string TrialInstruction(const TrialSpec& spec);

}  // namespace clasp::eval
