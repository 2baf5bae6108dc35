#pragma once
// ArmRegistry: the controller's arms, one per simulator session (created on first use by a
// factory, released once idle), and the rule that an arm runs one motion at a time. The gRPC
// adapter only translates: it looks a session's arm up here, and runs and stops motions
// through it. A real arm is the single arm its factory hands out.

#include <cstddef>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "services/controller/arm.h"
#include "services/controller/executor.h"
#include "services/controller/motion_controller.h"
#include "services/controller/motion_plan.h"

namespace clasp::controller {

// Returns the connected arm for a simulator session id (a real arm's factory ignores it); an
// error is passed on to the caller of ArmRegistry::Acquire.
using ArmFactory = std::function<absl::StatusOr<std::unique_ptr<Arm>>(const std::string&)>;

// Simulator ids are short ("session-12"); a longer one is refused before it is echoed back.
inline constexpr std::size_t kMaxSessionIdBytes = 128;

struct ArmRegistryOptions {
  std::string default_session;  // used when a lookup names no session
  // An arm no lease has held for this long is released (a simulated arm closes its step
  // stream and its thread) when another session's arm is next looked up; it is created again
  // on its next use. Zero: never (a real arm, opened once at startup).
  absl::Duration arm_idle_timeout = absl::ZeroDuration();
  ExecutorOptions executor;  // of every motion
  // The idle rule's clock (tests step their own).
  std::function<absl::Time()> clock = [] { return absl::Now(); };
};

class ArmRegistry {
 private:
  struct Slot;

 public:
  // A session's arm, held: while any copy of a lease exists, the arm is not released as idle.
  class Lease {
   public:
    Arm& arm() const;

   private:
    friend class ArmRegistry;
    explicit Lease(std::shared_ptr<Slot> slot) : slot_(std::move(slot)) {}
    std::shared_ptr<Slot> slot_;
  };

  // A motion on the arm's MotionController with the run's controls (deadline, cancel flag).
  using Motion =
      std::function<absl::StatusOr<ExecutionResult>(MotionController&, const RunControl&)>;

  ArmRegistry(ArmFactory factory, ArmRegistryOptions options);
  // Releases every arm (Arm::Release; its errors are ignored). No lease may outlive it.
  ~ArmRegistry();
  ArmRegistry(const ArmRegistry&) = delete;
  ArmRegistry& operator=(const ArmRegistry&) = delete;

  // The arm of `session_id` (empty: options.default_session), created by the factory on its
  // first use, and marks it used now. First releases the other sessions' arms that no lease
  // holds and that were unused for longer than arm_idle_timeout. INVALID_ARGUMENT
  // ("sim_session_id: N bytes, at most 128") for an id longer than kMaxSessionIdBytes; the
  // factory's error when it fails (nothing is kept then, so the next lookup tries again).
  absl::StatusOr<Lease> Acquire(const std::string& session_id);

  // Runs `motion` on a MotionController over the lease's arm with `planner` and the options'
  // executor. One motion at a time per arm: FAILED_PRECONDITION ("the arm is busy with another
  // motion") while another runs on it, without touching the arm; else the motion's result.
  absl::StatusOr<ExecutionResult> RunMotion(const Lease& lease, const PlannerConfig& planner,
                                            const RunControl& control, const Motion& motion);

  // Halts the lease's arm now, from any thread: a running motion through its executor (the
  // motion then ends ABORTED), an idle arm directly (Arm::Halt). Returns the halt's status.
  absl::Status Stop(const Lease& lease);

  // Arms held now (created and not yet released).
  std::size_t size() const;

 private:
  const ArmFactory factory_;
  const ArmRegistryOptions options_;
  // std::mutex rather than absl::Mutex: Debian's abseil is not built with TSan, which then
  // cannot see the ordering an absl::Mutex gives (scripts/sanitize tsan).
  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<Slot>> slots_;  // guarded by mu_
};

}  // namespace clasp::controller
