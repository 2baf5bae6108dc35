#include "services/coordinator/table_model.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"
#include "services/coordinator/placement.h"

namespace clasp::coordinator {

const char* TrackStateName(TrackState state) {
  switch (state) {
    case TrackState::kOnTable:
      return "on_table";
    case TrackState::kInZone:
      return "in_zone";
    case TrackState::kBeingHandled:
      return "being_handled";
    case TrackState::kGivenUp:
      return "given_up";
    case TrackState::kLost:
      return "lost";
    case TrackState::kOffTable:
      return "off_table";
  }
  return "unknown";
}

namespace {

double MaskIou(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() || b.empty() || a.size() != b.size() || a.type() != b.type()) return 0.0;
  const double inter = cv::countNonZero(a & b);
  if (inter == 0) return 0.0;
  return inter / static_cast<double>(cv::countNonZero(a | b));
}

// The share of mask a's pixels that lie in mask b.
double MaskInside(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() || b.empty() || a.size() != b.size() || a.type() != b.type()) return 0.0;
  const double own = cv::countNonZero(a);
  return own > 0.0 ? cv::countNonZero(a & b) / own : 0.0;
}

// An object's area in pixels: its mask's (the fixture scenes of the tests have no area_px).
double AreaPx(const ObjectInstance& o) {
  return o.mask.empty() ? o.area_px : cv::countNonZero(o.mask);
}

// The distance in B's xy plane (metres) from an object's centroid to a track's last position.
double XyDistanceM(const ObjectInstance& o, const ObjectTrack& t) {
  return (o.p_BCentroid.head<2>() - t.p_B_xy).norm();
}

// The objects over track t's last footprint, most overlap first (a pile may be perceived as
// two blobs across it), and the one over its last centroid: (overlap px, object id). None
// from the overlap unless they cover at least half of its `own_px`.
std::vector<std::pair<double, int>> ObjectsOverFootprint(const ObjectTrack& t, double own_px,
                                                         const Scene& scene,
                                                         const CameraModel* camera) {
  std::vector<std::pair<double, int>> over;  // (overlap px, object id)
  double covered_px = 0.0;
  for (const ObjectInstance& o : scene.objects) {
    if (own_px <= 0.0 || o.mask.size() != t.mask.size() || o.mask.type() != t.mask.type()) {
      continue;
    }
    const double px = cv::countNonZero(o.mask & t.mask);
    if (px <= 0.0) continue;
    over.push_back({px, o.id});
    covered_px += px;
  }
  std::sort(over.rbegin(), over.rend());
  if (covered_px < 0.5 * own_px) over.clear();
  if (camera != nullptr) {
    const int at_centroid = TableModel::ObjectCovering(
        scene, *camera, Eigen::Vector3d(t.p_B_xy.x(), t.p_B_xy.y(), t.top_z_m));
    if (at_centroid != 0 && std::none_of(over.begin(), over.end(),
                                         [&](const auto& c) { return c.second == at_centroid; })) {
      over.push_back({0.0, at_centroid});
    }
  }
  return over;
}

}  // namespace

void TableModel::Update(ObjectTrack& t, const ObjectInstance& o, const std::vector<Zone>& zones,
                        bool vote) {
  t.p_B_xy = o.p_BCentroid.head<2>();
  t.top_z_m = o.p_BCentroid.z();
  t.footprint_m2 = o.length_m * o.width_m;
  t.mask = o.mask;
  if (!o.mask.empty()) {
    const cv::Rect box = cv::boundingRect(o.mask);
    t.at_view_edge = box.x == 0 || box.y == 0 || box.x + box.width == o.mask.cols ||
                     box.y + box.height == o.mask.rows;
  }
  t.perception_id = o.id;
  t.last_seen_obs = static_cast<int>(observed_.size());
  ++t.seen;
  t.misses = 0;
  if (vote || t.seen == 1) ++t.class_votes[static_cast<int>(o.best_class)];
  // The majority class; a tie keeps the current label (then the newest vote).
  int best = static_cast<int>(t.label);
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    if (t.class_votes[c] > t.class_votes[best]) best = c;
  }
  if (t.class_votes[best] == 0) best = static_cast<int>(o.best_class);
  t.label = static_cast<ObjectClass>(best);
  const Zone* zone = PlaceTarget(t.label, std::nullopt, zones);
  t.in_zone = zone != nullptr && InsideZone(o, *zone);
  if (t.state == TrackState::kGivenUp || t.state == TrackState::kBeingHandled) return;
  t.state = t.in_zone ? TrackState::kInZone : TrackState::kOnTable;
}

