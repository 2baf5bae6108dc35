#include "services/coordinator/placement.h"

#include <algorithm>
#include <cmath>

namespace clasp::coordinator {

const Zone* PlaceTarget(ObjectClass label, const std::optional<std::string>& destination,
                        const std::vector<Zone>& zones) {
  if (destination) {
    for (const Zone& z : zones) {
      if (z.name == *destination) return &z;
    }
    return nullptr;
  }
  const Category category = CategoryOf(label);
  if (category == Category::kUnknown) return nullptr;
  for (const Zone& z : zones) {
    if (z.category == category) return &z;
  }
  return nullptr;
}

bool InsideZone(const ObjectInstance& object, const Zone& zone) {
  // Express the centroid in the zone's own axes, then compare with the half extents.
  const Eigen::Vector2d d = object.p_BCentroid.head<2>() - zone.center_B;
  const double c = std::cos(zone.yaw_rad), s = std::sin(zone.yaw_rad);
  const double x = c * d.x() + s * d.y();
  const double y = -s * d.x() + c * d.y();
  return std::abs(x) <= 0.5 * zone.size_m.x() && std::abs(y) <= 0.5 * zone.size_m.y();
}

namespace {

// Radius of the circle around an object's footprint, metres (3 cm when unmeasured).
double FootprintRadius(const ObjectInstance& o) {
  const double extent = std::max(o.length_m, o.width_m);
  return extent > 0.0 ? 0.5 * extent : 0.03;
}

}  // namespace

std::optional<Eigen::Vector2d> FreePlacePoint(const Scene& scene, const Zone& t,
                                              const ObjectInstance& target) {
  std::vector<const ObjectInstance*> occupants;
  for (const ObjectInstance& o : scene.objects) {
    if (o.id != target.id && InsideZone(o, t)) occupants.push_back(&o);
  }
  if (occupants.empty()) return std::nullopt;
  const double r = FootprintRadius(target);
  const Eigen::Vector2d half = 0.5 * t.size_m;
  // Keep the target's circle inside the zone where the zone is big enough for it.
  const Eigen::Vector2d reach(std::max(0.0, half.x() - r), std::max(0.0, half.y() - r));
  const double c = std::cos(t.yaw_rad), s = std::sin(t.yaw_rad);
  constexpr int kSteps = 8;  // a 9 x 9 grid
  constexpr double kClearance_m = 0.01;
  std::optional<Eigen::Vector2d> best_free, best_gap_point;
  double best_gap = -INFINITY;
  for (int i = 0; i <= kSteps; ++i) {
    for (int j = 0; j <= kSteps; ++j) {
      const Eigen::Vector2d local(reach.x() * (2.0 * i / kSteps - 1.0),
                                  reach.y() * (2.0 * j / kSteps - 1.0));
      const Eigen::Vector2d p = t.center_B + Eigen::Vector2d(c * local.x() - s * local.y(),
                                                             s * local.x() + c * local.y());
      double gap = INFINITY;
      for (const ObjectInstance* o : occupants) {
        gap = std::min(gap, (p - o->p_BCentroid.head<2>()).norm() - FootprintRadius(*o) - r);
      }
      if (gap >= kClearance_m && (!best_free || p.norm() < best_free->norm())) best_free = p;
      if (gap > best_gap) {
        best_gap_point = p;
        best_gap = gap;
      }
    }
  }
  return best_free ? best_free : best_gap_point;
}

const ObjectInstance* FindObject(const Scene& scene, int id) {
  for (const ObjectInstance& o : scene.objects) {
    if (o.id == id) return &o;
  }
  return nullptr;
}

int TrackTarget(const PerceptionResult& perception, ObjectClass label, int preferred_id) {
  const auto matches = [label](const ObjectInstance& o) {
    return label == ObjectClass::kUnknown || o.best_class == label;
  };
  if (const ObjectInstance* o = FindObject(perception.scene, preferred_id); o && matches(*o)) {
    return o->id;
  }
  for (int id : perception.candidate_ids) {
    if (const ObjectInstance* o = FindObject(perception.scene, id); o && matches(*o)) return id;
  }
  for (const ObjectInstance& o : perception.scene.objects) {
    if (label != ObjectClass::kUnknown && matches(o)) return o.id;
  }
  return 0;
}

bool PlacementOk(const Scene& scene, const Zone& t, ObjectClass label, int target_id) {
  const ObjectInstance* o = FindObject(scene, target_id);
  if (o == nullptr) return false;
  if (label != ObjectClass::kUnknown && o->best_class != label) return false;
  return InsideZone(*o, t);
}

}  // namespace clasp::coordinator
