#pragma once
// The paper's Algorithm 1 (the asynchronous closed loop) over the abstract stages:
//
//   P = none, F = none
//   for attempt in 1..M:
//     if P is none: (P, G) = DetectAndReason(Capture())   else: G = ReasonOnly(P, F)
//     if P is none: break                                  # target not found
//     g = ExtractGrasp(P, G); x = Pix2Base(g.center)        # Pix2Base inside the controller
//     t = PlaceTarget(g.label); if t is none: continue
//     if not ExecuteGrasp(x, g.angle, t): continue
//     Q = DetectOnly(Capture())
//     if Q is none or PlacementOK(t, g.label): break        # done
//     if not GraspSuccess(P, Q): F = JudgerFeedback(P, Q)
//     P = Q
//   ArmSleep()
//
// Pick-and-place runs it once; sort-the-table runs it once per object still outside its zone
// (ArmSleep once at the very end). With LoopOptions::use_table_model (issue 11,
// docs/TABLE_MODEL.md) the sort keeps object tracks across frames (table_model.h): objects
// done, given up or deferred are known by their tracks, the whole table is observed again
// once no object seems left (displaced placements go back in the queue), and the task's
// objects and counts are the tracks of that final observation.
// GraspSuccess/JudgerFeedback are one Judge call: its verdict SUCCESS means the grasp was fine;
// otherwise its rationale and correction join the feedback memory F (kept for the whole object,
// oldest first). A judge verdict OBJECT_REMOVED ends the object like "Q is none".
//
// Policies. STREAMING runs every stage in turn on the calling thread. ASYNC overlaps stages
// with the arm on a worker pool: the after-image Q is captured and perceived as soon as the
// arm no longer hides the table (RobotStages::view_clear_after) while the motion finishes, and
// in sort-the-table the NEXT object is perceived-and-reasoned while the current one is carried.
// Both policies decide from the same observations, so they take the same decisions on the
// same (deterministic) stage outputs; only timing differs:
//   - the next object is planned from the current object's before-frame P (the arm at rest),
//     never from a frame captured mid-motion, whose content would depend on timing (the arm
//     can hide objects); STREAMING makes the same plan after the placement. Both confirm it
//     against Q: if its target moved, or it found nothing while Q shows an object to sort,
//     the next object is planned from Q instead;
//   - the judge always compares P with Q (Algorithm 1's GraspSuccess/JudgerFeedback(P, Q)).
//     An earlier version judged a frame captured when transport began, which made ASYNC's
//     verdicts depend on where the arm happened to be.
// Speculation that a later result makes stale is cancelled (the next-object plan when the
// current object needs another attempt) and reported as a speculation_discarded event.

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/common/grasp.h"
#include "services/common/language/instruction.h"
#include "services/coordinator/artifacts.h"
#include "services/coordinator/cancel.h"
#include "services/coordinator/placement.h"
#include "services/coordinator/stage_call.h"
#include "services/coordinator/stages.h"
#include "services/coordinator/task_event.h"
#include "services/coordinator/worker_pool.h"

