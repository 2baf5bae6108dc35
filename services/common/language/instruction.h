#pragma once
// The language front end: free English phrasing ("put the biggest red ball into the blocks
// zone", "pick up the screw driver", "tidy up the table") → the task kind (one pick-and-place
// or sorting the table), a structured target spec and an optional destination zone. Pure
// string processing; no scene is needed. The coordinator reads the task kind, the named class
// and the zone (TaskIntent); perception grounds the whole spec on a perceived scene
// (services/perception/target_resolver.h). Both read the one parse here, so they cannot
// disagree about what an instruction asks for.

#include <optional>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "services/common/scene.h"

namespace clasp::language {

// The shape of the task: the closed loop runs once, or once per object outside its zone.
enum class TaskKind {
  kPickAndPlace = 0,  // "put the hammer in the tools zone"
  kSortTable = 1,     // "sort the table", "tidy up", "put everything away"
};
// "pick_and_place", "sort_table".
const char* TaskKindName(TaskKind kind);

// What kind of thing a reference names.
enum class TargetKind {
  kAny = 0,       // "the red one", "something", "every object"
  kClass = 1,     // a specific ObjectClass ("the duck")
  kCategory = 2,  // a whole category ("a tool", "the blocks")
};

// Basic colour names (perception maps an instance's dominant colour onto them: ColourOf in
// services/perception/target_resolver.h).
enum class ColourName {
  kNone = 0,
  kRed,
  kOrange,
  kYellow,
  kGreen,
  kBlue,
  kPurple,
  kPink,
  kBrown,
  kBlack,
  kWhite,
  kGrey,
};
// Lower-case name ("red", ..., "grey"; "none").
const char* ColourNameString(ColourName c);

// Size adjectives ("big", "small", ...); they filter relative to the other matches.
enum class SizeAttribute { kNone = 0, kLarge, kSmall, kLong, kShort, kTall, kFlat };
const char* SizeAttributeString(SizeAttribute s);

// Superlatives pick one extreme among the matching objects. Spatial ones are in the robot's
// view (base frame B, x forward, y left): leftmost = largest y_B, nearest = closest to the
// base origin.
enum class Superlative {
  kNone = 0,
  kLargest,
  kSmallest,
  kLongest,
  kShortest,
  kTallest,
  kLowest,
  kLeftmost,
  kRightmost,
  kNearest,
  kFarthest,
};
const char* SuperlativeString(Superlative s);

// A spatial relation of the target to an anchor object, in the base frame B: left of =
// larger y_B, behind = larger x_B (farther from the robot), in front of = smaller x_B.
enum class SpatialRelation {
  kNone = 0,
  kLeftOf,
  kRightOf,
  kNearestTo,
  kFarthestFrom,
  kBehind,
  kInFrontOf,
};
const char* SpatialRelationString(SpatialRelation r);

// One noun phrase: "the second biggest red ball".
struct ObjectReference {
  TargetKind kind = TargetKind::kAny;
  ObjectClass object_class = ObjectClass::kUnknown;  // set iff kind == kClass
  Category category = Category::kUnknown;            // set iff kind == kCategory (or kClass)
  ColourName colour = ColourName::kNone;
  SizeAttribute size = SizeAttribute::kNone;
  Superlative superlative = Superlative::kNone;
  int ordinal = 0;   // 1-based ("second" = 2) in the superlative's order (left to right if
                     // none); 0 = not given
  bool all = false;  // "all", "every", "each", plural nouns: every match, not one
};

// The target of an instruction: a reference, optionally related to an anchor reference.
struct TargetSpec {
  ObjectReference object;
  SpatialRelation relation = SpatialRelation::kNone;
  std::optional<ObjectReference> anchor;  // set iff relation != kNone
};

// Where the zone is named by position rather than category ("the left zone"), in B.
enum class ZoneSide { kNone = 0, kLeft, kRight, kMiddle, kFront, kBack };
const char* ZoneSideString(ZoneSide s);

// An optional destination: "into the blocks zone", "on the left zone", "to the toys area".
struct Destination {
  Category category = Category::kUnknown;  // kUnknown: not named by category
  ZoneSide side = ZoneSide::kNone;
};

struct ParsedInstruction {
  std::string text;        // the instruction as given
  std::string normalized;  // lower-case tokens after synonym and spelling correction
  // kSortTable iff the target is every object of any kind with no relation ("sort the table",
  // "clean up", "put every object in its zone"); "all the balls", "every tool" and "every
  // object left of the duck" stay kPickAndPlace (the loop's sort would visit every object).
  TaskKind kind = TaskKind::kPickAndPlace;
  TargetSpec target;
  std::optional<Destination> destination;  // nullopt: place by the object's own category
  // One line describing the parse, e.g. "target=class:ball size=large dest=blocks".
  std::string Describe() const;
};

// Parses an instruction. Synonyms ("rubber duck", "wooden block" → cuboid, "wedge" →
// triangular, "teddy bear", "sphere", "brick", "screw driver"), plurals, categories and
// misspellings (Damerau edit distance ≤ 1 on words of 5–7 letters, ≤ 2 on longer ones) are
// understood. "sort the table", "every object", "tidy up", "clean up", "put everything away"
// give an all-objects target and TaskKind::kSortTable.
// Errors: INVALID_ARGUMENT for an empty or over-long (> 512 chars) instruction; NOT_FOUND
// naming the word when the instruction names an object that is none of the 15 classes
// ("pick up the giraffe" → "unknown object 'giraffe'").
absl::StatusOr<ParsedInstruction> ParseInstruction(std::string_view text);

// Damerau–Levenshtein (optimal string alignment) distance; exposed for tests.
int EditDistance(std::string_view a, std::string_view b);

// What the coordinator's closed loop reads from an instruction: the loop's shape, the class
// to track between frames and Algorithm 1's GetPlaceTarget override.
struct TaskIntent {
  TaskKind kind = TaskKind::kPickAndPlace;
  // The named class; kUnknown when the target is "any" or a category ("a tool").
  ObjectClass target_class = ObjectClass::kUnknown;
  // The zone name ("toys", "blocks", "tools") of a destination named by category; nullopt
  // when none is named or it is named only by side ("the left zone"): then the object goes
  // to its own category's zone.
  std::optional<std::string> destination_zone;
};

// The intent of a parsed instruction.
TaskIntent IntentOf(const ParsedInstruction& parsed);

// The intent of an instruction; never fails. One that does not parse (empty, over-long, an
// unknown object) reads as a pick-and-place of no named class to no named zone: perception,
// which reads the same parse, then reports why there is no target.
TaskIntent ReadTaskIntent(std::string_view instruction);

}  // namespace clasp::language