// The working state of one Observe: which object went to which track so far, and the tracks
// as the previous observation left them.
struct TableModel::Association {
  int n_obj = 0;                  // objects in the scene
  int n_before = 0;               // tracks before this observation
  std::vector<int> object_track;  // per object: index into tracks_, -1 = none yet
  std::vector<bool> track_taken;  // per track: matched, or taking part in nothing
  // Per object: matched by its footprint (or as a lost track seen again), so its class does
  // not vote for the track's.
  std::vector<bool> by_footprint;
  std::vector<int> fragment_of;  // per object: the track (index) it is a fragment of, or -1
  std::vector<int> fragments;    // objects that are fragments, in order
  // The tracks as the previous observation left them: fragments are judged against those
  // footprints, and a blob's area against the areas its tracks had alone.
  std::vector<cv::Mat> previous_masks;
  std::vector<double> previous_solo_px;
  std::vector<Eigen::Vector2d> previous_p_B_xy;

  void Assign(int oi, int ti) {
    object_track[oi] = ti;
    track_taken[ti] = true;
  }

  // Greedy matching over candidate pairs by ascending cost.
  template <typename CostOf>
  void MatchGreedy(const Scene& scene, const std::vector<ObjectTrack>& tracks, CostOf cost_of) {
    struct Pair {
      double cost;
      int oi, ti;
    };
    std::vector<Pair> pairs;
    for (int oi = 0; oi < n_obj; ++oi) {
      if (object_track[oi] >= 0) continue;
      for (size_t ti = 0; ti < tracks.size(); ++ti) {
        if (track_taken[ti]) continue;
        const std::optional<double> c = cost_of(scene.objects[oi], tracks[ti]);
        if (c) pairs.push_back({*c, oi, static_cast<int>(ti)});
      }
    }
    std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
      return a.cost < b.cost ||
             (a.cost == b.cost && (a.oi < b.oi || (a.oi == b.oi && a.ti < b.ti)));
    });
    for (const Pair& p : pairs) {
      if (object_track[p.oi] >= 0 || track_taken[p.ti]) continue;
      Assign(p.oi, p.ti);
    }
  }
};

void TableModel::Observe(const std::string& image_id, const Scene& scene,
                         const std::vector<Zone>& zones, int hint_track, int hint_id,
                         const CameraModel* camera, const cv::Mat& depth) {
  if (observed_.count(image_id) > 0) return;
  std::map<int, int>& ids = observed_[image_id];
  latest_image_ = image_id;
  Association a = StartAssociation(scene);
  MatchHintedObject(scene, hint_track, hint_id, a);
  MatchByPositionAndFootprint(scene, hint_track, a);
  FindFragments(scene, hint_track, a);
  TakeUnmatchedObjects(scene, zones, ids, a);
  SetUnexplainedPx(scene, hint_track, a);
  latest_objects_ = scene.objects;
  latest_zones_ = zones;
  previous_depth_ = std::exchange(latest_depth_, depth);
  if (camera != nullptr) latest_camera_ = *camera;
  UpdateMatchedTracks(scene, zones, ids, a);
  previous_masks_ = std::move(a.previous_masks);
  const std::set<int> hiding = AccountForUnmatchedTracks(scene, ids, camera, depth, a);
  AliasNewTracksToMissingOnes(scene, zones, ids, a);
  SetSoloAreas(scene, hiding, a);
}

TableModel::Association TableModel::StartAssociation(const Scene& scene) {
  Association a;
  a.n_obj = static_cast<int>(scene.objects.size());
  a.object_track.assign(a.n_obj, -1);
  a.track_taken.assign(tracks_.size(), false);
  a.by_footprint.assign(a.n_obj, false);
  a.fragment_of.assign(a.n_obj, -1);
  a.n_before = static_cast<int>(tracks_.size());
  // A track found to be another one's view artefact takes part in nothing.
  for (int ti = 0; ti < a.n_before; ++ti) a.track_taken[ti] = tracks_[ti].alias_of != 0;
  previous_hidden_by_.clear();
  for (ObjectTrack& t : tracks_) {
    t.perception_id = 0;
    previous_hidden_by_.push_back(std::exchange(t.hidden_by, 0));
    t.still_there = false;
    a.previous_masks.push_back(t.mask);
    a.previous_solo_px.push_back(t.solo_area_px);
    a.previous_p_B_xy.push_back(t.p_B_xy);
  }
  return a;
}

