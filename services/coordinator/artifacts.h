#pragma once
// Episode artifacts: what the closed loop saw and decided in every attempt, kept so that a
// client can look at it afterwards (`clasp run --artifacts DIR`).
//
// The loop hands each attempt's "before" observation (the frame P was perceived from, the
// target's mask, the decision G) and "after" observation (the frame Q was perceived from, the
// target's mask in Q, PlacementOK, the judger's verdict and rationale) to an AttemptRecorder.
// ArtifactStore is the recorder the coordinator uses: it copies only cv::Mat headers on the
// loop's thread and encodes PNG files on its own writer thread, so recording costs the loop
// microseconds. On disk, per task (`<root>/<task id>/`):
//   o<object>-a<attempt>.json               decision, verdict, rationale, image ids
//   o<object>-a<attempt>-before.png / -before-mask.png   RGB frame of P, target mask (0/255)
//   o<object>-a<attempt>-after.png  / -after-mask.png    RGB frame of Q, target mask in Q
//   final.json / final.png       sort-the-table: the final observation of the table (issue
//                                11): its frame and every track of the table model in it,
//                                whose outcomes are the task's counts (rewritten each time
//                                the table is observed again; the last one stands)
// Retention is bounded: at most max_tasks task directories (the oldest are deleted) and at
// most max_attempts_per_task attempts per task (later ones are not kept).
//
// Rendering (on request, not in the loop) draws the annotated images and the episode summary:
// RenderTaskArtifacts().

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "opencv2/core.hpp"
#include "services/common/grasp.h"
#include "services/coordinator/task_event.h"

