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
// An object still unmatched that lies mostly inside the footprint an existing track had in
// the previous observation is a fragment of that object (perception split it, e.g. where
// another object lies across it): it belongs to that track, and no new track starts.
// Objects do not appear during a task: after the first observation, an unmatched object
// outside every zone is a lost track seen again, or a track missing in that same frame
// (knocked away, perhaps given another class), the nearest within kPushedM. Other unmatched
// objects start new tracks. An unmatched track is still there (not a miss)
// when the frame accounts for it: a blob covers its last footprint and has the area for it
// (merged in the view with a touching neighbour), or the depth image shows a surface at its
// height over its last footprint (perception left it out, e.g. joined to the arm), or
// something taller hides it (the arm). Otherwise it counts a miss: a track is lost after
// kMissesToLose observations in a row without it (off the table when its last footprint
// touched the image's border). A track's class is the majority of its observations' classes.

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
  kOffTable,      // lost, its last footprint at the edge of the view: it left the table
};
const char* TrackStateName(TrackState state);

struct ObjectTrack {
  int track_id = 0;  // 1-based, stable for the task
  ObjectClass label = ObjectClass::kUnknown;
  TrackState state = TrackState::kOnTable;
  Eigen::Vector2d p_B_xy = Eigen::Vector2d::Zero();  // last seen centroid, base frame, metres
  double top_z_m = 0.0;       // height of its visible top's centroid in B when last seen
  double footprint_m2 = 0.0;  // length x width when last seen
  cv::Mat mask;               // last seen mask (that frame's pixels)
  int perception_id = 0;      // its id in the latest observation; 0 = not seen there
  int seen = 0;               // observations it was matched in
  int misses = 0;             // observations in a row without it
  int hidden_by = 0;          // track whose mask covered it in the latest observation; 0 = none
  // Not matched in the latest observation, but its depth shows a surface at its height over
  // its last footprint (left out by perception), or something taller hides it (the arm).
  bool still_there = false;
  double solo_area_px = 0.0;  // its mask's area when last seen alone (its blob hid no track)
  bool at_view_edge = false;  // its last mask touched the image's border
  int alias_of = 0;           // a view artefact of that track (seen as a new object); takes no part
  int attempts = 0;           // attempts the loop spent on it, over every loop
  int loops = 0;              // per-object loops run on it
  bool placed_once = false;   // a placement was confirmed at least once
  bool in_zone = false;       // inside its category zone when last seen (whatever its state)
  bool born_late = false;     // first seen after the task's first observation
  int last_seen_obs = 0;      // index (1-based) of the observation it was last matched in
  int carried_at_obs = 0;     // index of the observation that saw it after a carry; 0 = never
  bool deferred = false;      // not to be picked until the others are handled
  bool deferred_once = false;  // it has been deferred before (at most once per task)
  std::vector<int> class_votes = std::vector<int>(kNumObjectClasses + 1, 0);
};

class TableModel {
 public:
  static constexpr double kNearM = 0.03;
  static constexpr double kPushedM = 0.30;
  static constexpr int kMissesToLose = 2;
  // An unmatched object whose mask lies this much inside a track's previous footprint is a
  // fragment of that object.
  static constexpr double kFragmentInside = 0.5;
  // A blob covering an unmatched track takes it (merged in the view) when its area beyond
  // what its own track had alone is at least this share of the covered track's area; objects
  // in a pile overlap, so less than all of it shows.
  static constexpr double kMergedAreaShare = 0.4;
  // A track merged into another stays merged while that one's footprint keeps this IoU with
  // its footprint in the observation before.
  static constexpr double kUnchangedIou = 0.9;
  // How much bigger than alone an object may look when it stayed put (the same view), and
  // when it moved (the perspective shows other sides of it).
  static constexpr double kStillAreaGrowth = 1.02;
  static constexpr double kMovedAreaGrowth = 1.25;
  // Perception's lowest object top above the table (zone markings are 1-3 mm): the depth's
  // still-there test wants at least this, and half the track's own height.
  static constexpr double kMinObjectHeightM = 0.004;