namespace clasp::coordinator {

enum class Policy { kStreaming = 0, kAsync = 1 };
const char* PolicyName(Policy policy);  // "streaming", "async"

// Per-call time limits of each stage (each call also stops at the task deadline).
struct StageTimeouts {
  absl::Duration capture = absl::Seconds(10);
  absl::Duration perceive = absl::Seconds(60);
  absl::Duration reason = absl::Seconds(180);
  absl::Duration judge = absl::Seconds(180);
  absl::Duration execute = absl::Seconds(180);
  absl::Duration sleep = absl::Seconds(60);
};

struct LoopOptions {
  Policy policy = Policy::kAsync;
  int max_attempts = 3;  // M of Algorithm 1, per object, >= 1
  int max_objects = 30;  // sort-the-table: at most this many per-object loops
  StageTimeouts timeouts;
  RetryPolicy retry;
  absl::Time deadline = absl::InfiniteFuture();  // whole task
  std::string task_id;                           // copied into every event
  // A pick-and-place resumed after a coordinator restart: the attempts its interrupted run
  // spent (those that moved the arm, resume.h) stay spent, so this run numbers its attempts
  // from here to max_attempts (none left: the object ends with its attempts exhausted).
  // Sort-the-table ignores it: every object left outside its zone gets a full budget.
  int first_attempt = 1;
  // Sort-the-table (issue 11): keep a table model (table_model.h) of object tracks across
  // frames; objects done or given up are known by their tracks, the whole table is observed
  // again when no object seems left, and the task's objects and counts are the tracks of that
  // final observation. False: the older per-frame bookkeeping (perception ids, one result
  // per loop), for comparisons.
  bool use_table_model = true;
  // A single pick-and-place whose target has no feasible grasp (its neighbours block every
  // finger footprint) moves up to this many blocking neighbours to their own zones first,
  // then plans the target again (issue 11, "makes room"); 0 never moves another object.
  // Sort-the-table makes room by deferring instead (the others first, then the object).
  int max_room_moves = 2;
  // Receives every attempt's before/after frames and decisions (may be null). Must outlive
  // the call.
  AttemptRecorder* artifacts = nullptr;
};

enum class ObjectOutcome {
  kPlaced = 0,         // PlacementOK held
  kTargetNotFound,     // P = none (sort-the-table: nothing left outside its zone)
  kObjectRemoved,      // Q = none after an attempt, or the judge said OBJECT_REMOVED
  kAttemptsExhausted,  // M attempts without placement
};
const char* ObjectOutcomeName(ObjectOutcome outcome);

// Named outcome of one ExecuteGrasp: the controller's own (ExecutionResult::outcome, decided
// from the arm's signals: "completed", "closed_on_nothing", "slipped_in_lift",
// "slipped_in_transport", "release_blocked", "motion_stopped", "motion_failed"), else inferred
// from what it reported (the finger opening after closing, each phase's result, its message).
// Never "success": whether the object was placed is for the after-image to tell.
const char* ExecutionOutcomeName(const ExecutionResult& result);

// What one attempt decided; the policy-independent record of a run.
struct AttemptRecord {
  int object_index = 0;      // 1-based
  int attempt = 0;           // 1-based
  bool reason_only = false;  // G came from ReasonOnly(P, F) rather than DetectAndReason
  int target_id = 0;
  GraspDecision decision;
  int memory_size = 0;  // |F| the reasoner saw
  std::string zone;     // place target; empty when none
  bool executed = false;
  bool execution_success = false;
  // What the motion came to, from the arm's own signals (ExecutionOutcomeName); empty if not
  // run.
  std::string execution_outcome;
  bool target_seen_after = false;  // Q is not none
  bool placement_ok = false;
  bool judged = false;
  Verdict verdict = Verdict::kUnspecified;
  // Compact, timing-free text of every field above (for logs and policy comparisons).
  std::string DebugString() const;
};

struct ObjectResult {
  int object_index = 0;
  ObjectClass label = ObjectClass::kUnknown;
  int target_id = 0;
  ObjectOutcome outcome = ObjectOutcome::kTargetNotFound;
  int attempts = 0;
  // Wall time of this object: from the end of the previous object (or the task start) to the
  // end of this object's loop, so the objects' times add up to the task's (less ArmSleep).
  absl::Duration elapsed;
};

struct LoopResult {
  language::TaskKind kind = language::TaskKind::kPickAndPlace;
  bool succeeded = false;  // pick-and-place: placed; sort: nothing left outside and all placed
  std::string summary;     // one human-readable sentence, e.g. "placed hammer in tools"
  std::vector<ObjectResult> objects;
  std::vector<AttemptRecord> attempts;
  absl::Duration elapsed;
};

// Runs the task `instruction` on `stages` to completion, emitting an event after every step to
// `sink` (may be null; must be thread-safe under ASYNC). `pool` runs ASYNC background work;
// if null, ASYNC makes a private 3-thread pool (judgement, next-object plan
// and the after-release observation can run at once). A failed task is still an OK result with
// succeeded = false. Errors: INVALID_ARGUMENT for empty stages or max_attempts < 1; CANCELLED
// when `cancel` fires (checked before every step and inside stage calls; ArmSleep is skipped);
// DEADLINE_EXCEEDED when options.deadline passes; a stage's own error (after retries), its
// message prefixed with the stage name ("reasoner: unavailable after 4 tries: ...").
absl::StatusOr<LoopResult> RunClosedLoop(const RobotStages& stages, const std::string& instruction,
                                         const LoopOptions& options, EventSink* sink,
                                         WorkerPool* pool, const CancelToken& cancel);

}  // namespace clasp::coordinator