namespace clasp::coordinator {

// One attempt's "before": the perception P and the decision G taken on it.
struct AttemptBefore {
  std::string task_id;
  int object_index = 0;  // 1-based
  int attempt = 0;       // 1-based
  std::string instruction;
  std::string image_id;  // the frame P was perceived from
  cv::Mat rgb;           // CV_8UC3, RGB order; shared, never written to
  cv::Mat target_mask;   // CV_8UC1 0/255, same size as rgb; empty if unknown
  int target_id = 0;
  ObjectClass target_class = ObjectClass::kUnknown;
  GraspDecision decision;  // p1/p2 in pixels of `rgb`
  std::string zone;        // place target; empty when none
  bool reason_only = false;
  int memory_size = 0;
};

// One attempt's "after": the perception Q and what was concluded from it.
struct AttemptAfter {
  std::string task_id;
  int object_index = 0;
  int attempt = 0;
  std::string image_id;  // the frame Q was perceived from
  cv::Mat rgb;           // CV_8UC3, RGB order
  cv::Mat target_mask;   // the target tracked in Q; empty when it was not seen
  double final_finger_opening_m = 0.0;
  bool target_seen = false;
  bool placement_ok = false;
  bool judged = false;
  Verdict verdict = Verdict::kUnspecified;  // when judged
  std::string rationale;                    // when judged
};

// One track of the table model as the final observation of a sort saw it.
struct FinalTrack {
  int track_id = 0;  // the table model's, stable for the task
  ObjectClass label = ObjectClass::kUnknown;
  std::string state;  // TrackStateName: "in_zone", "given_up", "lost", ...
  // What the task counts it as: "placed" (in its zone in this observation), "not_placed"
  // (on the table elsewhere) or "removed" (not there: lost, or off the table).
  std::string outcome;
  bool seen = false;    // perceived in this frame
  bool merged = false;  // not perceived, but still there (merged in the view with `hidden_by`)
  int hidden_by = 0;    // the track whose blob covers it; 0 = none
  Eigen::Vector2d p_B_xy = Eigen::Vector2d::Zero();  // last known centroid, base frame, metres
  int attempts = 0;
  cv::Mat mask;  // CV_8UC1 0/255, its last footprint in this frame's pixels; may be empty
};

// Sort-the-table's final observation: the frame and the tracks the task's counts come from.
struct FinalObservation {
  std::string task_id;
  std::string image_id;
  cv::Mat rgb;          // CV_8UC3, RGB order; shared, never written to
  std::string summary;  // the table model's summary, e.g. "6 tracked: 6 in zone"
  std::vector<FinalTrack> tracks;
};

// Receives attempts from the closed loop. Calls come from the loop's thread (and, under ASYNC,
// never concurrently for one task); implementations must return quickly and never fail the
// loop.
class AttemptRecorder {
 public:
  virtual ~AttemptRecorder() = default;
  virtual void RecordBefore(AttemptBefore before) = 0;
  virtual void RecordAfter(AttemptAfter after) = 0;
  // Sort-the-table's final observation (may come more than once: the last one stands).
  virtual void RecordFinal(FinalObservation /*observation*/) {}
};

// A final observation as stored (Load: the frame decoded, RGB order; track masks not kept).
struct StoredFinal {
  std::string image_id;
  int image_width_px = 0;
  int image_height_px = 0;
  std::string summary;
  std::vector<FinalTrack> tracks;
  cv::Mat rgb;
};

// An attempt as stored: everything but the pixels, plus the names of its image files.
struct StoredAttempt {
  int object_index = 0;
  int attempt = 0;
  std::string instruction;
  std::string before_image_id;
  std::string after_image_id;
  int image_width_px = 0;
  int image_height_px = 0;
  int target_id = 0;
  ObjectClass target_class = ObjectClass::kUnknown;
  Eigen::Vector2d p1_px = Eigen::Vector2d::Zero();
  Eigen::Vector2d p2_px = Eigen::Vector2d::Zero();
  double jaw_angle_rad = 0.0;
  double width_m = 0.0;
  double decision_score = 0.0;
  std::string decision_rationale;
  std::string zone;
  bool reason_only = false;
  int memory_size = 0;
  bool has_after = false;
  bool target_seen = false;
  bool placement_ok = false;
  bool judged = false;
  Verdict verdict = Verdict::kUnspecified;
  std::string verdict_rationale;
  double final_finger_opening_m = 0.0;
  // Decoded on Load(): RGB order; masks 0/255; empty when not stored.
  cv::Mat before_rgb, before_mask, after_rgb, after_mask;
};

struct ArtifactStoreOptions {
  int max_tasks = 50;              // task directories kept; the oldest are deleted
  int max_attempts_per_task = 40;  // attempts kept per task (sort-the-table: objects x M)
  int max_pending = 64;            // queued writes; beyond it new records are dropped
  int png_compression = 3;         // 0..9 (cv::IMWRITE_PNG_COMPRESSION); 3 is fast
};

class ArtifactStore final : public AttemptRecorder {
 public:
  // Creates `root` if needed and starts the writer. Existing task directories count toward
  // max_tasks (oldest by modification time go first). INVALID_ARGUMENT for an empty root or
  // non-positive limits; INTERNAL when the directory cannot be created.
  static absl::StatusOr<std::unique_ptr<ArtifactStore>> Open(const std::string& root,
                                                             ArtifactStoreOptions options = {});
  // Writes what is queued, then stops the writer.
  ~ArtifactStore() override;
  ArtifactStore(const ArtifactStore&) = delete;
  ArtifactStore& operator=(const ArtifactStore&) = delete;

  // AttemptRecorder: queue the attempt for writing (no I/O on the caller's thread). A record
  // whose task_id is not a valid id, or beyond the limits, is dropped (counted in dropped()).
  void RecordBefore(AttemptBefore before) override;
  void RecordAfter(AttemptAfter after) override;
  // Queues final.json and final.png (the frame with every track's footprint outlined and
  // numbered); dropped like an attempt for a bad task id or a full queue.
  void RecordFinal(FinalObservation final) override;

  // Blocks until everything queued so far is written, or `timeout` passes (false then).
  bool Flush(absl::Duration timeout = absl::Seconds(10));

  // The task's stored attempts in (object, attempt) order, images decoded. An empty vector
  // for a task with nothing stored; INVALID_ARGUMENT for an id that is not a task id.
  absl::StatusOr<std::vector<StoredAttempt>> Load(const std::string& task_id) const;
  // The task's final observation; nullopt when none was stored. INVALID_ARGUMENT for a bad id.
  absl::StatusOr<std::optional<StoredFinal>> LoadFinal(const std::string& task_id) const;

  // Deletes the task's directory (no-op when absent). INVALID_ARGUMENT for a bad id.
  absl::Status Remove(const std::string& task_id);

  const std::string& root() const { return root_; }
  int64_t written_files() const;
  int64_t dropped() const;