  // Takes in one observation (perception's objects of one full frame) with the zones of that
  // frame. `hint_track`/`hint_id`: the loop's own tracking of one object in this frame (0 =
  // none). Observing the same image twice is a no-op.
  // `camera` (may be null): the frame's calibration; with it an unmatched track whose last
  // position lies under another object's mask is hidden or merged in the view (a neighbour of
  // the same colour touching it), not missing. `depth` (may be empty; needs `camera`): the
  // frame's depth (CV_32FC1 metres along the optical axis), for the still-there test.
  void Observe(const std::string& image_id, const Scene& scene, const std::vector<Zone>& zones,
               int hint_track = 0, int hint_id = 0, const CameraModel* camera = nullptr,
               const cv::Mat& depth = cv::Mat());

  // The table surface's height in B (services/common/cell/cell.h, TableLayout::surface_z_m),
  // for the depth's still-there test; 0 until set.
  void set_table_surface_z_m(double z_m) { surface_z_m_ = z_m; }

  // The loop carried track `track_id` to zone `zone_name` and released it there, but the
  // latest observation does not show it: it is merged in the view with what it touches there
  // if an object has the room for it there: with depth, pixels raised by an object's height
  // since the observation before, whose surface centroid lies in the zone; without depth, an
  // object inside the zone with area beyond its own tracks'.
  // Then the track is in its zone, hidden by that object's track, whose id is returned; 0
  // (and nothing changed) otherwise.
  int TakeIntoZone(int track_id, const std::string& zone_name);
  // The two latest observations came with depth images of one size (TakeIntoZone uses them).
  bool has_depth() const {
    return !latest_depth_.empty() && !previous_depth_.empty() &&
           latest_depth_.size() == previous_depth_.size();
  }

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

  // In its zone in the latest observation: seen there, or (not lost) last seen there and still
  // there, hidden in a merged blob or left out by perception.
  static bool InZoneNow(const ObjectTrack& t);
  // Merged in the view (or otherwise unseen but still there) in the latest observation.
  static bool Unseen(const ObjectTrack& t) {
    return t.perception_id == 0 && (t.hidden_by != 0 || t.still_there);
  }
  // On the table in the latest observation: seen, or unseen but still there.
  static bool ThereNow(const ObjectTrack& t) { return t.perception_id != 0 || Unseen(t); }
  // What a task counts the track as by the latest observation: "placed" (InZoneNow),
  // "removed" (not ThereNow: lost, or off the table) or "not_placed".
  static const char* CountedAs(const ObjectTrack& t) {
    return InZoneNow(t) ? "placed" : !ThereNow(t) ? "removed" : "not_placed";
  }

  // The tracks that are real objects: seen (or hidden) in the latest observation, or seen twice
  // (a lost object that was on the table); a one-frame misdetection that vanished is not.
  // Objects do not appear on the table during a task: a track born after the first
  // observation and never handled is a view artefact (touching objects perceived merged, then
  // apart, or a blob given another class) and does not count either.
  std::vector<const ObjectTrack*> Confirmed() const;

  // What the latest observation says of the confirmed tracks, by InZoneNow and state:
  // "6 tracked: 5 in zone (2 merged in the view: pliers, scissors), 1 given_up (duck)".
  std::string Summary() const;
  // Every confirmed track: "#3 duck in_zone (0.120,0.300) seen 4, 1 attempt(s); ...".
  std::string Detail() const;

 private:
  // One Observe's working state: object -> track so far, and the tracks as the previous
  // observation left them (defined in table_model.cc).
  struct Association;

