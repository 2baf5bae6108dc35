#include "services/coordinator/closed_loop.h"

#include <algorithm>
#include <atomic>
#include <limits>

#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "opencv2/imgproc.hpp"
#include "services/common/cell/cell.h"
#include "services/common/status_macros.h"
#include "services/coordinator/coordinator_metrics.h"
#include "services/coordinator/table_model.h"

namespace clasp::coordinator {

const char* PolicyName(Policy policy) {
  return policy == Policy::kStreaming ? "streaming" : "async";
}

const char* ObjectOutcomeName(ObjectOutcome outcome) {
  switch (outcome) {
    case ObjectOutcome::kPlaced:
      return "placed";
    case ObjectOutcome::kTargetNotFound:
      return "target_not_found";
    case ObjectOutcome::kObjectRemoved:
      return "object_removed";
    case ObjectOutcome::kAttemptsExhausted:
      return "attempts_exhausted";
  }
  return "unknown";
}

const char* ExecutionOutcomeName(const ExecutionResult& result) {
  // The controller's own outcome, from the arm's signals (issue 11). COMPLETED is taken only
  // for a motion carried out: a controller that reports none, or COMPLETED for a failed
  // motion, is read from its fields below.
  if (result.outcome != ExecutionOutcome::kUnspecified &&
      (result.outcome != ExecutionOutcome::kCompleted || result.success)) {
    return ExecutionOutcomeLabel(result.outcome);
  }
  if (!result.success) {
    const bool guard = result.message.find("contact") != std::string::npos ||
                       result.message.find("torque") != std::string::npos ||
                       result.message.find("stall") != std::string::npos;
    return guard ? "motion_stopped" : "motion_failed";
  }
  // The controller's own verdict at CLOSE (fingers at their stop), or no opening at all.
  if (result.final_finger_opening_m <= 0.0 ||
      result.message.find("closed on nothing") != std::string::npos) {
    return "closed_on_nothing";
  }
  for (const PhaseReport& p : result.phases) {
    if (p.phase == MotionPhase::kRelease && !p.ok) return "release_blocked";
  }
  return "completed";
}

namespace {

// What a scene holds, for "target not found": "8 objects (banana, 2 lego, ...)", classes in
// name order, unknown ones counted as "unrecognised".
std::string SceneContents(const Scene& scene) {
  if (scene.objects.empty()) return "nothing on the table";
  std::map<std::string, int> counts;
  for (const ObjectInstance& o : scene.objects) {
    ++counts[o.best_class == ObjectClass::kUnknown ? "unrecognised"
                                                   : ObjectClassName(o.best_class)];
  }
  std::vector<std::string> parts;
  for (const auto& [name, n] : counts) parts.push_back(n == 1 ? name : absl::StrCat(n, " ", name));
  return absl::StrCat(scene.objects.size(), scene.objects.size() == 1 ? " object (" : " objects (",
                      absl::StrJoin(parts, ", "), ")");
}

std::string DecisionSummary(const GraspDecision& g) {
  return absl::StrFormat(
      "target=%d class=%s centre_px=(%.2f,%.2f) angle_rad=%.4f width_m=%.4f zone=%s", g.target_id,
      ObjectClassName(g.target_class), g.grasp.center_px().x(), g.grasp.center_px().y(),
      g.grasp.angle_rad(), g.width_m, g.zone);
}

}  // namespace

std::string AttemptRecord::DebugString() const {
  return absl::StrFormat(
      "object=%d attempt=%d reason_only=%d memory=%d [%s] place=%s executed=%d ok=%d "
      "outcome=%s seen=%d placed=%d judged=%d verdict=%s",
      object_index, attempt, reason_only, memory_size, DecisionSummary(decision),
      zone.empty() ? "none" : zone, executed, execution_success,
      execution_outcome.empty() ? "none" : execution_outcome, target_seen_after, placement_ok,
      judged, VerdictName(verdict));
}

namespace {

// The loop's P (and Q): a perception plus the tracked target in it, with the frame it came from.
struct Detection {
  Frame frame;
  PerceptionResult perception;
  int target_id = 0;
  ObjectClass label = ObjectClass::kUnknown;
  std::string reason_instruction;  // what the reasoner is told for this object
};

// DetectAndReason's answer for the next object (sort-the-table speculation).
struct NextPlan {
  bool found = false;  // some object is still outside its zone
  Detection detection;
  GraspDecision decision;
};

// ASYNC, sort-the-table: the next object's plan, started when the current object's transport
// begins. It is made from the current object's before-frame P (the arm at rest, nothing
// occluded) rather than from a frame captured mid-motion, so it does not depend on when it
// runs: STREAMING makes the same plan from the same P after the placement, and both policies
// confirm it against the after-frame Q the same way (ConfirmNextPlan).
struct Speculation {
  CancelToken token;
  std::future<absl::StatusOr<NextPlan>> next;
};

// ASYNC: Q = DetectOnly(Capture()) started when the gripper has released the object.
struct EarlyObservation {
  CancelToken token;
  std::future<absl::StatusOr<std::pair<Frame, PerceptionResult>>> result;
};

enum class Step { kContinue, kBreak };

class Runner {
 public:
  Runner(const RobotStages& stages, const std::string& instruction, const LoopOptions& options,
         EventSink* sink, WorkerPool* pool, const CancelToken& cancel)
      : stages_(stages),
        instruction_(instruction),
        intent_(language::ReadTaskIntent(instruction)),
        options_(options),
        sink_(sink),
        pool_(pool),
        cancel_(cancel) {}

  absl::StatusOr<LoopResult> Run();

 private:
  struct AttemptState {
    std::optional<Detection> p;
    std::optional<GraspDecision> adopted;  // G speculated by ASYNC for the first attempt
    FeedbackMemory memory;
    ObjectOutcome outcome = ObjectOutcome::kAttemptsExhausted;
    // Given up because a stage said it cannot be handled (no feasible grasp, unreachable).
    bool cannot_handle = false;
  };

  bool sorting() const { return intent_.kind == language::TaskKind::kSortTable; }

  void Emit(TaskEvent e) {
    if (e.end == absl::InfinitePast()) e.end = absl::Now();
    ObserveStage(e);  // stage timings for /metrics, with or without a sink
    if (sink_ == nullptr) return;
    e.task_id = options_.task_id;
    sink_->Emit(std::move(e));
  }
  static TaskEvent MakeEvent(EventStage stage, int object_index, int attempt, absl::Time start,
                             bool speculative) {
    TaskEvent e;
    e.stage = stage;
    e.object_index = object_index;
    e.attempt = attempt;
    e.start = start;
    e.speculative = speculative;
    return e;
  }
  static void SetStatus(TaskEvent& e, const absl::Status& s) {
    e.code = s.code();
    e.message = std::string(s.message());
  }

  // Cancellation and the task deadline, checked before every step.
  absl::Status CheckProgress(const char* step) const {
    if (cancel_.cancelled()) return absl::CancelledError(absl::StrCat("cancelled before ", step));
    if (absl::Now() >= options_.deadline) {
      return absl::DeadlineExceededError(absl::StrCat("task deadline passed before ", step));
    }
    return absl::OkStatus();
  }

  // Stage wrappers: deadline, retries, one event each.
  absl::StatusOr<Frame> Capture(int obj, int attempt, const CancelToken& token, bool spec);
  absl::StatusOr<PerceptionResult> Perceive(const Frame& frame, int obj, int attempt,
                                            const CancelToken& token, bool spec);
  absl::StatusOr<GraspDecision> Reason(const Detection& p, const FeedbackMemory& memory, int obj,
                                       int attempt, const CancelToken& token, bool spec);
  absl::StatusOr<Judgement> Judge(const Detection& before, const PerceptionResult& after,
                                  const GraspDecision& g, double opening_m,
                                  ExecutionOutcome outcome, int obj, int attempt,
                                  const CancelToken& token, bool spec);

  // The target in a fresh perception: the instruction's object, or (sorting) the first object
  // outside its zone whose id is not excluded.
  std::optional<Detection> Select(const Frame& frame, const PerceptionResult& perception,
                                  const std::set<int>& exclude) const;