// 1. The loop's own tracking of the handled object.
void TableModel::MatchHintedObject(const Scene& scene, int hint_track, int hint_id,
                                   Association& a) {
  if (hint_track <= 0 || hint_id <= 0) return;
  for (int oi = 0; oi < a.n_obj; ++oi) {
    if (scene.objects[oi].id != hint_id) continue;
    for (size_t ti = 0; ti < tracks_.size(); ++ti) {
      if (tracks_[ti].track_id != hint_track) continue;
      a.Assign(oi, static_cast<int>(ti));
      tracks_[ti].carried_at_obs = static_cast<int>(observed_.size());
    }
  }
}

void TableModel::MatchByPositionAndFootprint(const Scene& scene, int hint_track,
                                             Association& a) const {
  // 2. Same class, near where it was.
  a.MatchGreedy(scene, tracks_,
                [&](const ObjectInstance& o, const ObjectTrack& t) -> std::optional<double> {
                  const double d = XyDistanceM(o, t);
                  if (o.best_class != t.label || d > kNearM) return std::nullopt;
                  return d;
                });
  // 3. The same footprint in the fixed camera, whatever class perception now gives it; or
  //    the track's footprint mostly inside a bigger mask (merged in the view with a touching
  //    neighbour: that blob's class says nothing about this track's).
  a.MatchGreedy(scene, tracks_,
                [&](const ObjectInstance& o, const ObjectTrack& t) -> std::optional<double> {
                  const double iou = MaskIou(o.mask, t.mask);
                  if (iou >= 0.5) return 1.0 - iou;
                  const double inside = MaskInside(t.mask, o.mask);
                  if (inside >= 0.5 && o.best_class != t.label) return 2.0 - inside;
                  return std::nullopt;
                });
  for (int oi = 0; oi < a.n_obj; ++oi) {
    a.by_footprint[oi] = a.object_track[oi] >= 0 &&
                         scene.objects[oi].best_class != tracks_[a.object_track[oi]].label;
  }
  // 4. Same class, moved (pushed or dropped) since it was last seen, up to kPushedM away;
  //    the handled track anywhere (carried).
  a.MatchGreedy(scene, tracks_,
                [&](const ObjectInstance& o, const ObjectTrack& t) -> std::optional<double> {
                  if (o.best_class != t.label || o.best_class == ObjectClass::kUnknown) {
                    return std::nullopt;
                  }
                  const double d = XyDistanceM(o, t);
                  if (d > kPushedM && t.track_id != hint_track) return std::nullopt;
                  return d;
                });
}

// Fragments: an object still unmatched that lies mostly inside a footprint of the previous
// observation is a piece of that object (perception split it where another object lies
// across it, or a flat part lost its depth step): it belongs to that track. Objects do not
// appear during a task; an object revealed from under the carried one would, so the carried
// track's old footprint makes no fragments.
void TableModel::FindFragments(const Scene& scene, int hint_track, Association& a) const {
  for (int oi = 0; oi < a.n_obj; ++oi) {
    if (a.object_track[oi] >= 0) continue;
    double best = kFragmentInside;
    for (size_t ti = 0; ti < a.previous_masks.size(); ++ti) {
      if (tracks_[ti].track_id == hint_track) continue;
      const double inside = MaskInside(scene.objects[oi].mask, a.previous_masks[ti]);
      if (inside >= best) {
        best = inside;
        a.fragment_of[oi] = static_cast<int>(ti);
      }
    }
  }
}