 private:
  struct Job {
    std::optional<AttemptBefore> before;
    std::optional<AttemptAfter> after;
    std::optional<FinalObservation> final;
    std::optional<std::string> remove_task;  // a task evicted by the retention bound
  };
  ArtifactStore(std::string root, ArtifactStoreOptions options,
                std::deque<std::string> existing_tasks);
  void Enqueue(Job job, const std::string& task_id, int object_index, int attempt);
  void WriterLoop();
  void Write(const Job& job);
  // Write's steps, one per kind of job; each returns the files it wrote. WriteAfter: nullopt
  // (nothing written) when its attempt's "before" record is gone.
  int WriteBefore(const AttemptBefore& b) const;
  std::optional<int> WriteAfter(const AttemptAfter& q) const;
  int WriteFinal(const FinalObservation& f) const;
  // Starts a task's directory, deleting the oldest over max_tasks. mu_ held.
  void AdmitTaskLocked(const std::string& task_id);

  const std::string root_;
  const ArtifactStoreOptions options_;

  mutable std::mutex mu_;
  std::condition_variable work_cv_;
  std::condition_variable idle_cv_;
  std::deque<Job> queue_;
  bool writing_ = false;
  bool stopping_ = false;
  std::deque<std::string> tasks_;  // admitted task ids, oldest first
  // (object, attempt) pairs admitted per task.
  std::map<std::string, std::set<std::pair<int, int>>> attempts_per_task_;
  int64_t written_files_ = 0;
  int64_t dropped_ = 0;
  std::thread writer_;
};

// A task id as the coordinator makes them ("task-" and hex digits; letters, digits, '-' and
// '_' accepted, 1..64 characters). INVALID_ARGUMENT naming task_id otherwise.
absl::Status ValidateTaskId(const std::string& task_id);

// The file-name stem of attempt `attempt` on object `object_index`: "o<i>-a<j>".
std::string AttemptStem(int object_index, int attempt);

// What the summary says about the task itself (from the task manager's record).
struct EpisodeInfo {
  std::string task_id;
  std::string instruction;
  std::string state;   // "SUCCEEDED", ...
  std::string reason;  // the task's result sentence
  std::string policy;  // "async", "streaming"
  std::string robot;
  int max_attempts = 0;
};

// One rendered artifact.
struct Artifact {
  std::string name;        // file name, e.g. "o1-a2-before.png", "summary.json"
  std::string media_type;  // "image/png", "application/json", "text/markdown"
  std::string content;     // the file's bytes
  int object_index = 0;    // images: the attempt's object (1-based); 0 for summaries
  int attempt = 0;         // images: the attempt (1-based); 0 for summaries
};

// Annotates the "before" frame: the target mask tinted with its outline, the jaw line p1-p2
// with the jaw pads drawn across it at both contacts, p1 and p2 marked, and a caption with the
// decision (class, zone, width, angle). Same size as the frame, RGB order.
cv::Mat AnnotateBefore(const StoredAttempt& a);
// Annotates the "after" frame: the target mask in Q (if seen), and a band with the outcome
// (PLACED / the verdict) and the judger's rationale wrapped over the image's lower part. Same
// size as the frame, RGB order.
cv::Mat AnnotateAfter(const StoredAttempt& a);

// The episode summary as JSON: the task, every attempt (decision, contacts, verdict,
// rationale, images), "verdicts" (the adopted judgements in order: from the attempts, or from
// the events' judge steps when no frames were kept) and the stage timings from `events` (per
// stage: count, total and max seconds; per event: sequence, stage, object, attempt, seconds,
// decision).
std::string EpisodeSummaryJson(const EpisodeInfo& info, const std::vector<StoredAttempt>& attempts,
                               const std::vector<TaskEvent>& events);
// The same as markdown, for people.
std::string EpisodeSummaryMarkdown(const EpisodeInfo& info,
                                   const std::vector<StoredAttempt>& attempts,
                                   const std::vector<TaskEvent>& events);

// Every artifact of a task: per stored attempt "o<i>-a<j>-before.png" (AnnotateBefore) and,
// when Q was observed, "o<i>-a<j>-after.png" (AnnotateAfter); then "summary.json" and
// "summary.md". INTERNAL if PNG encoding fails.
absl::StatusOr<std::vector<Artifact>> RenderTaskArtifacts(
    const EpisodeInfo& info, const std::vector<StoredAttempt>& attempts,
    const std::vector<TaskEvent>& events);

}  // namespace clasp::coordinator