  // Sort-the-table: RunObject for each object still outside its zone, up to max_objects;
  // *nothing_left once perception finds none.
  absl::Status SortTable(absl::Time start, LoopResult& result, bool* nothing_left);
  // result.succeeded and result.summary from its objects.
  void Summarise(bool nothing_left, LoopResult& result) const;
  absl::StatusOr<ObjectResult> RunObject(int obj, std::optional<NextPlan> initial,
                                         const std::set<int>& exclude,
                                         std::optional<NextPlan>* next_out);
  absl::StatusOr<Step> RunAttempt(int obj, int attempt, AttemptState& s,
                                  const std::set<int>& exclude, AttemptRecord& rec,
                                  std::optional<NextPlan>* next_out, bool* recorded);

  // One attempt's motion and what came with it (RunAttempt's steps below).
  struct Execution {
    absl::StatusOr<ExecutionResult> result;
    bool motion_started = false;              // a phase was reported: the arm was driven
    std::shared_ptr<Speculation> spec;        // ASYNC sort: the next object's plan
    std::shared_ptr<EarlyObservation> early;  // ASYNC: Q, started once the view cleared
    Eigen::Vector2d p_BPlace_xy = Eigen::Vector2d::Zero();  // where the object is put (B)
  };
  // ArmSleep, with a sleep event: the arm out of the camera's view.
  absl::Status SleepArm(int obj, int attempt);
  // Sorting gives up an object that cannot be handled; a single task ends with the error.
  absl::StatusOr<Step> GiveUpOr(AttemptState& s, const absl::Status& status) const;
  // DetectAndReason's answer to a failed Reason: make room and plan the target again (a
  // single task), else GiveUpOr.
  absl::StatusOr<std::optional<Step>> RoomOrGiveUp(int obj, int attempt, AttemptState& s,
                                                   const std::set<int>& exclude, AttemptRecord& rec,
                                                   GraspDecision* g, bool* recorded,
                                                   const absl::Status& why);
  // A single task's target in `p` has no feasible grasp (`why`): moves the neighbour that
  // blocks it to that neighbour's zone. True when the arm moved an object (the target is
  // then observed and planned again); false when no neighbour could be moved or the room
  // budget is spent (the task ends with `why`).
  absl::StatusOr<bool> MakeRoom(int obj, int attempt, const Detection& p, const absl::Status& why);
  // A neighbour of the target and its mask's distance from the target's, pixels.
  using Neighbour = std::pair<const ObjectInstance*, double>;
  // The target's neighbours in `p` that could block its fingers, nearest first.
  std::vector<Neighbour> NearNeighbours(const Detection& p) const;
  // `near` with the neighbour that alone blocks every grasp on the target first.
  absl::StatusOr<std::vector<Neighbour>> BlockerFirst(const Detection& p,
                                                      const std::vector<Neighbour>& near);
  // (P, G) = DetectAndReason(Capture()) if P is none, else G = ReasonOnly(P, F), into *g.
  // A Step when the attempt ends here (target not found, or an object given up).
  absl::StatusOr<std::optional<Step>> DetectAndReason(int obj, int attempt, AttemptState& s,
                                                      const std::set<int>& exclude,
                                                      AttemptRecord& rec, GraspDecision* g,
                                                      bool* recorded);
  // ExecuteGrasp toward `zone`; under ASYNC (sorting) the next object is planned while this
  // one is carried, and Q is captured once the arm no longer hides the zone.
  Execution Execute(int obj, int attempt, const Detection& p, const GraspDecision& g,
                    const Zone& zone, const std::set<int>& next_exclude);
  // Q = DetectOnly(Capture()) (or the early observation), then done if Q is none or
  // PlacementOK(t, label); else the judge's verdict and P = Q.
  absl::StatusOr<Step> ObserveAndConclude(int obj, int attempt, AttemptState& s, AttemptRecord& rec,
                                          const GraspDecision& g, ObjectClass label,
                                          const Zone& zone, const std::set<int>& next_exclude,
                                          Execution& x, std::optional<NextPlan>* next_out);
  // GraspSuccess(P, Q) / JudgerFeedback(P, Q) for an object seen but not placed; P = Q.
  absl::StatusOr<Step> JudgeAndObserve(int obj, int attempt, AttemptState& s, AttemptRecord& rec,
                                       const GraspDecision& g, ObjectClass label, double opening_m,
                                       Frame frame_q, PerceptionResult q, int q_id);

  // Hands the attempt's frames and decisions to options_.artifacts (when set).
  void RecordBefore(int obj, int attempt, const Detection& p, const GraspDecision& g,
                    const AttemptRecord& rec, const Zone* zone) const;
  void RecordAfter(int obj, int attempt, const Frame& frame_q, const PerceptionResult& q, int q_id,
                   bool placed, double opening_m, const Judgement* judgement) const;

  // DetectAndReason for the next object from `before`, the frame the current object was
  // planned on, without the objects in `exclude` (the current one among them).
  absl::StatusOr<NextPlan> PlanNext(const Detection& before, const std::set<int>& exclude,
                                    int next_obj, const CancelToken& token, bool spec);
  // The plan stands if its target is still where it was planned in Q; otherwise (or if it
  // found nothing while Q shows an object to sort) the next object is planned from Q.
  absl::StatusOr<NextPlan> ConfirmNextPlan(NextPlan plan, const Frame& frame_q,
                                           const PerceptionResult& q, const std::set<int>& exclude,
                                           int next_obj);
  std::shared_ptr<Speculation> StartSpeculation(const Detection& before, std::set<int> exclude,
                                                int next_obj);
  std::shared_ptr<EarlyObservation> ObserveAfterRelease(int obj, int attempt);
  void DiscardNext(const std::shared_ptr<Speculation>& spec, int obj, int attempt,
                   const std::string& why);
  void DrainSpeculation();

  const RobotStages& stages_;
  const std::string instruction_;
  const language::TaskIntent intent_;
  const LoopOptions options_;
  EventSink* const sink_;
  WorkerPool* pool_;
  const CancelToken cancel_;
  std::vector<AttemptRecord> attempts_;
  std::string last_seen_;  // SceneContents of the last perceived scene, for the summary
  int room_moves_ = 0;     // neighbours moved out of the target's way
  std::vector<std::string> room_made_;  // "moved the lego to the blocks zone", for the summary

  // Sort-the-table with options_.use_table_model: the tracks of the table's objects. Touched
  // by the calling thread only (background plans get exclusion sets computed beforehand), at
  // the same points under both policies, so both decide alike.
  bool tracking() const { return sorting() && options_.use_table_model; }
  // Perception ids of observation `image_id` the sort must not pick (tracks done, given up,
  // lost, and `also_track`); without the table model, `fallback`.
  std::set<int> Excluded(const std::string& image_id, const std::set<int>& fallback,
                         int also_track) const {
    return tracking() ? model_.ExcludedIds(image_id, also_track) : fallback;
  }
  // Takes an observation into the table model; `hint_id`: the handled object in it (0: none).
  void ObserveTable(const Frame& frame, const PerceptionResult& p, int hint_id) {
    if (!tracking()) return;
    model_.set_table_surface_z_m(cell::DefaultCell().table.surface_z_m);
    model_.Observe(p.image_id.empty() ? frame.image_id : p.image_id, p.scene, frame.zones,
                   hint_id != 0 ? handled_track_ : 0, hint_id, &frame.camera, frame.depth);
  }
  // The loop starts (or ends) on the track of `d`'s target.
  void BeginHandling(int obj, const Detection& d);
  // Returns true when the object was deferred: it cannot be handled now (its neighbours may
  // block every grasp), so the sort handles the others first and comes back to it once.
  bool EndHandling(const ObjectResult& r, bool cannot_handle);
  // Sort-the-table's end: the whole table observed again. True when an object is still to be
  // sorted (an earlier placement displaced, an object not seen before).
  absl::StatusOr<bool> VerifyTable(int obj);
  // result.objects from the tracks of the final observation.
  void ObjectsFromTracks(LoopResult& result) const;
  TableModel model_;
  int handled_track_ = 0;                        // the track the current loop works on
  std::map<int, absl::Duration> track_elapsed_;  // per track, over all its loops
  std::map<int, int> track_first_object_;        // per track, its first loop's object index

