#pragma once
// The coordinator's stage interfaces (services/coordinator/stages.h) implemented as gRPC
// clients of the other services. One set per robot; a simulated robot is one simulator
// session, driven by the controller through that session's id.

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "clasp/v1/controller.grpc.pb.h"
#include "clasp/v1/coordinator.pb.h"
#include "clasp/v1/judger.grpc.pb.h"
#include "clasp/v1/perception.grpc.pb.h"
#include "clasp/v1/reasoner.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "grpcpp/channel.h"
#include "services/coordinator/modelled_latency.h"
#include "services/coordinator/stages.h"
#include "services/coordinator/task_manager.h"

namespace clasp::coordinator {

// Addresses (or in-process channels) of the five services.
struct ServiceChannels {
  std::shared_ptr<grpc::Channel> simulator;
  std::shared_ptr<grpc::Channel> controller;
  std::shared_ptr<grpc::Channel> perception;
  std::shared_ptr<grpc::Channel> reasoner;
  std::shared_ptr<grpc::Channel> judger;
};

// Captures RGB-D frames of a simulator session from its calibrated camera. The category
// zones are the robot's configuration, not something to observe: they come from the
// session's Reset answers (SetZones) and go into every Frame; a capture is one Render call.
class SimCamera final : public Camera {
 public:
  SimCamera(std::shared_ptr<grpc::Channel> simulator, std::string session_id, int width_px,
            int height_px, std::vector<Zone> zones = {});
  absl::StatusOr<Frame> Capture(absl::Time deadline, const CancelToken& cancel) override;

  // Replaces the zones later captures carry (after a Reset). Safe from any thread.
  void SetZones(std::vector<Zone> zones);
  std::vector<Zone> zones() const;

 private:
  std::unique_ptr<v1::SimulatorService::Stub> stub_;
  const std::string session_id_;
  const int width_px_;
  const int height_px_;
  mutable std::mutex mu_;
  std::vector<Zone> zones_;  // guarded by mu_
  int captures_ = 0;         // guarded by mu_
  // Kept across captures so that its image buffers are reused, not allocated (and faulted
  // in) per frame; a capture that finds it busy uses its own.
  std::mutex reply_mu_;
  v1::RenderResponse reply_;  // guarded by reply_mu_
};

class GrpcPerception final : public Perception {
 public:
  explicit GrpcPerception(std::shared_ptr<grpc::Channel> channel);
  absl::StatusOr<PerceptionResult> Perceive(const Frame& frame, const std::string& instruction,
                                            absl::Time deadline,
                                            const CancelToken& cancel) override;

 private:
  std::unique_ptr<v1::PerceptionService::Stub> stub_;
  // Kept across calls so that the frame's buffers are reused (see SimCamera::reply_).
  std::mutex request_mu_;
  v1::PerceiveRequest request_;  // guarded by request_mu_
};

class GrpcReasoner final : public Reasoner {
 public:
  explicit GrpcReasoner(std::shared_ptr<grpc::Channel> channel);
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id,
                                       const std::string& instruction, const FeedbackMemory& memory,
                                       absl::Time deadline, const CancelToken& cancel) override;

 private:
  std::unique_ptr<v1::ReasonerService::Stub> stub_;
};

class GrpcJudger final : public Judger {
 public:
  explicit GrpcJudger(std::shared_ptr<grpc::Channel> channel);
  absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after,
                                  const GraspDecision& decision, double final_finger_opening_m,
                                  const std::vector<Zone>& zones, absl::Time deadline,
                                  const CancelToken& cancel) override;
  // Sends the controller's outcome and message with the request (JudgeRequest fields 40, 41).
  absl::StatusOr<Judgement> JudgeExecution(const Scene& before, const Scene& after,
                                           const GraspDecision& decision,
                                           const ExecutionEvidence& execution,
                                           const std::vector<Zone>& zones, absl::Time deadline,
                                           const CancelToken& cancel) override;

 private:
  std::unique_ptr<v1::JudgerService::Stub> stub_;
};

// Drives the arm through ControllerService; `sim_session_id` names the simulated robot (empty
// for the controller's own arm).
class GrpcController final : public Controller {
 public:
  GrpcController(std::shared_ptr<grpc::Channel> channel, std::string sim_session_id);
  absl::StatusOr<ExecutionResult> ExecuteGrasp(const GraspDecision& decision,
                                               const CameraModel& camera, const cv::Mat& depth,
                                               const Zone& zone, const PlaceHints& place,
                                               const ExecutionCallbacks& callbacks,
                                               absl::Time deadline,
                                               const CancelToken& cancel) override;
  absl::Status Sleep(absl::Time deadline, const CancelToken& cancel) override;
  absl::Status Stop() override;
  // GetJointState: the arm's encoders as the controller reads them.
  absl::StatusOr<ArmReading> ReadArm(absl::Time deadline) override;

 private:
  std::unique_ptr<v1::ControllerService::Stub> stub_;
  const std::string session_id_;
};