// The objects matched to no track: a fragment maps to its track, a lost track seen again
// takes its object, any other starts a new track.
void TableModel::TakeUnmatchedObjects(const Scene& scene, const std::vector<Zone>& zones,
                                      std::map<int, int>& ids, Association& a) {
  for (int oi = 0; oi < a.n_obj; ++oi) {
    if (a.object_track[oi] >= 0) continue;
    if (a.fragment_of[oi] >= 0) {
      ObjectTrack& parent = tracks_[a.fragment_of[oi]];
      ids[scene.objects[oi].id] = parent.track_id;
      a.fragments.push_back(oi);
      // Part of it is in view: an unmatched parent is still there.
      if (!a.track_taken[a.fragment_of[oi]]) parent.still_there = true;
      continue;
    }
    // Objects do not appear during a task: one seen again outside every zone after it was
    // lost (knocked or pushed away, perhaps given another class now) is that lost track,
    // the nearest within kPushedM. Not inside a zone: a new blob there is more likely a pile
    // seen anew, and taking a lost object for it could count it placed.
    if (observed_.size() > 1) {
      if (const int lost = LostTrackSeenAgain(scene.objects[oi], zones, a); lost >= 0) {
        a.Assign(oi, lost);
        a.by_footprint[oi] = true;  // its class now says nothing against the track's
        continue;
      }
    }
    ObjectTrack t;
    t.track_id = static_cast<int>(tracks_.size()) + 1;
    t.label = scene.objects[oi].best_class;
    t.born_late = observed_.size() > 1;
    tracks_.push_back(t);
    a.track_taken.push_back(true);
    a.previous_solo_px.push_back(0.0);
    a.previous_p_B_xy.push_back(scene.objects[oi].p_BCentroid.head<2>());
    a.object_track[oi] = static_cast<int>(tracks_.size()) - 1;
  }
}

// The lost (or off the table) track nearest to `o` within kPushedM, not taken yet, when `o`
// lies outside every zone; -1 when none.
int TableModel::LostTrackSeenAgain(const ObjectInstance& o, const std::vector<Zone>& zones,
                                   const Association& a) const {
  const bool in_a_zone =
      std::any_of(zones.begin(), zones.end(), [&](const Zone& z) { return InsideZone(o, z); });
  int lost = -1;
  double nearest = kPushedM;
  for (size_t ti = 0; ti < a.track_taken.size() && !in_a_zone; ++ti) {
    const ObjectTrack& c = tracks_[ti];
    if (a.track_taken[ti] || (c.state != TrackState::kLost && c.state != TrackState::kOffTable)) {
      continue;
    }
    if (const double d = XyDistanceM(o, c); d <= nearest) {
      nearest = d;
      lost = static_cast<int>(ti);
    }
  }
  return lost;
}

// Each object's area beyond the area its track had alone: room for tracks merged into it.
// An object that moved shows other sides in the perspective view (a tall block in a corner
// zone looks up to ~17 % bigger): its own area is allowed that much.
void TableModel::SetUnexplainedPx(const Scene& scene, int hint_track, const Association& a) {
  std::map<int, double>& unexplained_px = latest_unexplained_px_;
  unexplained_px.clear();
  for (int oi = 0; oi < a.n_obj; ++oi) {
    const ObjectInstance& o = scene.objects[oi];
    if (a.fragment_of[oi] >= 0) continue;
    double free_px = AreaPx(o);
    if (const int ti = a.object_track[oi]; ti >= 0) {
      const bool moved = tracks_[ti].track_id == hint_track ||
                         (o.p_BCentroid.head<2>() - a.previous_p_B_xy[ti]).norm() > kNearM;
      free_px -= a.previous_solo_px[ti] * (moved ? kMovedAreaGrowth : kStillAreaGrowth);
    }
    unexplained_px[o.id] = free_px;
  }
}

// Takes every matched object into its track, and every fragment into its track's footprint.
void TableModel::UpdateMatchedTracks(const Scene& scene, const std::vector<Zone>& zones,
                                     std::map<int, int>& ids, const Association& a) {
  for (int oi = 0; oi < a.n_obj; ++oi) {
    if (a.object_track[oi] < 0) continue;
    Update(tracks_[a.object_track[oi]], scene.objects[oi], zones, /*vote=*/!a.by_footprint[oi]);
    ids[scene.objects[oi].id] = tracks_[a.object_track[oi]].track_id;
  }
  // A fragment is part of its track's footprint from now on.
  for (int oi : a.fragments) {
    ObjectTrack& parent = tracks_[a.fragment_of[oi]];
    const cv::Mat& m = scene.objects[oi].mask;
    if (parent.mask.empty() || parent.mask.size() != m.size() || parent.mask.type() != m.type()) {
      parent.mask = m.clone();
    } else {
      parent.mask = parent.mask | m;
    }
  }
}