  // Takes object `o` into track `t`; `vote`: o's class counts toward t's label.
  void Update(ObjectTrack& t, const ObjectInstance& o, const std::vector<Zone>& zones, bool vote);
  // Observe's steps, in the order it takes them (each one's comment in table_model.cc).
  // `ids`: the observation's perception id -> track id, filled as objects are matched.
  Association StartAssociation(const Scene& scene);
  void MatchHintedObject(const Scene& scene, int hint_track, int hint_id, Association& a);
  void MatchByPositionAndFootprint(const Scene& scene, int hint_track, Association& a) const;
  void FindFragments(const Scene& scene, int hint_track, Association& a) const;
  void TakeUnmatchedObjects(const Scene& scene, const std::vector<Zone>& zones,
                            std::map<int, int>& ids, Association& a);
  int LostTrackSeenAgain(const ObjectInstance& o, const std::vector<Zone>& zones,
                         const Association& a) const;
  void SetUnexplainedPx(const Scene& scene, int hint_track, const Association& a);
  void UpdateMatchedTracks(const Scene& scene, const std::vector<Zone>& zones,
                           std::map<int, int>& ids, const Association& a);
  std::set<int> AccountForUnmatchedTracks(const Scene& scene, const std::map<int, int>& ids,
                                          const CameraModel* camera, const cv::Mat& depth,
                                          const Association& a);
  void AliasNewTracksToMissingOnes(const Scene& scene, const std::vector<Zone>& zones,
                                   std::map<int, int>& ids, Association& a);
  void SetSoloAreas(const Scene& scene, const std::set<int>& hiding, const Association& a);
  // Whether unmatched track `t` is still there in this frame (see the header comment); sets
  // t.hidden_by / t.still_there. `unexplained_px`: per object of `scene`, its area not yet
  // accounted for by the tracks it stands for (debited when it takes `t`).
  bool AccountFor(ObjectTrack& t, const Scene& scene, const std::map<int, int>& ids,
                  std::map<int, double>& unexplained_px, const CameraModel* camera,
                  const cv::Mat& depth) const;
  // AccountFor's steps. Whether one of the blobs `over` t's last footprint (own_px: its
  // mask's area) takes it, merged in the view: it has the area for it, or it took t in the
  // observation before and its footprint is unchanged; sets t.hidden_by and debits
  // `unexplained_px`.
  bool MergedInView(ObjectTrack& t, double own_px, const std::vector<std::pair<double, int>>& over,
                    const Scene& scene, const std::map<int, int>& ids,
                    std::map<int, double>& unexplained_px) const;
  // Track `track_id`'s footprint (all of its objects in `scene`) keeps an IoU of at least
  // kUnchangedIou with its footprint in the observation before.
  bool FootprintUnchanged(int track_id, const Scene& scene, const std::map<int, int>& ids) const;
  // The depth shows a surface at t's height over most of its last footprint (its mask, or a
  // window around its centroid); sets t.still_there.
  bool StillThereByDepth(ObjectTrack& t, double own_px, const CameraModel* camera,
                         const cv::Mat& depth) const;
  // The pixels of `mask` where the latest observation's depth shows the surface higher by an
  // object's height (kMinObjectHeightM) than the observation before; empty without depth.
  // `p_BCentroid` (may be null): set to those surface points' mean in B when there are any.
  cv::Mat RaisedPixels(const cv::Mat& mask, Eigen::Vector3d* p_BCentroid = nullptr) const;

  std::vector<ObjectTrack> tracks_;
  std::string latest_image_;
  double surface_z_m_ = 0.0;
  // The latest observation's objects and zones, and per object its area not yet accounted
  // for by the tracks it stands for.
  std::vector<ObjectInstance> latest_objects_;
  std::vector<Zone> latest_zones_;
  std::map<int, double> latest_unexplained_px_;
  std::map<int, double> latest_previous_solo_px_;  // track id -> solo area before the latest
  // Per track (by index), its mask and hidden_by as the observation before the latest left
  // them; the two latest observations' depth images and the latest calibration.
  std::vector<cv::Mat> previous_masks_;
  std::vector<int> previous_hidden_by_;
  cv::Mat latest_depth_, previous_depth_;
  CameraModel latest_camera_;
  // Every observation taken in: image id -> (perception id -> track id).
  std::map<std::string, std::map<int, int>> observed_;
};

}  // namespace clasp::coordinator
