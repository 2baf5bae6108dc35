#include "services/coordinator/instruction.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_replace.h"

namespace clasp::coordinator {

const char* TaskKindName(TaskKind kind) {
  return kind == TaskKind::kSortTable ? "sort_table" : "pick_and_place";
}

ParsedInstruction ParseInstruction(const std::string& instruction) {
  ParsedInstruction parsed;
  // Normalise: lower case, hyphens and underscores as spaces.
  std::string text = absl::AsciiStrToLower(instruction);
  text = absl::StrReplaceAll(text, {{"-", " "}, {"_", " "}});
  const std::string padded = " " + text + " ";

  // Sort-the-table phrasings.
  for (const char* phrase : {"every object", "all objects", "all the objects", "sort the table",
                             "sort all", "each object", "everything"}) {
    if (absl::StrContains(padded, phrase)) parsed.kind = TaskKind::kSortTable;
  }

  // First class name mentioned (earliest position wins).
  size_t best_pos = std::string::npos;
  for (int i = 1; i <= kNumObjectClasses; ++i) {
    const auto c = static_cast<ObjectClass>(i);
    const std::string name = absl::StrReplaceAll(ObjectClassName(c), {{"_", " "}});
    for (const std::string& form : {name, name + "s", name + "es"}) {
      const size_t pos = padded.find(" " + form + " ");
      if (pos != std::string::npos && pos < best_pos) {
        best_pos = pos;
        parsed.target_class = c;
      }
    }
  }

  // Explicit destination: "<prep> the <zone> <noun>" or "<prep> <zone> <noun>".
  for (const char* zone : {"toys", "blocks", "tools", "toy", "block", "tool"}) {
    for (const char* prep : {"in", "into", "to", "onto", "inside"}) {
      for (const char* noun : {"zone", "area", "bin", "box", "region"}) {
        for (const char* article : {"the ", ""}) {
          const std::string needle = std::string(" ") + prep + " " + article + zone + " " + noun;
          if (!parsed.destination_zone && absl::StrContains(padded, needle)) {
            std::string z = zone;
            if (z.back() != 's') z += "s";
            parsed.destination_zone = z;
          }
        }
      }
    }
  }
  return parsed;
}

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