// Each unmatched track is still there (a fragment of it seen, or AccountFor) or counts a
// miss, and is lost after kMissesToLose. Returns the tracks whose blob took another track
// this time.
std::set<int> TableModel::AccountForUnmatchedTracks(const Scene& scene,
                                                    const std::map<int, int>& ids,
                                                    const CameraModel* camera, const cv::Mat& depth,
                                                    const Association& a) {
  std::set<int> hiding;  // tracks whose blob took another track this time
  for (size_t ti = 0; ti < a.track_taken.size(); ++ti) {
    if (a.track_taken[ti]) continue;
    ObjectTrack& t = tracks_[ti];
    if (t.still_there) {
      t.misses = 0;
      continue;
    }
    if (t.state != TrackState::kLost &&
        AccountFor(t, scene, ids, latest_unexplained_px_, camera, depth)) {
      if (t.hidden_by != 0) hiding.insert(t.hidden_by);
      continue;
    }
    ++t.misses;
    if (t.misses >= kMissesToLose && t.state != TrackState::kBeingHandled &&
        t.state != TrackState::kGivenUp) {
      t.state = t.at_view_edge ? TrackState::kOffTable : TrackState::kLost;
    }
  }
  return hiding;
}

// Likewise a new track of this observation, outside every zone, is a track missing in this
// same frame (knocked or pushed away since), the nearest within kPushedM: that track is
// seen there, and the new one was its view artefact.
void TableModel::AliasNewTracksToMissingOnes(const Scene& scene, const std::vector<Zone>& zones,
                                             std::map<int, int>& ids, Association& a) {
  for (int oi = 0; oi < a.n_obj && observed_.size() > 1; ++oi) {
    const int ni = a.object_track[oi];
    if (ni < a.n_before) continue;
    const ObjectInstance& o = scene.objects[oi];
    if (std::any_of(zones.begin(), zones.end(), [&](const Zone& z) { return InsideZone(o, z); })) {
      continue;
    }
    int missing = -1;
    double nearest = kPushedM;
    for (int ti = 0; ti < a.n_before; ++ti) {
      const ObjectTrack& c = tracks_[ti];
      if (a.track_taken[ti] || c.hidden_by != 0 || c.still_there) continue;
      if (const double d = XyDistanceM(o, c); d <= nearest) {
        nearest = d;
        missing = ti;
      }
    }
    if (missing < 0) continue;
    Update(tracks_[missing], o, zones, /*vote=*/false);
    a.track_taken[missing] = true;
    a.object_track[oi] = missing;
    ids[o.id] = tracks_[missing].track_id;
    ObjectTrack& artefact = tracks_[ni];
    artefact.alias_of = tracks_[missing].track_id;
    artefact.state = TrackState::kLost;
    artefact.mask = cv::Mat();
    artefact.perception_id = 0;
    artefact.seen = 0;
  }
}

// A track seen alone sets the area the next observations account it with (the one before
// is kept, should TakeIntoZone find a track merged into it after all).
void TableModel::SetSoloAreas(const Scene& scene, const std::set<int>& hiding,
                              const Association& a) {
  latest_previous_solo_px_.clear();
  for (int oi = 0; oi < a.n_obj; ++oi) {
    if (a.object_track[oi] < 0) continue;
    ObjectTrack& t = tracks_[a.object_track[oi]];
    latest_previous_solo_px_[t.track_id] = a.previous_solo_px[a.object_track[oi]];
    if (hiding.count(t.track_id) == 0 || t.solo_area_px <= 0.0) {
      t.solo_area_px = AreaPx(scene.objects[oi]);
    }
  }
}

bool TableModel::AccountFor(ObjectTrack& t, const Scene& scene, const std::map<int, int>& ids,
                            std::map<int, double>& unexplained_px, const CameraModel* camera,
                            const cv::Mat& depth) const {
  // Blobs over its last footprint (most of its last mask, or its last centroid at its
  // height): merged with one of them in the view, if it has the area for both.
  const double own = t.mask.empty() ? 0.0 : cv::countNonZero(t.mask);
  const std::vector<std::pair<double, int>> over = ObjectsOverFootprint(t, own, scene, camera);
  if (MergedInView(t, own, over, scene, ids, unexplained_px)) return true;
  // Blobs without the area for it are other objects alone on its spot (carried onto it, or
  // pushed over it): this one was displaced.
  if (!over.empty()) return false;
  // No perceived object there: what the depth shows over its last footprint. Its own surface
  // (perception left it out: a component joined to the arm is dropped whole), or something
  // taller over it (the arm hides it): still there. Bare table: gone from there.
  return StillThereByDepth(t, own, camera, depth);
}

