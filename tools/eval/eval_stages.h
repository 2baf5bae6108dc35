#pragma once
// Stage wrappers with which clasp-eval switches the closed loop's components on and off and
// plants faults, by choosing which stages the loop is given (services/coordinator/stages.h)
// rather than by flags inside the loop. Each wrapper is honest about what it removes:
//   - NoFeedbackJudger (J off): answers SUCCESS ("grasp fine") without looking, so no
//     diagnosis, rationale or correction ever reaches the reasoner; the loop still retries
//     from the after-frame Q, as Algorithm 1 does when GraspSuccess holds.
//   - NoCorrectionJudger (H off): the real judger's verdict and rationale, with the bounded
//     correction (Failure -> Shift -> Execute -> Check) zeroed, so the reasoner only avoids
//     the failed grasp instead of steering toward a corrected pose.
//   - DepthlessReasoner (P off): the reasoner sees the perceived masks, classes and 3D
//     centroids but not the depth image (no top-surface or face-tilt reading: the 3D
//     friction-cone check and the depth-derived width and closing height are off).
//   - CentroidAxisReasoner: the baseline an end-to-end VLM point typically gives: the jaws
//     centred on the mask centroid, closing across the principal axis, width from the
//     perceived extent; zone and category from the system's reasoner.
//   - BadGraspReasoner (fault): the system's decision moved off the object by `offset_m`
//     across the jaws, so the jaws close on nothing.
//   - PlantedVerdictJudger (fault): always SUCCESS, used to check that the report shows a
//     false verdict against ground truth.
//   - PlantedPlacementPerception (fault): from its second call on (the after-frames) reports
//     every object of the target's class at the centre of that class's zone, so the loop's
//     own PlacementOK claims a placement that did not happen.
//   - TruthRecordingController: after every ExecuteGrasp, reads the target's ground truth
//     (ScorePlacement) for the per-attempt confusion matrix; decides nothing.
//   - OraclePerception: the simulator's instance ids and labels instead of the geometric
//     pathway (oracle vs default perception).
// Thread-safe as the stages they wrap.

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "clasp/v1/perception.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "grpcpp/channel.h"
#include "services/coordinator/stages.h"

namespace clasp::eval {

class NoFeedbackJudger final : public coordinator::Judger {
 public:
  absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after,
                                  const GraspDecision& decision, double final_finger_opening_m,
                                  const std::vector<Zone>& zones, absl::Time deadline,
                                  const coordinator::CancelToken& cancel) override;
};

class NoCorrectionJudger final : public coordinator::Judger {
 public:
  explicit NoCorrectionJudger(std::shared_ptr<coordinator::Judger> inner)
      : inner_(std::move(inner)) {}
  absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after,
                                  const GraspDecision& decision, double final_finger_opening_m,
                                  const std::vector<Zone>& zones, absl::Time deadline,
                                  const coordinator::CancelToken& cancel) override;

 private:
  std::shared_ptr<coordinator::Judger> inner_;
};

class PlantedVerdictJudger final : public coordinator::Judger {
 public:
  absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after,
                                  const GraspDecision& decision, double final_finger_opening_m,
                                  const std::vector<Zone>& zones, absl::Time deadline,
                                  const coordinator::CancelToken& cancel) override;
};

class DepthlessReasoner final : public coordinator::Reasoner {
 public:
  explicit DepthlessReasoner(std::shared_ptr<coordinator::Reasoner> inner)
      : inner_(std::move(inner)) {}
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const std::string& instruction,
                                       const coordinator::FeedbackMemory& memory,
                                       absl::Time deadline,
                                       const coordinator::CancelToken& cancel) override;

 private:
  std::shared_ptr<coordinator::Reasoner> inner_;
};

class CentroidAxisReasoner final : public coordinator::Reasoner {
 public:
  explicit CentroidAxisReasoner(std::shared_ptr<coordinator::Reasoner> inner)
      : inner_(std::move(inner)) {}
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const std::string& instruction,
                                       const coordinator::FeedbackMemory& memory,
                                       absl::Time deadline,
                                       const coordinator::CancelToken& cancel) override;

 private:
  std::shared_ptr<coordinator::Reasoner> inner_;
};

class BadGraspReasoner final : public coordinator::Reasoner {
 public:
  BadGraspReasoner(std::shared_ptr<coordinator::Reasoner> inner, double offset_m)
      : inner_(std::move(inner)), offset_m_(offset_m) {}
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const std::string& instruction,
                                       const coordinator::FeedbackMemory& memory,
                                       absl::Time deadline,
                                       const coordinator::CancelToken& cancel) override;

 private:
  std::shared_ptr<coordinator::Reasoner> inner_;
  double offset_m_;
};

class PlantedPlacementPerception final : public coordinator::Perception {
 public:
  PlantedPlacementPerception(std::shared_ptr<coordinator::Perception> inner, ObjectClass target)
      : inner_(std::move(inner)), target_(target) {}
  absl::StatusOr<coordinator::PerceptionResult> Perceive(
      const coordinator::Frame& frame, const std::string& instruction, absl::Time deadline,
      const coordinator::CancelToken& cancel) override;

 private:
  std::shared_ptr<coordinator::Perception> inner_;
  const ObjectClass target_;
  std::mutex mu_;
  int calls_ = 0;
};

// Ground truth of the target after one executed attempt.
struct AttemptTruth {
  bool in_correct_zone = false;
  bool removed = false;  // off the table
  double iou = 0.0;
};

class TruthRecordingController final : public coordinator::Controller {
 public:
  TruthRecordingController(std::shared_ptr<coordinator::Controller> inner,
                           std::shared_ptr<grpc::Channel> simulator, std::string session_id);
  // The simulator id of the object whose truth is read after each attempt (0 = none).
  void SetTarget(int sim_object_id);
  absl::StatusOr<coordinator::ExecutionResult> ExecuteGrasp(
      const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
      const Zone& zone, const coordinator::PlaceHints& place,
      const coordinator::ExecutionCallbacks& callbacks, absl::Time deadline,
      const coordinator::CancelToken& cancel) override;
  absl::Status Sleep(absl::Time deadline, const coordinator::CancelToken& cancel) override {
    return inner_->Sleep(deadline, cancel);
  }
  absl::Status Stop() override { return inner_->Stop(); }
  // One entry per ExecuteGrasp call that returned OK, in call order.
  std::vector<AttemptTruth> truths() const;

 private:
  std::shared_ptr<coordinator::Controller> inner_;
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  const std::string session_id_;
  mutable std::mutex mu_;
  int target_ = 0;
  std::vector<AttemptTruth> truths_;
};

class OraclePerception final : public coordinator::Perception {
 public:
  OraclePerception(std::shared_ptr<grpc::Channel> simulator,
                   std::shared_ptr<grpc::Channel> perception, std::string session_id);
  absl::StatusOr<coordinator::PerceptionResult> Perceive(
      const coordinator::Frame& frame, const std::string& instruction, absl::Time deadline,
      const coordinator::CancelToken& cancel) override;

 private:
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  std::unique_ptr<v1::PerceptionService::Stub> perception_;
  const std::string session_id_;
};

// The simulator's ground truth of one object (ScorePlacement); `zone` empty = its category's.
absl::StatusOr<AttemptTruth> ScoreObject(v1::SimulatorService::Stub& sim,
                                         const std::string& session_id, int object_id);

}  // namespace clasp::eval
