#pragma once
// Issue 11: the coordinator's model of the table during one task. Perception numbers the
// objects of each frame afresh; the table model keeps object tracks with identities that
// last across frames, so that a sort knows which objects are done, which it gave up, which
// were displaced after their placement, and how many objects the table really holds.
//
// Association of a new observation to the tracks, in order (each object and track once):
//   1. the hint: the object the loop tracked itself in this frame (the handled target);
//   2. same class, base-frame centroids within kNearM, nearest first;
//   3. footprint overlap: mask IoU >= 0.5 in the fixed camera (any class: a class flicker), or
//      the track's mask mostly inside a bigger one (merged in the view with a neighbour);
//   4. same class within kPushedM, nearest first (pushed or dropped), or the hinted track at
//      any distance (carried); a blob of another object given this class far away is not it.
// Unmatched objects start new tracks; unmatched tracks count a miss (the arm may hide them:
// a track is lost only after kMissesToLose observations in a row without it). A track's
// class is the majority of its observations' classes.

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "services/common/camera.h"
#include "services/common/scene.h"

namespace clasp::coordinator {

enum class TrackState {
  kOnTable = 0,   // seen, outside its category zone, to be handled
  kInZone,        // seen inside its zone: done unless displaced
  kBeingHandled,  // the loop is working on it now
  kGivenUp,       // the loop ran out of attempts (or the object cannot be handled)
  kLost,          // not seen for kMissesToLose observations in a row
  kOffTable,      // seen last near or beyond the table's edge, then lost
};
const char* TrackStateName(TrackState state);

struct ObjectTrack {
  int track_id = 0;  // 1-based, stable for the task
  ObjectClass label = ObjectClass::kUnknown;
  TrackState state = TrackState::kOnTable;
  Eigen::Vector2d p_B_xy = Eigen::Vector2d::Zero();  // last seen centroid, base frame, metres
  double top_z_m = 0.0;        // height of its visible top's centroid in B when last seen
  double footprint_m2 = 0.0;   // length x width when last seen
  cv::Mat mask;                // last seen mask (that frame's pixels)
  int perception_id = 0;       // its id in the latest observation; 0 = not seen there
  int seen = 0;                // observations it was matched in
  int misses = 0;              // observations in a row without it
  int hidden_by = 0;           // track whose mask covered it in the latest observation; 0 = none
  int attempts = 0;            // attempts the loop spent on it, over every loop
  int loops = 0;               // per-object loops run on it
  bool placed_once = false;    // a placement was confirmed at least once
  bool in_zone = false;        // inside its category zone when last seen (whatever its state)
  bool born_late = false;      // first seen after the task's first observation
  int last_seen_obs = 0;       // index (1-based) of the observation it was last matched in
  int carried_at_obs = 0;      // index of the observation that saw it after a carry; 0 = never
  bool deferred = false;       // not to be picked until the others are handled
  bool deferred_once = false;  // it has been deferred before (at most once per task)
  std::vector<int> class_votes = std::vector<int>(kNumObjectClasses + 1, 0);
};

class TableModel {
 public:
  static constexpr double kNearM = 0.03;
  static constexpr double kPushedM = 0.30;
  // A carried object whose centroid lands this close to a covered track's was put on its spot.
  static constexpr double kOnItsSpotM = 0.015;
  static constexpr int kMissesToLose = 2;

  // Takes in one observation (perception's objects of one full frame) with the zones of that
  // frame. `hint_track`/`hint_id`: the loop's own tracking of one object in this frame (0 =
  // none). Observing the same image twice is a no-op.
  // `camera` (may be null): the frame's calibration; with it an unmatched track whose last
  // position lies under another object's mask is hidden or merged in the view (a neighbour of
  // the same colour touching it), not missing.
  void Observe(const std::string& image_id, const Scene& scene, const std::vector<Zone>& zones,
               int hint_track = 0, int hint_id = 0, const CameraModel* camera = nullptr);

  // The object of `scene` whose mask covers the point p_B of the base frame, seen through
  // `camera`; 0 when none does (or the point is out of the image).
  static int ObjectCovering(const Scene& scene, const CameraModel& camera,
                            const Eigen::Vector3d& p_B);

  // The track object `perception_id` of the latest observation belongs to; nullptr if none.
  const ObjectTrack* TrackOf(int perception_id) const;
  ObjectTrack* MutableTrackOf(int perception_id);
  ObjectTrack* Track(int track_id);
  const std::vector<ObjectTrack>& tracks() const { return tracks_; }
  const std::string& latest_image() const { return latest_image_; }

  // Perception ids of observation `image_id` the loop must not pick: objects whose tracks are
  // given up, deferred, in their zone or lost now, and `also_track` (the one being handled).
  // Empty for an image never observed.
  std::set<int> ExcludedIds(const std::string& image_id, int also_track = 0) const;
  // The track object `perception_id` of observation `image_id` was matched to; 0 if none.
  int TrackIdOf(const std::string& image_id, int perception_id) const;

  // The tracks that are real objects: seen (or hidden) in the latest observation, or seen twice
  // (a lost object that was on the table); a one-frame misdetection that vanished is not.
  // Objects do not appear on the table during a task: a track born after the first
  // observation and never handled is a view artefact (touching objects perceived merged, then
  // apart, or a blob given another class) and does not count either.
  std::vector<const ObjectTrack*> Confirmed() const;

  // "6 tracked: 5 in zone, 1 given_up (duck)".
  std::string Summary() const;
  // Every confirmed track: "#3 duck in_zone (0.120,0.300) seen 4, 1 attempt(s); ...".
  std::string Detail() const;

 private:
  // Takes object `o` into track `t`; `vote`: o's class counts toward t's label.
  void Update(ObjectTrack& t, const ObjectInstance& o, const std::vector<Zone>& zones, bool vote);

  std::vector<ObjectTrack> tracks_;
  std::string latest_image_;
  // Every observation taken in: image id -> (perception id -> track id).
  std::map<std::string, std::map<int, int>> observed_;
};

}  // namespace clasp::coordinator