  std::mutex spec_mu_;
  std::vector<std::shared_ptr<Speculation>> outstanding_;
};

absl::StatusOr<Frame> Runner::Capture(int obj, int attempt, const CancelToken& token, bool spec) {
  const absl::Time start = absl::Now();
  absl::StatusOr<Frame> frame =
      CallStage("camera", options_.timeouts.capture, options_.deadline, options_.retry, token,
                [&](absl::Time deadline) { return stages_.camera->Capture(deadline, token); });
  TaskEvent e = MakeEvent(EventStage::kCapture, obj, attempt, start, spec);
  if (frame.ok()) {
    e.server_compute_s = frame->server_compute_s;
    e.image_ids = {frame->image_id};
    e.decision = absl::StrCat(frame->rgb.cols, "x", frame->rgb.rows, " rgb, ", frame->zones.size(),
                              " zones");
  }
  SetStatus(e, frame.status());
  Emit(std::move(e));
  return frame;
}

absl::StatusOr<PerceptionResult> Runner::Perceive(const Frame& frame, int obj, int attempt,
                                                  const CancelToken& token, bool spec) {
  const absl::Time start = absl::Now();
  absl::StatusOr<PerceptionResult> result =
      CallStage("perception", options_.timeouts.perceive, options_.deadline, options_.retry, token,
                [&](absl::Time deadline) -> absl::StatusOr<PerceptionResult> {
                  absl::StatusOr<PerceptionResult> r =
                      stages_.perception->Perceive(frame, instruction_, deadline, token);
                  // NOT_FOUND means "no candidate": an empty, valid answer.
                  if (r.status().code() == absl::StatusCode::kNotFound) {
                    PerceptionResult empty;
                    empty.image_id = frame.image_id;
                    return empty;
                  }
                  return r;
                });
  TaskEvent e = MakeEvent(EventStage::kPerceive, obj, attempt, start, spec);
  e.inputs = absl::StrCat("image ", frame.image_id, ", instruction \"", instruction_, "\"");
  e.image_ids = {frame.image_id};
  if (result.ok()) {
    if (result->image_id.empty()) result->image_id = frame.image_id;
    e.server_compute_s = result->server_compute_s;
    e.decision = absl::StrCat(result->scene.objects.size(), " objects, candidates [",
                              absl::StrJoin(result->candidate_ids, ","), "]");
  }
  SetStatus(e, result.status());
  Emit(std::move(e));
  return result;
}

absl::StatusOr<GraspDecision> Runner::Reason(const Detection& p, const FeedbackMemory& memory,
                                             int obj, int attempt, const CancelToken& token,
                                             bool spec) {
  const absl::Time start = absl::Now();
  absl::StatusOr<GraspDecision> g =
      CallStage("reasoner", options_.timeouts.reason, options_.deadline, options_.retry, token,
                [&](absl::Time deadline) {
                  return stages_.reasoner->Reason(p.perception.scene, p.target_id,
                                                  p.reason_instruction, memory, deadline, token);
                });
  TaskEvent e = MakeEvent(EventStage::kReason, obj, attempt, start, spec);
  e.inputs = absl::StrCat("target ", p.target_id, " (", ObjectClassName(p.label), "), ",
                          memory.size(), " feedback item(s), \"", p.reason_instruction, "\"");
  e.image_ids = {p.perception.image_id};
  if (g.ok()) {
    e.server_compute_s = g->server_compute_s;
    e.decision = DecisionSummary(*g);
    e.rationale = g->rationale;
  }
  SetStatus(e, g.status());
  Emit(std::move(e));
  return g;
}

absl::StatusOr<Judgement> Runner::Judge(const Detection& before, const PerceptionResult& after,
                                        const GraspDecision& g, double opening_m,
                                        ExecutionOutcome outcome, int obj, int attempt,
                                        const CancelToken& token, bool spec) {
  const absl::Time start = absl::Now();
  // The judger's evidence beside the two scenes: the opening and the arm's outcome (issue 11).
  ExecutionEvidence execution;
  execution.final_finger_opening_m = opening_m;
  execution.outcome = outcome;
  absl::StatusOr<Judgement> j = CallStage("judger", options_.timeouts.judge, options_.deadline,
                                          options_.retry, token, [&](absl::Time deadline) {
                                            return stages_.judger->JudgeExecution(
                                                before.perception.scene, after.scene, g, execution,
                                                before.frame.zones, deadline, token);
                                          });
  if (j.ok() && j->execution_outcome == ExecutionOutcome::kUnspecified) {
    j->execution_outcome = outcome;
  }
  TaskEvent e = MakeEvent(EventStage::kJudge, obj, attempt, start, spec);
  e.inputs = absl::StrFormat("before %s, after %s, finger opening %.4f m, execution outcome: %s",
                             before.perception.image_id, after.image_id, opening_m,
                             ExecutionOutcomeText(outcome));
  e.image_ids = {before.perception.image_id, after.image_id};
  if (j.ok()) {
    e.server_compute_s = j->server_compute_s;
    e.verdict = j->verdict;
    e.rationale = j->rationale;
    e.decision = absl::StrFormat("%s shift_px=(%.2f,%.2f) rotate_rad=%.4f", VerdictName(j->verdict),
                                 j->correction.shift_px.x(), j->correction.shift_px.y(),
                                 j->correction.rotate_rad);
  }
  SetStatus(e, j.status());
  Emit(std::move(e));
  return j;
}

std::optional<Detection> Runner::Select(const Frame& frame, const PerceptionResult& perception,
                                        const std::set<int>& exclude) const {
  Detection d;
  d.frame = frame;
  d.perception = perception;
  if (!sorting()) {
    // Only the instruction's own candidates count: an empty list is "target not found".
    if (perception.candidate_ids.empty()) return std::nullopt;
    const int id = TrackTarget(perception, intent_.target_class, 0);
    const ObjectInstance* o = FindObject(perception.scene, id);
    if (o == nullptr) return std::nullopt;
    d.target_id = id;
    d.label = intent_.target_class != ObjectClass::kUnknown ? intent_.target_class : o->best_class;
    d.reason_instruction = instruction_;
    return d;
  }
  // Sorting: candidates in perception's order (every object if it ranked none).
  std::vector<int> order = perception.candidate_ids;
  if (order.empty()) {
    for (const ObjectInstance& o : perception.scene.objects) order.push_back(o.id);
  }
  for (int id : order) {
    const ObjectInstance* o = FindObject(perception.scene, id);
    if (o == nullptr || exclude.count(id) > 0) continue;
    const Zone* zone = PlaceTarget(o->best_class, std::nullopt, frame.zones);
    if (zone == nullptr || InsideZone(*o, *zone)) continue;
    d.target_id = id;
    d.label = o->best_class;
    d.reason_instruction =
        absl::StrCat("put the ", ObjectClassName(o->best_class), " in the ", zone->name, " zone");
    return d;
  }
  return std::nullopt;
}

absl::StatusOr<NextPlan> Runner::PlanNext(const Detection& before, const std::set<int>& exclude,
                                          int next_obj, const CancelToken& token, bool spec) {
  NextPlan plan;
  std::optional<Detection> d = Select(before.frame, before.perception, exclude);
  if (!d) return plan;
  ASSIGN_OR_RETURN(plan.decision, Reason(*d, {}, next_obj, 1, token, spec));
  plan.found = true;
  plan.detection = std::move(*d);
  return plan;
}

namespace {

// The same object at the same place in two perceptions of a fixed camera: same class, centroid
// within 3 px, area within 10 %.
bool SamePlace(const ObjectInstance& a, const ObjectInstance& b) {
  return a.best_class == b.best_class && (a.centroid_px - b.centroid_px).norm() <= 3.0 &&
         std::abs(a.area_px - b.area_px) <= 0.1 * std::max(a.area_px, b.area_px);
}

}  // namespace

absl::StatusOr<NextPlan> Runner::ConfirmNextPlan(NextPlan plan, const Frame& frame_q,
                                                 const PerceptionResult& q,
                                                 const std::set<int>& exclude, int next_obj) {
  std::string why;
  if (plan.found) {
    const ObjectInstance* planned =
        FindObject(plan.detection.perception.scene, plan.detection.target_id);
    for (const ObjectInstance& o : q.scene.objects) {
      if (planned == nullptr || !SamePlace(*planned, o)) continue;
      // It stands. Carry on from Q, the newer frame (same pixels for the target), so that the
      // plan after this one is made on the table as it is now.
      plan.detection.frame = frame_q;
      plan.detection.perception = q;
      plan.detection.target_id = o.id;
      plan.decision.target_id = o.id;
      return plan;
    }
    why = "the planned object moved";
  } else {
    if (!Select(frame_q, q, exclude)) return plan;
    why = "an object to sort appeared";
  }
  TaskEvent e = MakeEvent(EventStage::kSpeculationDiscarded, next_obj, 0, absl::Now(), false);
  e.decision = absl::StrCat("next-object plan replaced: ", why);
  Emit(std::move(e));
  Detection after;
  after.frame = frame_q;
  after.perception = q;
  return PlanNext(after, exclude, next_obj, cancel_, false);
}

std::shared_ptr<Speculation> Runner::StartSpeculation(const Detection& before,
                                                      std::set<int> exclude, int next_obj) {
  auto spec = std::make_shared<Speculation>();
  spec->token = cancel_.Child();
  {
    std::lock_guard<std::mutex> lock(spec_mu_);
    outstanding_.push_back(spec);
  }
  // The job holds the token, not `spec`: the future's shared state keeps the job (and its
  // copy of P) alive, so capturing `spec` would be a cycle that leaked both with every plan.
  spec->next =
      pool_->Submit([this, token = spec->token, before, exclude = std::move(exclude), next_obj] {
        return PlanNext(before, exclude, next_obj, token, true);
      });
  return spec;
}

std::shared_ptr<EarlyObservation> Runner::ObserveAfterRelease(int obj, int attempt) {
  auto early = std::make_shared<EarlyObservation>();
  early->token = cancel_.Child();
  CancelToken token = early->token;
  early->result = pool_->Submit(
      [this, token, obj, attempt]() -> absl::StatusOr<std::pair<Frame, PerceptionResult>> {
        absl::StatusOr<Frame> frame = Capture(obj, attempt, token, false);
        if (!frame.ok()) return frame.status();
        absl::StatusOr<PerceptionResult> q = Perceive(*frame, obj, attempt, token, false);
        if (!q.ok()) return q.status();
        return std::make_pair(std::move(*frame), std::move(*q));
      });
  return early;
}

void Runner::DiscardNext(const std::shared_ptr<Speculation>& spec, int obj, int attempt,
                         const std::string& why) {
  if (!spec) return;
  spec->token.Cancel();
  TaskEvent e = MakeEvent(EventStage::kSpeculationDiscarded, obj, attempt, absl::Now(), true);
  e.decision = absl::StrCat("next-object plan discarded: ", why);
  Emit(std::move(e));
}

void Runner::DrainSpeculation() {
  std::vector<std::shared_ptr<Speculation>> all;
  {
    std::lock_guard<std::mutex> lock(spec_mu_);
    all.swap(outstanding_);
  }
  // Nothing runs on behalf of this task once it returns: cancel what is unclaimed, then wait.
  for (auto& spec : all) {
    if (spec->next.valid()) spec->token.Cancel();
  }
  for (auto& spec : all) {
    if (spec->next.valid()) spec->next.wait();
  }
}

void Runner::RecordBefore(int obj, int attempt, const Detection& p, const GraspDecision& g,
                          const AttemptRecord& rec, const Zone* zone) const {
  if (options_.artifacts == nullptr) return;
  AttemptBefore b;
  b.task_id = options_.task_id;
  b.object_index = obj;
  b.attempt = attempt;
  b.instruction = instruction_;
  b.image_id = p.frame.image_id;
  b.rgb = p.frame.rgb;  // shares the pixels; frames are never written after capture
  if (const ObjectInstance* o = FindObject(p.perception.scene, p.target_id))
    b.target_mask = o->mask;
  b.target_id = p.target_id;
  b.target_class = g.target_class != ObjectClass::kUnknown ? g.target_class : p.label;
  b.decision = g;
  b.zone = zone ? zone->name : "";
  b.reason_only = rec.reason_only;
  b.memory_size = rec.memory_size;
  options_.artifacts->RecordBefore(std::move(b));
}

void Runner::RecordAfter(int obj, int attempt, const Frame& frame_q, const PerceptionResult& q,
                         int q_id, bool placed, double opening_m,
                         const Judgement* judgement) const {
  if (options_.artifacts == nullptr) return;
  AttemptAfter a;
  a.task_id = options_.task_id;
  a.object_index = obj;
  a.attempt = attempt;
  a.image_id = frame_q.image_id;
  a.rgb = frame_q.rgb;
  if (const ObjectInstance* o = FindObject(q.scene, q_id)) a.target_mask = o->mask;
  a.final_finger_opening_m = opening_m;
  a.target_seen = q_id != 0;
  a.placement_ok = placed;
  if (judgement != nullptr) {
    a.judged = true;
    a.verdict = judgement->verdict;
    a.rationale = judgement->rationale;
  }
  options_.artifacts->RecordAfter(std::move(a));
}

namespace {

// A stage's answer that this object cannot be handled (the reasoner finds no feasible grasp;
// the controller refuses the motion before moving: unreachable, outside the envelope). In
// sort-the-table the loop gives the object up and goes on with the others.
bool CannotHandle(const absl::Status& status) {
  return status.code() == absl::StatusCode::kFailedPrecondition ||
         status.code() == absl::StatusCode::kOutOfRange;
}

// How far from the target's outline a neighbour can still lie under a finger, metres: an open
// pad stands its clearance off the object and is a pad thick; a pad's width of margin covers
// grasps across a corner.
double FingerReachM() {
  const cell::GripperCell& gripper = cell::DefaultCell().gripper;
  return gripper.jaw_clearance_m + gripper.pad.thickness_m + gripper.pad.width_m;
}

}  // namespace

absl::StatusOr<Step> Runner::GiveUpOr(AttemptState& s, const absl::Status& status) const {
  if (!sorting() || !CannotHandle(status)) return status;
  s.outcome = ObjectOutcome::kAttemptsExhausted;
  s.cannot_handle = true;
  return Step::kBreak;
}

absl::StatusOr<std::optional<Step>> Runner::DetectAndReason(int obj, int attempt, AttemptState& s,
                                                            const std::set<int>& exclude,
                                                            AttemptRecord& rec, GraspDecision* g,
                                                            bool* recorded) {
  if (!s.p) {
    RETURN_IF_ERROR(CheckProgress("capture"));
    ASSIGN_OR_RETURN(Frame frame, Capture(obj, attempt, cancel_, false));
    RETURN_IF_ERROR(CheckProgress("perception"));
    ASSIGN_OR_RETURN(PerceptionResult perception, Perceive(frame, obj, attempt, cancel_, false));
    ObserveTable(frame, perception, 0);
    s.p = Select(frame, perception, Excluded(perception.image_id, exclude, 0));
    if (s.p) BeginHandling(obj, *s.p);
    last_seen_ = SceneContents(perception.scene);
    if (s.p) {
      RETURN_IF_ERROR(CheckProgress("reasoning"));
      absl::StatusOr<GraspDecision> reasoned = Reason(*s.p, s.memory, obj, attempt, cancel_, false);
      if (!reasoned.ok())
        return RoomOrGiveUp(obj, attempt, s, exclude, rec, g, recorded, reasoned.status());
      *g = std::move(*reasoned);
    }
  } else if (s.adopted) {
    *g = std::move(*s.adopted);
    s.adopted.reset();
  } else {
    RETURN_IF_ERROR(CheckProgress("reasoning"));
    rec.reason_only = true;
    absl::StatusOr<GraspDecision> reasoned = Reason(*s.p, s.memory, obj, attempt, cancel_, false);
    if (!reasoned.ok())
      return RoomOrGiveUp(obj, attempt, s, exclude, rec, g, recorded, reasoned.status());
    *g = std::move(*reasoned);
  }
  if (!s.p) {
    *recorded = false;
    s.outcome = ObjectOutcome::kTargetNotFound;
    return Step::kBreak;
  }
  rec.target_id = s.p->target_id;
  rec.memory_size = static_cast<int>(s.memory.size());
  rec.decision = *g;
  return std::nullopt;
}

absl::StatusOr<std::optional<Step>> Runner::RoomOrGiveUp(int obj, int attempt, AttemptState& s,
                                                         const std::set<int>& exclude,
                                                         AttemptRecord& rec, GraspDecision* g,
                                                         bool* recorded, const absl::Status& why) {
  ASSIGN_OR_RETURN(const bool moved, MakeRoom(obj, attempt, *s.p, why));
  if (!moved) {
    ASSIGN_OR_RETURN(const Step step, GiveUpOr(s, why));
    return step;
  }
  // The table changed: observe it again and plan the target on the new view.
  s.p.reset();
  s.adopted.reset();
  rec.reason_only = false;
  return DetectAndReason(obj, attempt, s, exclude, rec, g, recorded);
}

std::vector<Runner::Neighbour> Runner::NearNeighbours(const Detection& p) const {
  std::vector<Neighbour> near;
  const ObjectInstance* target = FindObject(p.perception.scene, p.target_id);
  if (target == nullptr || target->mask.empty()) return near;
  // Distance of every pixel from the target's mask.
  cv::Mat outside;
  cv::bitwise_not(target->mask, outside);
  cv::Mat distance_px;
  cv::distanceTransform(outside, distance_px, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  // The reach in pixels at the target's distance from the camera.
  const CameraModel& camera = p.perception.scene.camera;
  const double z_m = (camera.X_BC.inverse() * target->p_BCentroid).z();
  if (!(z_m > 0.0) || !(camera.intrinsics.fx_px > 0.0)) return near;
  const double reach_px = FingerReachM() * camera.intrinsics.fx_px / z_m;
  for (const ObjectInstance& o : p.perception.scene.objects) {
    if (o.id == target->id || o.mask.size() != target->mask.size()) continue;
    double nearest_px = 0.0;
    cv::minMaxLoc(distance_px, &nearest_px, nullptr, nullptr, nullptr, o.mask);
    // Farther than a finger reaches beside the target, a neighbour cannot block it.
    if (nearest_px <= reach_px) near.emplace_back(&o, nearest_px);
  }
  std::sort(near.begin(), near.end(),
            [](const auto& a, const auto& b) { return a.second < b.second; });
  return near;
}

absl::StatusOr<std::vector<Runner::Neighbour>> Runner::BlockerFirst(
    const Detection& p, const std::vector<Neighbour>& near) {
  // The blocker: the nearest neighbour without which the reasoner finds a grasp on the target
  // (its mask gone and its depth unknown, so that neither the neighbour check nor the depth
  // check sees it). When no single one frees the target, the nearest goes first and the next
  // plan shows whether another must follow.
  std::vector<Neighbour> order = near;
  for (size_t i = 0; i < near.size(); ++i) {
    RETURN_IF_ERROR(CheckProgress("making room"));
    Scene without = p.perception.scene;
    without.objects.erase(
        std::remove_if(without.objects.begin(), without.objects.end(),
                       [&](const ObjectInstance& o) { return o.id == near[i].first->id; }),
        without.objects.end());
    if (!without.depth.empty()) {
      without.depth = without.depth.clone();
      without.depth.setTo(std::numeric_limits<float>::quiet_NaN(), near[i].first->mask);
    }
    const absl::StatusOr<GraspDecision> freed =
        CallStage("reasoner", options_.timeouts.reason, options_.deadline, options_.retry, cancel_,
                  [&](absl::Time deadline) {
                    return stages_.reasoner->Reason(without, p.target_id, p.reason_instruction, {},
                                                    deadline, cancel_);
                  });
    if (freed.ok()) {
      std::rotate(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(i),
                  order.begin() + static_cast<std::ptrdiff_t>(i) + 1);
      break;
    }
    if (!CannotHandle(freed.status())) return freed.status();
  }
  return order;
}

absl::StatusOr<bool> Runner::MakeRoom(int obj, int attempt, const Detection& p,
                                      const absl::Status& why) {
  if (sorting() || why.code() != absl::StatusCode::kFailedPrecondition) return false;
  const absl::Time start = absl::Now();
  const std::string target_name = ObjectClassName(p.label);
  const auto emit = [&](const std::string& decision, const absl::Status& status) {
    TaskEvent e = MakeEvent(EventStage::kMakeRoom, obj, attempt, start, false);
    e.inputs =
        absl::StrCat("no feasible grasp on the ", target_name, " (target ", p.target_id, "), ",
                     room_moves_, " of ", options_.max_room_moves, " neighbour move(s) made");
    e.image_ids = {p.perception.image_id};
    e.decision = decision;
    SetStatus(e, status);
    Emit(std::move(e));
  };
  if (room_moves_ >= options_.max_room_moves) {
    emit("none: the room budget is spent", absl::OkStatus());
    return false;
  }
  const std::vector<Neighbour> near = NearNeighbours(p);
  if (near.empty()) {
    emit("none: no neighbour near enough to block the fingers", absl::OkStatus());
    return false;
  }
  ASSIGN_OR_RETURN(const std::vector<Neighbour> order, BlockerFirst(p, near));
  std::vector<std::string> refused;
  for (const auto& [n, gap_px] : order) {
    const std::string name = ObjectClassName(n->best_class);
    const Zone* zone = PlaceTarget(n->best_class, std::nullopt, p.frame.zones);
    if (zone == nullptr) {
      refused.push_back(absl::StrCat("the ", name, " has no zone"));
      continue;
    }
    Detection moved = p;
    moved.target_id = n->id;
    moved.label = n->best_class;
    moved.reason_instruction = absl::StrCat("put the ", name, " in the ", zone->name, " zone");
    RETURN_IF_ERROR(CheckProgress("making room"));
    absl::StatusOr<GraspDecision> g = Reason(moved, {}, obj, attempt, cancel_, false);
    if (!g.ok()) {
      if (!CannotHandle(g.status())) return g.status();
      refused.push_back(absl::StrCat("the ", name, ": ", g.status().message()));
      continue;
    }
    emit(absl::StrFormat("moving the %s (object %d, %.0f px from the %s) to the %s zone", name,
                         n->id, gap_px, target_name, zone->name),
         absl::OkStatus());
    RETURN_IF_ERROR(CheckProgress("execution"));
    Execution x = Execute(obj, attempt, moved, *g, *zone, {});
    if (x.early) {
      x.early->token.Cancel();
      x.early->result.wait();
    }
    if (!x.result.ok()) {
      // As for the target: a refusal before the arm moved leaves the table as it was.
      if (x.motion_started || !CannotHandle(x.result.status())) return x.result.status();
      refused.push_back(absl::StrCat("the ", name, ": ", x.result.status().message()));
      continue;
    }
    // A motion stopped on a contact leaves the arm where it stopped, over the table: out of
    // the view before the table is observed again.
    if (!x.result->success) RETURN_IF_ERROR(SleepArm(obj, attempt));
    ++room_moves_;
    room_made_.push_back(absl::StrCat("moved the ", name, " to the ", zone->name, " zone (",
                                      ExecutionOutcomeName(*x.result), ")"));
    return true;
  }
  emit(absl::StrCat("none: ", absl::StrJoin(refused, "; ")), absl::OkStatus());
  return false;
}

Runner::Execution Runner::Execute(int obj, int attempt, const Detection& p, const GraspDecision& g,
                                  const Zone& zone, const std::set<int>& next_exclude) {
  Execution x;
  ExecutionCallbacks callbacks;
  const bool async = options_.policy == Policy::kAsync;
  // The callbacks run only during the ExecuteGrasp calls below.
  std::atomic<bool> motion_started{false};
  callbacks.on_phase = [this, obj, attempt, async, &x, &motion_started](const PhaseReport& phase) {
    motion_started.store(true);
    TaskEvent e = MakeEvent(EventStage::kMotionPhase, obj, attempt, phase.start, false);
    e.end = phase.end;
    e.decision = MotionPhaseName(phase.phase);
    if (!phase.ok) e.code = absl::StatusCode::kAborted;
    Emit(std::move(e));
    if (async && phase.ok && phase.phase == stages_.view_clear_after && !x.early) {
      x.early = ObserveAfterRelease(obj, attempt);
    }
  };
  if (async && sorting()) {
    callbacks.on_transport_started = [&](double) {
      if (!x.spec) x.spec = StartSpeculation(p, next_exclude, obj + 1);
    };
  }
  // The object's centre goes to the zone centre, or to a free spot if the zone holds others.
  PlaceHints place;
  place.target = FindObject(p.perception.scene, p.target_id);
  if (place.target != nullptr) {
    place.p_BPlace_xy = FreePlacePoint(p.perception.scene, zone, *place.target);
  }
  x.p_BPlace_xy = place.p_BPlace_xy.value_or(zone.center_B);
  const absl::Time exec_start = absl::Now();
  const auto execute = [&] {
    return CallStage("controller", options_.timeouts.execute, options_.deadline, options_.retry,
                     cancel_, [&](absl::Time deadline) {
                       return stages_.controller->ExecuteGrasp(g, p.frame.camera, p.frame.depth,
                                                               zone, place, callbacks, deadline,
                                                               cancel_);
                     });
  };
  x.result = execute();
  if (!x.result.ok() && x.result.status().code() == absl::StatusCode::kOutOfRange &&
      place.p_BPlace_xy && !motion_started.load()) {
    // The free spot is out of the arm's reach (the controller refused before moving): the
    // zone centre instead.
    place.p_BPlace_xy.reset();
    x.p_BPlace_xy = zone.center_B;
    x.result = execute();
  }
  x.motion_started = motion_started.load();
  TaskEvent e = MakeEvent(EventStage::kExecute, obj, attempt, exec_start, false);
  e.inputs = absl::StrCat(DecisionSummary(g), " -> ", zone.name);
  e.image_ids = {p.perception.image_id};
  if (x.result.ok()) {
    e.server_compute_s = x.result->server_compute_s;
    e.decision = absl::StrFormat("outcome=%s success=%d finger_opening_m=%.4f",
                                 ExecutionOutcomeName(*x.result), x.result->success,
                                 x.result->final_finger_opening_m);
    e.message = x.result->message;
  } else {
    SetStatus(e, x.result.status());
  }
  Emit(std::move(e));
  return x;
}

absl::StatusOr<Step> Runner::RunAttempt(int obj, int attempt, AttemptState& s,
                                        const std::set<int>& exclude, AttemptRecord& rec,
                                        std::optional<NextPlan>* next_out, bool* recorded) {
  GraspDecision g;
  ASSIGN_OR_RETURN(const std::optional<Step> ended,
                   DetectAndReason(obj, attempt, s, exclude, rec, &g, recorded));
  if (ended) return *ended;

  // g = ExtractGrasp(P, G); t = PlaceTarget(g.label).
  const ObjectClass label = g.target_class != ObjectClass::kUnknown ? g.target_class : s.p->label;
  const Zone* t = PlaceTarget(label, intent_.destination_zone, s.p->frame.zones);
  {
    TaskEvent e = MakeEvent(EventStage::kPlaceTarget, obj, attempt, absl::Now(), false);
    e.inputs =
        absl::StrCat("label ", ObjectClassName(label),
                     intent_.destination_zone ? ", destination " + *intent_.destination_zone : "");
    e.decision = t ? t->name : "none";
    if (!t) e.code = absl::StatusCode::kNotFound;
    Emit(std::move(e));
  }
  RecordBefore(obj, attempt, *s.p, g, rec, t);
  if (t == nullptr) return Step::kContinue;
  const Zone zone = *t;
  rec.zone = zone.name;

  RETURN_IF_ERROR(CheckProgress("execution"));
  std::set<int> next_exclude = exclude;
  next_exclude.insert(s.p->target_id);
  if (tracking()) next_exclude = model_.ExcludedIds(s.p->perception.image_id, handled_track_);
  Execution x = Execute(obj, attempt, *s.p, g, zone, next_exclude);
  // An early observation is only used after a successful motion; never left running.
  const auto drop_early = [&x] {
    if (!x.early) return;
    x.early->token.Cancel();
    x.early->result.wait();
  };
  if (!x.result.ok()) {
    drop_early();
    DiscardNext(x.spec, obj, attempt, "execution refused");
    // A refusal before the arm moved means this object cannot be handled; a failure while
    // the arm moved (a diverged simulator session answers FAILED_PRECONDITION to every call,
    // a bus fault) means the robot is broken: the task fails with that reason.
    if (x.motion_started) return x.result.status();
    return GiveUpOr(s, x.result.status());
  }
  rec.executed = true;
  rec.execution_success = x.result->success;
  rec.execution_outcome = ExecutionOutcomeName(*x.result);
  if (!x.result->success) {
    drop_early();
    DiscardNext(x.spec, obj, attempt, "execution failed");
    // The grasp failed before any placement to judge (the guard stopped the arm on a contact,
    // a joint stalled): into F, so that the next decision is not the same grasp again.
    s.memory.push_back(Feedback{attempt,
                                Verdict::kAdjustmentNeeded,
                                absl::StrCat("the motion failed: ", x.result->message),
                                {},
                                g,
                                std::make_shared<const Scene>(s.p->perception.scene),
                                x.result->outcome});
    return Step::kContinue;
  }
  return ObserveAndConclude(obj, attempt, s, rec, g, label, zone, next_exclude, x, next_out);
}

absl::StatusOr<Step> Runner::ObserveAndConclude(int obj, int attempt, AttemptState& s,
                                                AttemptRecord& rec, const GraspDecision& g,
                                                ObjectClass label, const Zone& zone,
                                                const std::set<int>& next_exclude, Execution& x,
                                                std::optional<NextPlan>* next_out) {
  // Q = DetectOnly(Capture()).
  Frame frame_q;
  PerceptionResult q;
  if (x.early) {
    absl::StatusOr<std::pair<Frame, PerceptionResult>> observed = x.early->result.get();
    if (!observed.ok()) return observed.status();
    frame_q = std::move(observed->first);
    q = std::move(observed->second);
  } else {
    RETURN_IF_ERROR(CheckProgress("capture"));
    ASSIGN_OR_RETURN(frame_q, Capture(obj, attempt, cancel_, false));
    RETURN_IF_ERROR(CheckProgress("perception"));
    ASSIGN_OR_RETURN(q, Perceive(frame_q, obj, attempt, cancel_, false));
  }
  const int q_id = TrackTarget(q, label, s.p->target_id);
  // With the table model, a target not seen may lie where it was put, merged in the view with
  // a touching neighbour in the zone (same colour, no depth step between them): an object of
  // Q inside the zone covers the place point at the target's height, and the jaws held it.
  const ObjectInstance* merged = nullptr;
  if (tracking() && q_id == 0 && x.result->final_finger_opening_m > 0.0) {
    // What the zone shows grew by half the target's area or more: the target is there, merged
    // with what it touches (a target flung away or dropped on the way adds nothing).
    const ObjectInstance* before = FindObject(s.p->perception.scene, s.p->target_id);
    const auto zone_area = [&zone](const Scene& scene) {
      double area = 0.0;
      for (const ObjectInstance& o : scene.objects) area += InsideZone(o, zone) ? o.area_px : 0.0;
      return area;
    };
    if (before != nullptr &&
        zone_area(q.scene) - zone_area(s.p->perception.scene) >= 0.5 * before->area_px) {
      // The zone's object nearest the place point is the one it merged with.
      double best = INFINITY;
      for (const ObjectInstance& o : q.scene.objects) {
        const double d = (o.p_BCentroid.head<2>() - x.p_BPlace_xy).norm();
        if (InsideZone(o, zone) && d < best) {
          best = d;
          merged = &o;
        }
      }
    }
  }
  ObserveTable(frame_q, q, q_id);
  if (merged != nullptr) {
    if (ObjectTrack* t = model_.Track(handled_track_)) {
      t->p_B_xy = x.p_BPlace_xy;
      t->misses = 0;
    }
  }
  const double opening_m = x.result->final_finger_opening_m;

  // Done if Q is none or PlacementOK(t, g.label).
  const bool placed = (q_id != 0 && PlacementOk(q.scene, zone, label, q_id)) || merged != nullptr;
  {
    TaskEvent e = MakeEvent(EventStage::kPlacementCheck, obj, attempt, absl::Now(), false);
    e.inputs = absl::StrCat("image ", q.image_id, ", zone ", zone.name, ", label ",
                            ObjectClassName(label));
    e.image_ids = {q.image_id};
    e.decision = merged != nullptr ? absl::StrCat("placed (merged in the view with the ",
                                                  ObjectClassName(merged->best_class), ")")
                 : q_id == 0       ? "target not seen"
                                   : (placed ? "placed" : "not placed");
    Emit(std::move(e));
  }
  if (q_id == 0 || placed) RecordAfter(obj, attempt, frame_q, q, q_id, placed, opening_m, nullptr);
  if (q_id == 0 && !placed) {
    DiscardNext(x.spec, obj, attempt, "target no longer seen");
    s.outcome = ObjectOutcome::kObjectRemoved;
    return Step::kBreak;
  }
  rec.target_seen_after = true;
  if (!placed) {
    DiscardNext(x.spec, obj, attempt, "current object needs another attempt");
    return JudgeAndObserve(obj, attempt, s, rec, g, label, opening_m, std::move(frame_q),
                           std::move(q), q_id);
  }
  rec.placement_ok = true;
  s.outcome = ObjectOutcome::kPlaced;
  if (sorting() && next_out != nullptr) {
    // The next object: ASYNC's plan made during the carry, or (STREAMING) the same plan made
    // now; either way confirmed against Q.
    absl::StatusOr<NextPlan> plan =
        x.spec ? x.spec->next.get() : PlanNext(*s.p, next_exclude, obj + 1, cancel_, false);
    if (plan.ok()) {
      plan = ConfirmNextPlan(std::move(*plan), frame_q, q,
                             Excluded(q.image_id, next_exclude, handled_track_), obj + 1);
    }
    if (plan.ok()) {
      *next_out = std::move(*plan);
    } else if (!CannotHandle(plan.status())) {
      return plan.status();
    }  // else the next object starts afresh (and is given up if it still cannot be handled)
  }
  return Step::kBreak;
}

absl::StatusOr<Step> Runner::JudgeAndObserve(int obj, int attempt, AttemptState& s,
                                             AttemptRecord& rec, const GraspDecision& g,
                                             ObjectClass label, double opening_m, Frame frame_q,
                                             PerceptionResult q, int q_id) {
  // GraspSuccess(P, Q) / JudgerFeedback(P, Q), on the same observations under both policies.
  RETURN_IF_ERROR(CheckProgress("judging"));
  ASSIGN_OR_RETURN(const Judgement judgement,
                   Judge(*s.p, q, g, opening_m, ExecutionOutcomeFromLabel(rec.execution_outcome),
                         obj, attempt, cancel_, false));
  rec.judged = true;
  rec.verdict = judgement.verdict;
  RecordAfter(obj, attempt, frame_q, q, q_id, false, opening_m, &judgement);
  if (judgement.verdict == Verdict::kObjectRemoved) {
    s.outcome = ObjectOutcome::kObjectRemoved;
    return Step::kBreak;
  }
  if (judgement.verdict != Verdict::kSuccess) {
    s.memory.push_back(Feedback{
        attempt, judgement.verdict, judgement.rationale, judgement.correction, g,
        std::make_shared<const Scene>(s.p->perception.scene), judgement.execution_outcome});
  }
  // P = Q.
  Detection next_p;
  next_p.frame = std::move(frame_q);
  next_p.perception = std::move(q);
  next_p.target_id = q_id;
  next_p.label = label;
  next_p.reason_instruction = s.p->reason_instruction;
  s.p = std::move(next_p);
  return Step::kContinue;
}

absl::StatusOr<ObjectResult> Runner::RunObject(int obj, std::optional<NextPlan> initial,
                                               const std::set<int>& exclude,
                                               std::optional<NextPlan>* next_out) {
  const absl::Time start = absl::Now();
  {
    // Planned ahead while the previous object was carried: speculative work (ASYNC only).
    TaskEvent e = MakeEvent(EventStage::kObjectStarted, obj, 0, start,
                            initial.has_value() && options_.policy == Policy::kAsync);
    if (initial) e.inputs = absl::StrCat("target ", initial->detection.target_id, " planned ahead");
    Emit(std::move(e));
  }
  AttemptState s;
  if (initial) {
    s.p = std::move(initial->detection);
    s.adopted = std::move(initial->decision);
    BeginHandling(obj, *s.p);
  }
  ObjectResult result;
  result.object_index = obj;
  const int first_attempt = sorting() ? 1 : options_.first_attempt;
  result.attempts = first_attempt - 1;
  for (int attempt = first_attempt; attempt <= options_.max_attempts; ++attempt) {
    AttemptRecord rec;
    rec.object_index = obj;
    rec.attempt = attempt;
    bool recorded = true;
    absl::StatusOr<Step> step = RunAttempt(obj, attempt, s, exclude, rec, next_out, &recorded);
    if (step.ok() && recorded) attempts_.push_back(rec);
    if (!step.ok()) return step.status();
    result.attempts = attempt;
    if (*step == Step::kBreak) break;
  }
  result.outcome = s.outcome;
  if (s.p) {
    result.target_id = s.p->target_id;
    result.label = s.p->label;
  }
  result.elapsed = absl::Now() - start;
  const bool deferred = EndHandling(result, s.cannot_handle);
  if (s.outcome != ObjectOutcome::kTargetNotFound || !sorting()) {
    TaskEvent e = MakeEvent(EventStage::kObjectFinished, obj, result.attempts, start, false);
    e.decision =
        absl::StrCat(ObjectOutcomeName(s.outcome), " ", ObjectClassName(result.label), " after ",
                     result.attempts, " attempt(s)",
                     deferred ? "; deferred: making room by handling the others first" : "");
    Emit(std::move(e));
  }
  return result;
}

void Runner::BeginHandling(int obj, const Detection& d) {
  if (!tracking()) return;
  handled_track_ = model_.TrackIdOf(d.perception.image_id, d.target_id);
  ObjectTrack* t = model_.Track(handled_track_);
  if (t == nullptr) return;
  t->state = TrackState::kBeingHandled;
  track_first_object_.emplace(t->track_id, obj);
}

bool Runner::EndHandling(const ObjectResult& r, bool cannot_handle) {
  if (!tracking()) return false;
  ObjectTrack* t = model_.Track(std::exchange(handled_track_, 0));
  if (t == nullptr) return false;
  t->attempts += r.attempts;
  ++t->loops;
  track_elapsed_[t->track_id] += r.elapsed;
  const AttemptRecord* last = nullptr;  // the loop's last attempt on it
  for (const AttemptRecord& a : attempts_) {
    if (a.object_index == r.object_index) last = &a;
  }
  const bool released = last != nullptr && last->execution_success &&
                        last->execution_outcome == "completed" && !last->zone.empty();
  switch (r.outcome) {
    case ObjectOutcome::kPlaced:
      t->state = TrackState::kInZone;
      t->placed_once = true;
      // Placed but not seen (merged in the view with what it touches): the object it merged
      // with stands for both from now on. Where the depth shows it landed outside the zone
      // (a blob straddling the zone's edge), it is not in its zone: no false success.
      if (released && t->perception_id == 0 && model_.TakeIntoZone(t->track_id, last->zone) == 0 &&
          model_.has_depth()) {
        t->state = TrackState::kOnTable;
        t->in_zone = false;
      }
      break;
    case ObjectOutcome::kObjectRemoved: {
      // Not seen after the arm carried it to its zone and released it: lost, unless the
      // zone shows the area for it merged with what it touches there (a tool laid across
      // another: one blob, more than half of it hidden).
      if (released && model_.TakeIntoZone(t->track_id, last->zone) != 0) {
        t->placed_once = true;
      } else {
        t->state = TrackState::kLost;
      }
      break;
    }
    default:
      t->state = TrackState::kGivenUp;
      break;
  }
  // A placement displaced later goes back in the queue, within twice the per-object budget.
  if (t->attempts >= 2 * options_.max_attempts && t->state != TrackState::kInZone) {
    t->state = TrackState::kGivenUp;
  }
  // Cannot be handled now: the others first, then once more (VerifyTable lifts the deferral).
  if (cannot_handle && t->state == TrackState::kGivenUp && !t->deferred_once) {
    t->state = TrackState::kOnTable;
    t->deferred = t->deferred_once = true;
    return true;
  }
  return false;
}

absl::StatusOr<bool> Runner::VerifyTable(int obj) {
  RETURN_IF_ERROR(CheckProgress("final observation"));
  ASSIGN_OR_RETURN(Frame frame, Capture(obj, 0, cancel_, false));
  RETURN_IF_ERROR(CheckProgress("final perception"));
  ASSIGN_OR_RETURN(PerceptionResult perception, Perceive(frame, obj, 0, cancel_, false));
  ObserveTable(frame, perception, 0);
  last_seen_ = SceneContents(perception.scene);
  // Objects deferred to make room: their turn now.
  for (const ObjectTrack& t : model_.tracks()) model_.Track(t.track_id)->deferred = false;
  // A displaced placement is out of its zone again; a track used up is given up for good.
  for (const ObjectTrack& t : model_.tracks()) {
    if (t.state == TrackState::kOnTable && t.attempts >= 2 * options_.max_attempts) {
      model_.Track(t.track_id)->state = TrackState::kGivenUp;
    }
  }
  const bool more = Select(frame, perception, Excluded(perception.image_id, {}, 0)).has_value();
  TaskEvent e = MakeEvent(EventStage::kPlacementCheck, obj, 0, absl::Now(), false);
  e.inputs = absl::StrCat("final observation, image ", perception.image_id);
  e.image_ids = {perception.image_id};
  e.decision = absl::StrCat("table: ", model_.Summary(), more ? "; objects to sort again" : "");
  e.rationale = model_.Detail();
  Emit(std::move(e));
  // The final observation, with the tracks the task's counts come from, kept with the
  // artifacts (a later round's observation replaces it).
  if (options_.artifacts != nullptr) {
    FinalObservation f;
    f.task_id = options_.task_id;
    f.image_id = perception.image_id.empty() ? frame.image_id : perception.image_id;
    f.rgb = frame.rgb;
    f.summary = model_.Summary();
    for (const ObjectTrack* t : model_.Confirmed()) {
      FinalTrack ft;
      ft.track_id = t->track_id;
      ft.label = t->label;
      ft.state = TrackStateName(t->state);
      ft.outcome = TableModel::CountedAs(*t);
      ft.seen = t->perception_id != 0;
      ft.merged = TableModel::Unseen(*t);
      ft.hidden_by = t->perception_id == 0 ? t->hidden_by : 0;
      ft.p_B_xy = t->p_B_xy;
      ft.attempts = t->attempts;
      ft.mask = t->mask;
      f.tracks.push_back(std::move(ft));
    }
    options_.artifacts->RecordFinal(std::move(f));
  }
  return more;
}

void Runner::ObjectsFromTracks(LoopResult& result) const {
  result.objects.clear();
  for (const ObjectTrack* t : model_.Confirmed()) {
    ObjectResult o;
    auto first = track_first_object_.find(t->track_id);
    o.object_index = first == track_first_object_.end() ? 0 : first->second;
    o.label = t->label;
    o.target_id = t->track_id;
    o.attempts = t->attempts;
    auto elapsed = track_elapsed_.find(t->track_id);
    if (elapsed != track_elapsed_.end()) o.elapsed = elapsed->second;
    // Where the final observation has it, whatever the loop made of it before: in its zone
    // (seen there, or merged in the view with what it touches there; an object given up may
    // have been pushed into its zone since), elsewhere on the table, or not there at all
    // (lost, off the table: the table's count still includes it).
    o.outcome = TableModel::InZoneNow(*t)   ? ObjectOutcome::kPlaced
                : !TableModel::ThereNow(*t) ? ObjectOutcome::kObjectRemoved
                                            : ObjectOutcome::kAttemptsExhausted;
    result.objects.push_back(o);
  }
}

absl::Status Runner::SortTable(absl::Time start, LoopResult& result, bool* nothing_left) {
  std::set<int> given_up;  // without the table model: perception ids of objects given up
  std::optional<NextPlan> next;
  absl::Time previous_end = start;
  int obj = 1;
  // With the table model, the table is observed again once no object seems left; objects to
  // sort then get more loops (three rounds at most: a deferred object's turn, then a displaced
  // placement's; each track's attempt budget bounds them anyway).
  for (int round = 0;; ++round) {
    *nothing_left = false;
    for (; obj <= options_.max_objects && !*nothing_left; ++obj) {
      std::optional<NextPlan> next_plan;
      absl::StatusOr<ObjectResult> r =
          RunObject(obj, std::exchange(next, std::nullopt), given_up, &next_plan);
      if (!r.ok()) return r.status();
      if (r->outcome == ObjectOutcome::kTargetNotFound) {
        *nothing_left = true;
        continue;
      }
      // Per-object time includes any wait for the plan adopted from the previous object.
      const absl::Time now = absl::Now();
      r->elapsed = now - previous_end;
      previous_end = now;
      result.objects.push_back(*r);
      if (r->outcome != ObjectOutcome::kPlaced) given_up.insert(r->target_id);
      // After a placement the next object was planned (and confirmed against Q) already.
      if (next_plan) {
        if (!next_plan->found) {
          *nothing_left = true;
          continue;
        }
        next = std::move(*next_plan);
      }
    }
    if (!tracking()) return absl::OkStatus();
    ASSIGN_OR_RETURN(const bool more, VerifyTable(obj));
    if (!more || round >= 2 || obj > options_.max_objects) break;
  }
  ObjectsFromTracks(result);
  return absl::OkStatus();
}

void Runner::Summarise(bool nothing_left, LoopResult& result) const {
  int placed = 0;
  for (const ObjectResult& o : result.objects) placed += o.outcome == ObjectOutcome::kPlaced;
  if (sorting()) {
    const int n = static_cast<int>(result.objects.size());
    result.succeeded = nothing_left && placed == n;
    result.summary = absl::StrCat("placed ", placed, " of ", n, " object(s)");
    if (!nothing_left) {
      absl::StrAppend(&result.summary, "; stopped at the bound of ", options_.max_objects,
                      " objects");
    } else if (placed < n) {
      absl::StrAppend(&result.summary, "; ", n - placed, " could not be placed");
    }
    if (tracking())
      absl::StrAppend(&result.summary, " (final observation: ", model_.Summary(), ")");
    return;
  }
  const ObjectResult& o = result.objects.front();
  result.succeeded = o.outcome == ObjectOutcome::kPlaced;
  const char* name = ObjectClassName(o.label);
  switch (o.outcome) {
    case ObjectOutcome::kPlaced:
      result.summary =
          absl::StrCat("placed ", name, " in the ", attempts_.empty() ? "" : attempts_.back().zone,
                       " zone after ", o.attempts, " attempt(s)");
      break;
    case ObjectOutcome::kTargetNotFound:
      result.summary =
          absl::StrCat("target not found for \"", instruction_, "\": perception saw ", last_seen_);
      break;
    case ObjectOutcome::kObjectRemoved:
      result.summary = absl::StrCat(name, " removed from the scene after attempt ", o.attempts);
      break;
    case ObjectOutcome::kAttemptsExhausted:
      result.summary = absl::StrCat(name, " not placed after ", o.attempts, " attempt(s)");
      break;
  }
}

absl::Status Runner::SleepArm(int obj, int attempt) {
  const absl::Time start = absl::Now();
  absl::Status sleep =
      CallStage("controller sleep", options_.timeouts.sleep, absl::InfiniteFuture(), options_.retry,
                CancelToken(),
                [&](absl::Time deadline) { return stages_.controller->Sleep(deadline, cancel_); });
  TaskEvent e = MakeEvent(EventStage::kSleep, obj, attempt, start, false);
  SetStatus(e, sleep);
  Emit(std::move(e));
  return sleep;
}

absl::StatusOr<LoopResult> Runner::Run() {
  if (absl::Status s = stages_.Validate(); !s.ok()) return s;
  if (options_.max_attempts < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_attempts must be >= 1, got ", options_.max_attempts));
  }
  if (options_.first_attempt < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("first_attempt must be >= 1, got ", options_.first_attempt));
  }
  std::unique_ptr<WorkerPool> own_pool;
  if (options_.policy == Policy::kAsync && pool_ == nullptr) {
    own_pool = std::make_unique<WorkerPool>(3);
    pool_ = own_pool.get();
  }
  const absl::Time start = absl::Now();
  {
    TaskEvent e = MakeEvent(EventStage::kTaskStarted, 0, 0, start, false);
    e.inputs = absl::StrCat("\"", instruction_, "\" policy ", PolicyName(options_.policy),
                            ", max attempts ", options_.max_attempts);
    e.decision = language::TaskKindName(intent_.kind);
    Emit(std::move(e));
  }

  LoopResult result;
  result.kind = intent_.kind;
  absl::Status status;
  bool nothing_left = false;
  if (!sorting()) {
    absl::StatusOr<ObjectResult> r = RunObject(1, std::nullopt, {}, nullptr);
    if (r.ok()) result.objects.push_back(*r);
    status = r.status();
  } else {
    status = SortTable(start, result, &nothing_left);
  }
  DrainSpeculation();

  // ArmSleep, unless the task was cancelled (the arm has been stopped where it is).
  if (!cancel_.cancelled()) {
    absl::Status sleep = SleepArm(0, 0);
    if (status.ok() && !sleep.ok()) status = sleep;
  }

  result.attempts = attempts_;
  result.elapsed = absl::Now() - start;
  if (status.ok()) Summarise(nothing_left, result);
  if (status.ok() && !room_made_.empty()) {
    absl::StrAppend(&result.summary, "; made room: ", absl::StrJoin(room_made_, ", "));
  }
  {
    TaskEvent e = MakeEvent(EventStage::kTaskFinished, 0, 0, start, false);
    e.decision = status.ok() ? (result.succeeded ? "succeeded" : "failed") : "error";
    e.message = status.ok() ? result.summary : std::string(status.message());
    e.code = status.code();
    Emit(std::move(e));
  }
  if (!status.ok()) return status;
  return result;
}

}  // namespace

absl::StatusOr<LoopResult> RunClosedLoop(const RobotStages& stages, const std::string& instruction,
                                         const LoopOptions& options, EventSink* sink,
                                         WorkerPool* pool, const CancelToken& cancel) {
  Runner runner(stages, instruction, options, sink, pool, cancel);
  return runner.Run();
}

}  // namespace clasp::coordinator