// A simulator session as the coordinator configures its robot from it.
struct SimSession {
  std::string id;
  std::vector<Zone> zones;  // the category zones of its table, from its latest Reset
  // The simulator process that holds it (ResetResponse.simulator_instance): a restarted
  // simulator reuses session ids, so a re-attach checks this too.
  std::string simulator_instance;
  bool reattached = false;  // found again after a coordinator restart: its world is kept
};

// A simulated robot's session is remembered in a file (a ResetResponse holding only the
// session id and the zones) so that a restarted coordinator re-attaches to the same world
// and can resume the task it was running. Written atomically (a temporary file renamed).
absl::Status SaveSimSession(const std::string& path, const SimSession& session);
// The remembered session, if the file exists and the simulator still has that session
// (KeepAlive answers OK from the same simulator process): reattached = true. nullopt when
// there is no file, the simulator answers NOT_FOUND (the session expired) or is another
// process (it restarted: the world is gone, even if a new session has the same id);
// other errors (UNAVAILABLE while the simulator starts) are returned.
absl::StatusOr<std::optional<SimSession>> ReattachSimSession(
    const std::shared_ptr<grpc::Channel>& simulator, const std::string& path);

// Resets a simulated robot's world to the scene of a task (RobotSpec.sim_random/sim_spec).
class SimScenePreparer {
 public:
  SimScenePreparer(std::shared_ptr<grpc::Channel> simulator, std::string session_id);
  // Resets the session's world and returns its zones from the Reset answer (nullopt when the
  // spec carries no scene and nothing was reset); INVALID_ARGUMENT from the simulator for a
  // bad scene (the zones named "reset scene.zones[i]" if the answer's are malformed).
  absl::StatusOr<std::optional<std::vector<Zone>>> Prepare(const v1::RobotSpec& robot,
                                                           absl::Time deadline);
  // Creates a new simulator session with a one-object scene; returns its id and zones.
  static absl::StatusOr<SimSession> CreateSession(const std::shared_ptr<grpc::Channel>& simulator,
                                                  int camera_px);

 private:
  std::unique_ptr<v1::SimulatorService::Stub> stub_;
  const std::string session_id_;
};

// Keeps a simulator session alive for as long as this object lives (its robot's lifetime):
// KeepAlive at a third of the simulator's idle timeout (from its first answer), so that a
// robot left idle keeps its world while other clients create sessions. If the coordinator
// goes away the calls stop and the session expires, as an abandoned one should.
class SimSessionKeeper {
 public:
  SimSessionKeeper(std::shared_ptr<grpc::Channel> simulator, std::string session_id);
  ~SimSessionKeeper();  // stops the calls and joins
  SimSessionKeeper(const SimSessionKeeper&) = delete;
  SimSessionKeeper& operator=(const SimSessionKeeper&) = delete;

  // KeepAlive calls answered OK so far.
  int64_t kept_alive() const;

 private:
  void Run();

  std::unique_ptr<v1::SimulatorService::Stub> stub_;
  const std::string session_id_;
  mutable absl::Mutex mu_;
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  int64_t kept_alive_ ABSL_GUARDED_BY(mu_) = 0;
  std::thread thread_;
};

// The stages of one simulated robot (its own simulator session): its camera carries the
// session's zones, its `prepare` resets the session and hands the camera the new zones, and
// a SimSessionKeeper (held by `prepare`) keeps the session from expiring.
// `session_file` (may be empty: nothing remembered) is rewritten with the zones after every
// scene reset; a reattached session marks the robot's world as kept across the restart.
RobotStages SimRobotStages(const std::string& name, const SimSession& session,
                           const ServiceChannels& channels, int camera_px,
                           const std::string& session_file = "");

}  // namespace clasp::coordinator

namespace clasp::coordinator {

// What the coordinator binary (and clasp-stack) are configured with.
struct CoordinatorSetup {
  int sim_robots = 1;   // robots "sim-0" .. "sim-{n-1}", each its own simulator session
  int camera_px = 512;  // square observation size the robots capture at
  absl::Duration startup_timeout = absl::Seconds(60);  // waiting for the simulator
  TaskManagerOptions manager;
  // Benchmarks only: every robot's reasoner and judger wait this long first (a VLM's latency).
  std::optional<ModelledLatency> modelled_latency;
  // Robots built elsewhere (real arms from --robots_file: robot_config.h), served beside the
  // simulated ones. With any, sim_robots may be 0: no simulator is needed.
  std::vector<RobotStages> configured_robots;
};

// Creates one simulator session per simulated robot (retrying while the simulator is not
// up yet, within startup_timeout, or until *stop) and the task manager over them. Each
// robot's session is remembered in `<manager.data_dir>/robots/<robot>.session`; after a
// restart the robot re-attaches to it while the simulator still has it (its tasks may then
// resume), else gets a new one.
absl::StatusOr<std::unique_ptr<TaskManager>> BuildSimTaskManager(
    const ServiceChannels& channels, const CoordinatorSetup& setup,
    const std::atomic<bool>* stop = nullptr);

}  // namespace clasp::coordinator