bool TableModel::MergedInView(ObjectTrack& t, double own_px,
                              const std::vector<std::pair<double, int>>& over, const Scene& scene,
                              const std::map<int, int>& ids,
                              std::map<int, double>& unexplained_px) const {
  const double need = kMergedAreaShare * (t.solo_area_px > 0.0 ? t.solo_area_px : own_px);
  const size_t ti = static_cast<size_t>(t.track_id - 1);
  for (const auto& [px, covering] : over) {
    auto by = ids.find(covering);
    if (by == ids.end()) continue;
    auto free_px = unexplained_px.find(covering);
    // Merged into it before, and its footprint (all of its objects) has not changed since:
    // nothing has changed under it either.
    const bool unchanged = ti < previous_hidden_by_.size() &&
                           previous_hidden_by_[ti] == by->second &&
                           FootprintUnchanged(by->second, scene, ids);
    if (!unchanged && (free_px == unexplained_px.end() || free_px->second < need)) continue;
    if (free_px != unexplained_px.end()) free_px->second = std::max(0.0, free_px->second - need);
    t.hidden_by = by->second;
    return true;
  }
  return false;
}

bool TableModel::FootprintUnchanged(int track_id, const Scene& scene,
                                    const std::map<int, int>& ids) const {
  if (static_cast<size_t>(track_id - 1) >= previous_masks_.size()) return false;
  cv::Mat now;
  for (const ObjectInstance& o : scene.objects) {
    auto it = ids.find(o.id);
    if (it == ids.end() || it->second != track_id || o.mask.empty()) continue;
    now = now.empty() ? o.mask.clone() : (now | o.mask);
  }
  return MaskIou(now, previous_masks_[track_id - 1]) >= kUnchangedIou;
}

bool TableModel::StillThereByDepth(ObjectTrack& t, double own_px, const CameraModel* camera,
                                   const cv::Mat& depth) const {
  if (camera == nullptr || depth.empty() || depth.type() != CV_32FC1) return false;
  const Eigen::Isometry3d& X_BC = camera->X_BC;
  const std::optional<Eigen::Vector2d> uv = ProjectToPixel(
      camera->intrinsics, X_BC.inverse() * Eigen::Vector3d(t.p_B_xy.x(), t.p_B_xy.y(), t.top_z_m));
  if (!uv) return false;
  const cv::Point centre(static_cast<int>(std::lround(uv->x())),
                         static_cast<int>(std::lround(uv->y())));
  // Its last mask, if it is where the track is (the loop may have moved a merged placement's
  // track to its place point); else a small window around the point.
  const bool use_mask =
      own_px > 0.0 && t.mask.size() == depth.size() && cv::boundingRect(t.mask).contains(centre);
  const double own_height_m = t.top_z_m - surface_z_m_;
  const double at_height_m = std::max(kMinObjectHeightM, 0.5 * own_height_m);
  int valid = 0, occupied = 0;
  const auto sample = [&](int u, int v) {
    if (u < 0 || v < 0 || u >= depth.cols || v >= depth.rows) return;
    const float d = depth.at<float>(v, u);
    if (!std::isfinite(d) || d <= 0.0f) return;
    const Eigen::Vector3d p_B = X_BC * PixelToCamera(camera->intrinsics, Eigen::Vector2d(u, v), d);
    ++valid;
    occupied += p_B.z() - surface_z_m_ >= at_height_m;
  };
  if (use_mask) {
    for (int v = 0; v < t.mask.rows; ++v) {
      const std::uint8_t* m = t.mask.ptr<std::uint8_t>(v);
      for (int u = 0; u < t.mask.cols; ++u) {
        if (m[u] != 0) sample(u, v);
      }
    }
  } else {
    for (int dv = -3; dv <= 3; ++dv) {
      for (int du = -3; du <= 3; ++du) sample(centre.x + du, centre.y + dv);
    }
  }
  if (valid == 0 || occupied < 0.5 * valid) return false;
  t.still_there = true;
  return true;
}

