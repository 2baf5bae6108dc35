#include "services/coordinator/table_model.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "opencv2/core.hpp"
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

}  // namespace

void TableModel::Update(ObjectTrack& t, const ObjectInstance& o, const std::vector<Zone>& zones,
                        bool vote) {
  t.p_B_xy = o.p_BCentroid.head<2>();
  t.top_z_m = o.p_BCentroid.z();
  t.footprint_m2 = o.length_m * o.width_m;
  t.mask = o.mask;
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

void TableModel::Observe(const std::string& image_id, const Scene& scene,
                         const std::vector<Zone>& zones, int hint_track, int hint_id,
                         const CameraModel* camera) {
  if (observed_.count(image_id) > 0) return;
  std::map<int, int>& ids = observed_[image_id];
  latest_image_ = image_id;
  const int n_obj = static_cast<int>(scene.objects.size());
  std::vector<int> object_track(n_obj, -1);  // index into tracks_
  std::vector<bool> track_taken(tracks_.size(), false);
  for (ObjectTrack& t : tracks_) t.perception_id = 0;
  // Tracks that can still be matched: every one that is not lost for good.
  auto assign = [&](int oi, int ti) {
    object_track[oi] = ti;
    track_taken[ti] = true;
  };
  // 1. The loop's own tracking of the handled object.
  if (hint_track > 0 && hint_id > 0) {
    for (int oi = 0; oi < n_obj; ++oi) {
      if (scene.objects[oi].id != hint_id) continue;
      for (size_t ti = 0; ti < tracks_.size(); ++ti) {
        if (tracks_[ti].track_id != hint_track) continue;
        assign(oi, static_cast<int>(ti));
        tracks_[ti].carried_at_obs = static_cast<int>(observed_.size());
      }
    }
  }
  // Greedy matching over candidate pairs by ascending cost.
  auto greedy = [&](auto cost_of) {
    struct Pair {
      double cost;
      int oi, ti;
    };
    std::vector<Pair> pairs;
    for (int oi = 0; oi < n_obj; ++oi) {
      if (object_track[oi] >= 0) continue;
      for (size_t ti = 0; ti < tracks_.size(); ++ti) {
        if (track_taken[ti]) continue;
        const std::optional<double> c = cost_of(scene.objects[oi], tracks_[ti]);
        if (c) pairs.push_back({*c, oi, static_cast<int>(ti)});
      }
    }
    std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
      return a.cost < b.cost ||
             (a.cost == b.cost && (a.oi < b.oi || (a.oi == b.oi && a.ti < b.ti)));
    });
    for (const Pair& p : pairs) {
      if (object_track[p.oi] >= 0 || track_taken[p.ti]) continue;
      assign(p.oi, p.ti);
    }
  };
  const auto distance = [](const ObjectInstance& o, const ObjectTrack& t) {
    return (o.p_BCentroid.head<2>() - t.p_B_xy).norm();
  };
  // 2. Same class, near where it was.
  greedy([&](const ObjectInstance& o, const ObjectTrack& t) -> std::optional<double> {
    const double d = distance(o, t);
    if (o.best_class != t.label || d > kNearM) return std::nullopt;
    return d;
  });
  // 3. The same footprint in the fixed camera, whatever class perception now gives it; or
  //    the track's footprint mostly inside a bigger mask (merged in the view with a touching
  //    neighbour: that blob's class says nothing about this track's).
  std::vector<bool> by_footprint(n_obj, false);
  greedy([&](const ObjectInstance& o, const ObjectTrack& t) -> std::optional<double> {
    const double iou = MaskIou(o.mask, t.mask);
    if (iou >= 0.5) return 1.0 - iou;
    const double inside = MaskInside(t.mask, o.mask);
    if (inside >= 0.5 && o.best_class != t.label) return 2.0 - inside;
    return std::nullopt;
  });
  for (int oi = 0; oi < n_obj; ++oi) {
    by_footprint[oi] =
        object_track[oi] >= 0 && scene.objects[oi].best_class != tracks_[object_track[oi]].label;
  }
  // 4. Same class, moved (pushed or dropped) since it was last seen, up to kPushedM away;
  //    the handled track anywhere (carried).
  greedy([&](const ObjectInstance& o, const ObjectTrack& t) -> std::optional<double> {
    if (o.best_class != t.label || o.best_class == ObjectClass::kUnknown) return std::nullopt;
    const double d = distance(o, t);
    if (d > kPushedM && t.track_id != hint_track) return std::nullopt;
    return d;
  });
  for (int oi = 0; oi < n_obj; ++oi) {
    if (object_track[oi] < 0) {
      ObjectTrack t;
      t.track_id = static_cast<int>(tracks_.size()) + 1;
      t.label = scene.objects[oi].best_class;
      t.born_late = observed_.size() > 1;
      tracks_.push_back(t);
      track_taken.push_back(true);
      object_track[oi] = static_cast<int>(tracks_.size()) - 1;
    }
    Update(tracks_[object_track[oi]], scene.objects[oi], zones, /*vote=*/!by_footprint[oi]);
    ids[scene.objects[oi].id] = tracks_[object_track[oi]].track_id;
  }
  for (size_t ti = 0; ti < track_taken.size(); ++ti) {
    if (track_taken[ti]) continue;
    ObjectTrack& t = tracks_[ti];
    t.hidden_by = 0;
    if (t.state != TrackState::kLost) {
      // Under another object's mask (most of its last mask, or its last centroid): hidden or
      // merged with it in this view, still there.
      int covering = 0;
      const double own = t.mask.empty() ? 0.0 : cv::countNonZero(t.mask);
      for (const ObjectInstance& o : scene.objects) {
        if (own <= 0.0 || o.mask.size() != t.mask.size() || o.mask.type() != t.mask.type()) break;
        if (cv::countNonZero(o.mask & t.mask) >= 0.5 * own) covering = o.id;
        if (covering != 0) break;
      }
      if (covering == 0 && camera != nullptr) {
        covering =
            ObjectCovering(scene, *camera, Eigen::Vector3d(t.p_B_xy.x(), t.p_B_xy.y(), t.top_z_m));
      }
      // Not if what covers it was carried onto its very spot since it was last seen: it was
      // displaced (knocked away by the placement), not merged with a neighbour put beside it.
      const int by = covering != 0 ? ids[covering] : 0;
      const bool put_on_it = by != 0 && tracks_[by - 1].carried_at_obs > t.last_seen_obs &&
                             (tracks_[by - 1].p_B_xy - t.p_B_xy).norm() <= kOnItsSpotM;
      if (by != 0 && !put_on_it) {
        t.hidden_by = by;
        continue;
      }
    }
    ++t.misses;
    if (t.misses >= kMissesToLose && t.state != TrackState::kBeingHandled &&
        t.state != TrackState::kGivenUp) {
      t.state = TrackState::kLost;
    }
  }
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

