#pragma once
// Target grounding: maps the language front end's target spec
// (services/common/language/instruction.h) onto a perceived scene and its destination onto
// the scene's zones.

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/language/instruction.h"
#include "services/common/scene.h"

namespace clasp::perception {

// Perception grounds the shared parse, so its vocabulary is perception's too.
using language::ColourName;
using language::ColourNameString;
using language::Destination;
using language::ObjectReference;
using language::ParsedInstruction;
using language::ParseInstruction;
using language::SizeAttribute;
using language::SizeAttributeString;
using language::SpatialRelation;
using language::SpatialRelationString;
using language::Superlative;
using language::SuperlativeString;
using language::TargetKind;
using language::TargetSpec;
using language::ZoneSide;
using language::ZoneSideString;

// The basic colour name of an RGB colour (hue/saturation/value thresholds), what colour
// words in an instruction are matched against.
ColourName ColourOf(const cv::Vec3b& rgb);

// One object that may be the target, best first in a ranked list.
struct TargetCandidate {
  int object_id = 0;   // ObjectInstance::id in the scene
  double score = 0.0;  // in [0, 1]: how well the object matches the noun (class score)
  std::string reason;  // e.g. "class ball p=0.93; largest (footprint 0.0031 m^2)"
};

struct ResolverOptions {
  // An object counts as class c if c is its best class or its score for c is at least this.
  double min_class_score = 0.2;
};

// Ranks the scene's objects against `spec`. For a single-object spec the first candidate is
// the pick and the others are the ambiguity (e.g. two balls, no superlative); for an
// all-objects spec ("every ball", "sort the table") every match is returned, nearest to the
// robot base first. Spatial terms are in the base frame (left = +y_B, behind = +x_B).
// Errors: NOT_FOUND when nothing matches (the message lists what was seen, with ids,
// classes, scores and positions in cm) or when a relation's anchor is not seen.
absl::StatusOr<std::vector<TargetCandidate>> ResolveTarget(const TargetSpec& spec,
                                                           const Scene& scene,
                                                           const ResolverOptions& options = {});

// The zone an object of class `target_class` goes to: the named category's zone, the zone at
// the named side (left = largest y_B, front = smallest x_B, middle = median y_B), or, with
// no destination, the zone of the class's own category.
// Errors: NOT_FOUND when the scene has no such zone (message lists the zones there are);
// FAILED_PRECONDITION when no destination is given and the class is unknown.
absl::StatusOr<Zone> ResolveDestination(const std::optional<Destination>& destination,
                                        ObjectClass target_class, const std::vector<Zone>& zones);

// "1:duck(0.91) yellow at (30.1, -5.2) cm; 2:..." — what the scene holds, for messages.
std::string DescribeSeen(const Scene& scene);

}  // namespace clasp::perception