int TableModel::TakeIntoZone(int track_id, const std::string& zone_name) {
  ObjectTrack* t = Track(track_id);
  if (t == nullptr || t->perception_id != 0) return 0;
  const Zone* zone = nullptr;
  for (const Zone& z : latest_zones_) {
    if (z.name == zone_name) zone = &z;
  }
  if (zone == nullptr) return 0;
  const double need = kMergedAreaShare * t->solo_area_px;
  if (need <= 0.0) return 0;
  // The object with the most room for it. With depth: the pixels of an object that the depth
  // shows raised by an object's height since the observation before (a tool laid across
  // another adds little new area but raises the surface), and the zone decided by where those
  // pixels are, not by the blob's centroid (a blob may straddle the zone's edge). Without
  // depth: an object inside the zone with the area for it beyond its tracks'.
  const bool have_depth = has_depth();
  const ObjectInstance* best = nullptr;
  double best_px = need;
  cv::Mat raised_mask;
  Eigen::Vector3d p_B_raised = Eigen::Vector3d::Zero();
  for (const ObjectInstance& o : latest_objects_) {
    double room = 0.0;
    cv::Mat raised;
    Eigen::Vector3d p_B = o.p_BCentroid;
    if (have_depth) {
      raised = RaisedPixels(o.mask, &p_B);
      room = raised.empty() ? 0.0 : cv::countNonZero(raised);
      ObjectInstance at = o;
      at.p_BCentroid = p_B;
      if (room < need || !InsideZone(at, *zone)) continue;
    } else {
      auto free_px = latest_unexplained_px_.find(o.id);
      room = free_px == latest_unexplained_px_.end() ? 0.0 : free_px->second;
      if (!InsideZone(o, *zone)) continue;
    }
    if (room >= best_px) {
      best_px = room;
      best = &o;
      raised_mask = raised;
      p_B_raised = p_B;
    }
  }
  if (best == nullptr) return 0;
  latest_unexplained_px_[best->id] -= need;
  t->hidden_by = TrackIdOf(latest_image_, best->id);
  // The object it merged with was not alone: its area alone stays the one it had before.
  if (ObjectTrack* by = Track(t->hidden_by); by != nullptr && by != t) {
    auto before = latest_previous_solo_px_.find(by->track_id);
    if (before != latest_previous_solo_px_.end() && before->second > 0.0) {
      by->solo_area_px = before->second;
    }
  }
  // Its footprint now: where the depth rose, if it did over enough of it, else the blob's.
  t->mask = raised_mask.empty() ? best->mask : raised_mask;
  t->p_B_xy = p_B_raised.head<2>();
  t->top_z_m = p_B_raised.z();
  t->in_zone = true;
  t->misses = 0;
  t->state = TrackState::kInZone;
  return t->hidden_by;
}

cv::Mat TableModel::RaisedPixels(const cv::Mat& mask, Eigen::Vector3d* p_BCentroid) const {
  const cv::Mat& now = latest_depth_;
  const cv::Mat& before = previous_depth_;
  if (mask.empty() || now.empty() || before.empty() || now.type() != CV_32FC1 ||
      before.type() != CV_32FC1 || now.size() != before.size() || mask.size() != now.size()) {
    return cv::Mat();
  }
  const auto point = [this](const cv::Mat& depth, int u, int v) -> std::optional<Eigen::Vector3d> {
    const float d = depth.at<float>(v, u);
    if (!std::isfinite(d) || d <= 0.0f) return std::nullopt;
    return latest_camera_.X_BC * PixelToCamera(latest_camera_.intrinsics, Eigen::Vector2d(u, v), d);
  };
  cv::Mat raised = cv::Mat::zeros(mask.size(), CV_8UC1);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  int n = 0;
  for (int v = 0; v < mask.rows; ++v) {
    const std::uint8_t* m = mask.ptr<std::uint8_t>(v);
    for (int u = 0; u < mask.cols; ++u) {
      if (m[u] == 0) continue;
      const std::optional<Eigen::Vector3d> p_now = point(now, u, v), p_before = point(before, u, v);
      if (p_now && p_before && p_now->z() - p_before->z() >= kMinObjectHeightM) {
        raised.at<std::uint8_t>(v, u) = 255;
        sum += *p_now;
        ++n;
      }
    }
  }
  if (p_BCentroid != nullptr && n > 0) *p_BCentroid = sum / n;
  return raised;
}

int TableModel::ObjectCovering(const Scene& scene, const CameraModel& camera,
                               const Eigen::Vector3d& p_B) {
  const Eigen::Vector3d p_C = camera.X_BC.inverse() * p_B;
  const std::optional<Eigen::Vector2d> uv = ProjectToPixel(camera.intrinsics, p_C);
  if (!uv) return 0;
  const int u = static_cast<int>(std::lround(uv->x())), v = static_cast<int>(std::lround(uv->y()));
  for (const ObjectInstance& o : scene.objects) {
    if (o.mask.empty() || u < 0 || v < 0 || u >= o.mask.cols || v >= o.mask.rows) continue;
    if (o.mask.at<std::uint8_t>(v, u) != 0) return o.id;
  }
  return 0;
}