std::vector<const ObjectTrack*> TableModel::Confirmed() const {
  std::vector<const ObjectTrack*> out;
  for (const ObjectTrack& t : tracks_) {
    if (t.born_late && t.attempts == 0 && t.state != TrackState::kBeingHandled) continue;
    if (t.perception_id != 0 || t.seen >= 2) out.push_back(&t);
  }
  return out;
}

std::string TableModel::Summary() const {
  std::map<TrackState, std::vector<std::string>> by_state;
  const std::vector<const ObjectTrack*> confirmed = Confirmed();
  for (const ObjectTrack* t : confirmed) {
    by_state[t->state].push_back(ObjectClassName(t->label));
  }
  std::vector<std::string> parts;
  for (const auto& [state, names] : by_state) {
    parts.push_back(state == TrackState::kInZone
                        ? absl::StrCat(names.size(), " in zone")
                        : absl::StrCat(names.size(), " ", TrackStateName(state), " (",
                                       absl::StrJoin(names, ", "), ")"));
  }
  return absl::StrCat(confirmed.size(), " tracked: ", absl::StrJoin(parts, ", "));
}

std::string TableModel::Detail() const {
  std::vector<std::string> parts;
  for (const ObjectTrack* t : Confirmed()) {
    parts.push_back(absl::StrFormat("#%d %s %s (%.3f,%.3f) seen %d, %d attempt(s)", t->track_id,
                                    ObjectClassName(t->label), TrackStateName(t->state),
                                    t->p_B_xy.x(), t->p_B_xy.y(), t->seen, t->attempts));
  }
  return absl::StrJoin(parts, "; ");
}

}  // namespace clasp::coordinator
