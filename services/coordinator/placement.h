#pragma once
// Algorithm 1's placement helpers on perceived scenes: where an object goes (PlaceTarget,
// FreePlacePoint), whether it got there (InsideZone, PlacementOk) and finding it again in a
// newer perception (TrackTarget, FindObject). What the instruction asks for is read by the
// language front end (services/common/language/instruction.h).

#include <optional>
#include <string>
#include <vector>

#include "services/common/scene.h"
#include "services/coordinator/stages.h"

namespace clasp::coordinator {

// Algorithm 1's GetPlaceTarget(label): the zone named by `destination` if given, otherwise the
// zone of the label's category. nullptr when no such zone is among `zones`.
const Zone* PlaceTarget(ObjectClass label, const std::optional<std::string>& destination,
                        const std::vector<Zone>& zones);

// True iff the object's base-frame centroid (x, y) lies inside the zone's rectangle (centre,
// full extents size_m, rotated by yaw_rad about base z).
bool InsideZone(const ObjectInstance& object, const Zone& zone);

// Finds the target again in a newer perception: the object with id `preferred_id` if it has
// class `label` (ids are stable when perception tracks), else the best-ranked candidate of class
// `label`, else any object of that class in the scene. 0 when there is none (Algorithm 1's
// "Q = none"). With label kUnknown any class matches.
int TrackTarget(const PerceptionResult& perception, ObjectClass label, int preferred_id);

// Algorithm 1's PlacementOK(t, label) on a perceived scene: object `target_id` of the scene lies
// inside zone `t` and has class `label` (or label is kUnknown).
bool PlacementOk(const Scene& scene, const Zone& t, ObjectClass label, int target_id);

// Where in zone `t` to put `target` (base frame x, y) so that it keeps clear of the objects
// already lying in the zone (sort-the-table fills zones one object at a time). Over a grid on
// the zone: the point nearest the robot base (the origin of B: far corners of a zone can be
// out of the arm's reach) whose footprint circle keeps 1 cm from every other's; if no point
// does, the one with the largest gap. nullopt when the zone holds nothing else (then the zone
// centre is as good as any).
std::optional<Eigen::Vector2d> FreePlacePoint(const Scene& scene, const Zone& t,
                                              const ObjectInstance& target);

// The object with `id` in `scene`, or nullptr.
const ObjectInstance* FindObject(const Scene& scene, int id);

}  // namespace clasp::coordinator