const ObjectTrack* TableModel::TrackOf(int perception_id) const {
  if (perception_id <= 0) return nullptr;
  for (const ObjectTrack& t : tracks_) {
    if (t.perception_id == perception_id) return &t;
  }
  return nullptr;
}

ObjectTrack* TableModel::MutableTrackOf(int perception_id) {
  return const_cast<ObjectTrack*>(TrackOf(perception_id));
}

ObjectTrack* TableModel::Track(int track_id) {
  for (ObjectTrack& t : tracks_) {
    if (t.track_id == track_id) return &t;
  }
  return nullptr;
}

std::set<int> TableModel::ExcludedIds(const std::string& image_id, int also_track) const {
  std::set<int> excluded;
  auto it = observed_.find(image_id);
  if (it == observed_.end()) return excluded;
  for (const auto& [perception_id, track_id] : it->second) {
    const ObjectTrack& t = tracks_[track_id - 1];
    if (t.track_id == also_track || t.deferred || t.state == TrackState::kGivenUp ||
        t.state == TrackState::kInZone || t.state == TrackState::kLost) {
      excluded.insert(perception_id);
    }
  }
  return excluded;
}

int TableModel::TrackIdOf(const std::string& image_id, int perception_id) const {
  auto it = observed_.find(image_id);
  if (it == observed_.end()) return 0;
  auto id = it->second.find(perception_id);
  return id == it->second.end() ? 0 : id->second;
}

bool TableModel::InZoneNow(const ObjectTrack& t) {
  if (t.perception_id != 0) return t.in_zone;  // seen: where it is now
  // Unseen but still there: where it was last seen, or where the loop put it (a placement
  // merged in the view with what it touches).
  return Unseen(t) && (t.in_zone || t.state == TrackState::kInZone);
}

std::vector<const ObjectTrack*> TableModel::Confirmed() const {
  std::vector<const ObjectTrack*> out;
  for (const ObjectTrack& t : tracks_) {
    if (t.alias_of != 0) continue;
    if (t.born_late && t.attempts == 0 && t.state != TrackState::kBeingHandled) continue;
    if (t.perception_id != 0 || Unseen(t) || t.seen >= 2) out.push_back(&t);
  }
  return out;
}

std::string TableModel::Summary() const {
  std::vector<std::string> in_zone, merged;
  std::map<std::string, std::vector<std::string>> others;  // by state name
  const std::vector<const ObjectTrack*> confirmed = Confirmed();
  for (const ObjectTrack* t : confirmed) {
    const char* name = ObjectClassName(t->label);
    if (InZoneNow(*t)) {
      in_zone.push_back(name);
      if (Unseen(*t)) merged.push_back(name);
    } else if (!ThereNow(*t) && t->state != TrackState::kLost &&
               t->state != TrackState::kOffTable) {
      others["not seen"].push_back(name);
    } else {
      others[TrackStateName(t->state)].push_back(name);
    }
  }
  std::vector<std::string> parts;
  if (!in_zone.empty()) {
    parts.push_back(absl::StrCat(in_zone.size(), " in zone"));
    if (!merged.empty()) {
      absl::StrAppend(&parts.back(), " (", merged.size(),
                      " merged in the view: ", absl::StrJoin(merged, ", "), ")");
    }
  }
  for (const auto& [state, names] : others) {
    parts.push_back(absl::StrCat(names.size(), " ", state, " (", absl::StrJoin(names, ", "), ")"));
  }
  return absl::StrCat(confirmed.size(), " tracked: ", absl::StrJoin(parts, ", "));
}

std::string TableModel::Detail() const {
  std::vector<std::string> parts;
  for (const ObjectTrack* t : Confirmed()) {
    parts.push_back(
        absl::StrFormat("#%d %s %s%s%s (%.3f,%.3f) seen %d, %d attempt(s)", t->track_id,
                        ObjectClassName(t->label), TrackStateName(t->state),
                        InZoneNow(*t) && t->state != TrackState::kInZone ? ", in its zone now" : "",
                        t->hidden_by != 0 && t->perception_id == 0
                            ? absl::StrCat(", merged in the view with #", t->hidden_by)
                        : t->still_there && t->perception_id == 0 ? ", unseen but still there"
                        : !ThereNow(*t)                           ? ", not seen"
                                                                  : "",
                        t->p_B_xy.x(), t->p_B_xy.y(), t->seen, t->attempts));
  }
  return absl::StrJoin(parts, "; ");
}

}  // namespace clasp::coordinator
