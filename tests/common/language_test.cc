// The language front end on its phrase table: every row asserts the task kind and the whole
// parse through ParsedInstruction::Describe() (target, attributes, relation, anchor,
// destination); the intent table asserts what the coordinator reads (kind, class, zone).

#include "services/common/language/instruction.h"

#include <optional>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"

namespace clasp::language {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

constexpr TaskKind kPick = TaskKind::kPickAndPlace;
constexpr TaskKind kSort = TaskKind::kSortTable;

struct Row {
  const char* phrase;
  TaskKind kind;
  const char* expected;  // ParsedInstruction::Describe()
};

// clang-format off
const std::vector<Row> kPhraseTable = {
    // Plain class names, one per class.
    {"pick up the banana", kPick, "target=class:banana"},
    {"grab the duck", kPick, "target=class:duck"},
    {"take the lego", kPick, "target=class:lego"},
    {"get the pear", kPick, "target=class:pear"},
    {"pick up the teddy", kPick, "target=class:teddy"},
    {"move the cuboid", kPick, "target=class:cuboid"},
    {"lift the cylinder", kPick, "target=class:cylinder"},
    {"pick the semi-cylinder", kPick, "target=class:semi_cylinder"},
    {"grab the ball", kPick, "target=class:ball"},
    {"pick up the triangular block", kPick, "target=class:triangular"},
    {"take the hammer", kPick, "target=class:hammer"},
    {"grab the scissors", kPick, "target=class:scissors"},
    {"pick up the screwdriver", kPick, "target=class:screwdriver"},
    {"take the spatula", kPick, "target=class:spatula"},
    {"get the pliers", kPick, "target=class:pliers"},
    // Synonyms.
    {"pick up the rubber duck", kPick, "target=class:duck"},
    {"grab the rubber ducky", kPick, "target=class:duck"},
    {"take the teddy bear", kPick, "target=class:teddy"},
    {"pick up the bear", kPick, "target=class:teddy"},
    {"grab the stuffed animal", kPick, "target=class:teddy"},
    {"pick up the block of wood", kPick, "target=class:cuboid"},
    {"grab the wooden block", kPick, "target=class:cuboid"},
    {"take the brick", kPick, "target=class:cuboid"},
    {"pick up the cube", kPick, "target=class:cuboid"},
    {"move the box", kPick, "target=class:cuboid"},
    {"grab the sphere", kPick, "target=class:ball"},
    {"pick up the wedge", kPick, "target=class:triangular"},
    {"take the triangle", kPick, "target=class:triangular"},
    {"grab the triangular prism", kPick, "target=class:triangular"},
    {"pick up the half cylinder", kPick, "target=class:semi_cylinder"},
    {"grab the semicylinder", kPick, "target=class:semi_cylinder"},
    {"pick up the screw driver", kPick, "target=class:screwdriver"},
    {"take the pair of scissors", kPick, "target=class:scissors"},
    {"grab the pair of pliers", kPick, "target=class:pliers"},
    {"pick up the mallet", kPick, "target=class:hammer"},
    {"grab the lego brick", kPick, "target=class:lego"},
    {"pick up the lego block", kPick, "target=class:lego"},
    {"take the tube", kPick, "target=class:cylinder"},
    {"grab the shears", kPick, "target=class:scissors"},
    {"Pick up the Teddy-Bear, please!", kPick, "target=class:teddy"},
    // Misspellings (edit distance 1-2 on words of 5+ letters).
    {"pick up the bananna", kPick, "target=class:banana"},
    {"grab the scisors", kPick, "target=class:scissors"},
    {"take the hamer", kPick, "target=class:hammer"},
    {"pick up the screwdiver", kPick, "target=class:screwdriver"},
    {"grab the spatual", kPick, "target=class:spatula"},
    {"pick the cylindre", kPick, "target=class:cylinder"},
    {"get the pleirs", kPick, "target=class:pliers"},
    {"grab the trianglar block", kPick, "target=class:triangular"},
    {"pick up the teddie", kPick, "target=class:teddy"},
    {"take the scizzors", kPick, "target=class:scissors"},
    // Categories.
    {"pick up a toy", kPick, "target=category:toys"},
    {"grab a tool", kPick, "target=category:tools"},
    {"take a block", kPick, "target=category:blocks"},
    {"pick up one of the tools", kPick, "target=category:tools"},
    {"put all the tools in the tools zone", kPick, "target=category:tools all dest=tools"},
    {"move the toys to the toys area", kPick, "target=category:toys all dest=toys"},
    // Colours and sizes.
    {"pick up the red ball", kPick, "target=class:ball colour=red"},
    {"grab the yellow duck", kPick, "target=class:duck colour=yellow"},
    {"take the blue block", kPick, "target=category:blocks colour=blue"},
    {"pick up the green one", kPick, "target=any colour=green"},
    {"grab the grey hammer", kPick, "target=class:hammer colour=grey"},
    {"pick up the gray pliers", kPick, "target=class:pliers colour=grey"},
    {"take the big ball", kPick, "target=class:ball size=large"},
    {"grab the small cube", kPick, "target=class:cuboid size=small"},
    {"pick up the long screwdriver", kPick, "target=class:screwdriver size=long"},
    {"grab the tall cylinder", kPick, "target=class:cylinder size=tall"},
    {"take the little red block", kPick, "target=category:blocks colour=red size=small"},
    {"pick up the purple thing", kPick, "target=any colour=purple"},
    // Superlatives and ordinals.
    {"pick up the biggest ball", kPick, "target=class:ball sup=largest"},
    {"grab the smallest block", kPick, "target=category:blocks sup=smallest"},
    {"take the largest toy", kPick, "target=category:toys sup=largest"},
    {"pick up the longest tool", kPick, "target=category:tools sup=longest"},
    {"grab the tallest object", kPick, "target=any sup=tallest"},
    {"pick up the leftmost block", kPick, "target=category:blocks sup=leftmost"},
    {"grab the rightmost tool", kPick, "target=category:tools sup=rightmost"},
    {"take the nearest object", kPick, "target=any sup=nearest"},
    {"grab the closest toy", kPick, "target=category:toys sup=nearest"},
    {"pick up the farthest ball", kPick, "target=class:ball sup=farthest"},
    {"pick up the ball on the left", kPick, "target=class:ball sup=leftmost"},
    {"grab the cube on the right", kPick, "target=class:cuboid sup=rightmost"},
    {"pick up the second ball", kPick, "target=class:ball ord=2"},
    {"take the third block from the left", kPick, "target=category:blocks sup=leftmost ord=3"},
    {"grab the first tool", kPick, "target=category:tools ord=1"},
    {"pick up the biggest red ball", kPick, "target=class:ball colour=red sup=largest"},
    // Spatial relations.
    {"pick up the block left of the banana", kPick,
     "target=category:blocks rel=left_of anchor=class:banana"},
    {"grab the ball to the left of the duck", kPick, "target=class:ball rel=left_of anchor=class:duck"},
    {"take the tool right of the cube", kPick, "target=category:tools rel=right_of anchor=class:cuboid"},
    {"pick up the toy to the right of the hammer", kPick,
     "target=category:toys rel=right_of anchor=class:hammer"},
    {"grab the object nearest to the pear", kPick, "target=any rel=nearest_to anchor=class:pear"},
    {"pick up the ball closest to the teddy bear", kPick,
     "target=class:ball rel=nearest_to anchor=class:teddy"},
    {"take the block next to the scissors", kPick,
     "target=category:blocks rel=nearest_to anchor=class:scissors"},
    {"grab the duck behind the cylinder", kPick, "target=class:duck rel=behind anchor=class:cylinder"},
    {"pick up the cube in front of the wedge", kPick,
     "target=class:cuboid rel=in_front_of anchor=class:triangular"},
    {"grab the tool farthest from the banana", kPick,
     "target=category:tools rel=farthest_from anchor=class:banana"},
    {"pick up the red block near the yellow duck", kPick,
     "target=category:blocks colour=red rel=nearest_to anchor=class:duck colour=yellow"},
    {"take the thing beside the lego", kPick, "target=any rel=nearest_to anchor=class:lego"},
    // Destinations.
    {"put the ball into the blocks zone", kPick, "target=class:ball dest=blocks"},
    {"place the duck in the toys zone", kPick, "target=class:duck dest=toys"},
    {"move the hammer to the tools area", kPick, "target=class:hammer dest=tools"},
    {"put the banana on the left zone", kPick, "target=class:banana dest=unknown/left"},
    {"put the pear in the right zone", kPick, "target=class:pear dest=unknown/right"},
    {"place the cube in the middle zone", kPick, "target=class:cuboid dest=unknown/middle"},
    {"move the spatula to the zone on the left", kPick, "target=class:spatula dest=unknown/left"},
    {"put the teddy with the other toys", kPick, "target=class:teddy dest=toys"},
    {"put the pliers in the toolbox", kPick, "target=class:pliers dest=tools"},
    {"drop the duck into the toy box", kPick, "target=class:duck dest=toys"},
    {"put the scissors into the tool region", kPick, "target=class:scissors dest=tools"},
    {"place the ball on the left into the blocks zone", kPick,
     "target=class:ball sup=leftmost dest=blocks"},
    {"put the block left of the banana in the blocks zone", kPick,
     "target=category:blocks rel=left_of anchor=class:banana dest=blocks"},
    {"move the biggest ball to the toys zone", kPick, "target=class:ball sup=largest dest=toys"},
    // All objects: only an unrestricted "every object" sorts the table.
    {"sort the table", kSort, "target=any all"},
    {"clean up the table", kSort, "target=any all"},
    {"tidy up the desk", kSort, "target=any all"},
    {"put every object in its zone", kSort, "target=any all"},
    {"sort everything", kSort, "target=any all"},
    {"organise the table please", kSort, "target=any all"},
    {"put all the balls in the blocks zone", kPick, "target=class:ball all dest=blocks"},
    {"move every tool to the tools zone", kPick, "target=category:tools all dest=tools"},
    {"pick up all the bananas", kPick, "target=class:banana all"},
    {"put the cubes into the blocks area", kPick, "target=class:cuboid all dest=blocks"},
    // Plain "any".
    {"pick up something", kPick, "target=any"},
    {"grab an object", kPick, "target=any"},
    // Sorting the table, in the phrasings people use.
    {"tidy up the table", kSort, "target=any all"},
    {"Tidy up the table!", kSort, "target=any all"},
    {"clean up", kSort, "target=any all"},
    {"tidy up", kSort, "target=any all"},
    {"clear up the workspace", kSort, "target=any all"},
    {"put everything away", kSort, "target=any all"},
    {"put away all the objects", kSort, "target=any all"},
    {"sort all the objects", kSort, "target=any all"},
    {"put each object in its zone", kSort, "target=any all"},
    {"put all objects in their zones", kSort, "target=any all"},
    {"declutter the desk", kSort, "target=any all"},
    {"please arrange the table", kSort, "target=any all"},
    {"put everything in the toys zone", kSort, "target=any all dest=toys"},
    {"put every object left of the duck in its zone",
     kPick, "target=any all rel=left_of anchor=class:duck"},
    // A zone that is not one of the three is no destination: the object's own zone.
    {"put the banana in the fruit zone", kPick, "target=class:banana"},

};
// clang-format on

TEST(InstructionParserTest, PhraseTableHasEnoughRows) { EXPECT_GE(kPhraseTable.size(), 130u); }

TEST(InstructionParserTest, ParsesEveryPhraseInTheTable) {
  int failures = 0;
  for (const Row& row : kPhraseTable) {
    const auto parsed = ParseInstruction(row.phrase);
    if (!parsed.ok()) {
      ADD_FAILURE() << "\"" << row.phrase << "\": " << parsed.status();
      ++failures;
      continue;
    }
    const bool ok = parsed->kind == row.kind && parsed->Describe() == row.expected;
    EXPECT_EQ(TaskKindName(parsed->kind), std::string(TaskKindName(row.kind)))
        << "phrase \"" << row.phrase << "\"";
    EXPECT_EQ(parsed->Describe(), row.expected)
        << "phrase \"" << row.phrase << "\" normalized to \"" << parsed->normalized << "\"";
    if (!ok) ++failures;
  }
  EXPECT_EQ(failures, 0);
}

TEST(InstructionParserTest, UnknownObjectsAreNotFoundNamingTheWord) {
  EXPECT_THAT(ParseInstruction("pick up the giraffe"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("'giraffe'")));
  EXPECT_THAT(ParseInstruction("grab the coffee mug"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("'mug'")));
  EXPECT_THAT(ParseInstruction("take the knife"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("unknown object 'knife'")));
  EXPECT_THAT(ParseInstruction("pick up the ball left of the elephant"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("'elephant'")));
  EXPECT_THAT(ParseInstruction("fetch the spoon"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("'spoon'")));
}

TEST(InstructionParserTest, RejectsEmptyAndOverlongInstructions) {
  EXPECT_THAT(ParseInstruction(""),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("instruction is empty")));
  EXPECT_THAT(ParseInstruction("  ,.!  "),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("empty")));
  EXPECT_THAT(ParseInstruction(std::string(600, 'a')),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("too long")));
}

TEST(InstructionParserTest, KeepsTextAndNormalizedForm) {
  const auto parsed = ParseInstruction("Pick up the Bananna!");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->text, "Pick up the Bananna!");
  EXPECT_EQ(parsed->normalized, "pick the banana");
  EXPECT_EQ(parsed->target.object.object_class, ObjectClass::kBanana);
  EXPECT_EQ(parsed->target.object.category, Category::kToys);
}

TEST(EditDistanceTest, CountsTranspositionsAsOne) {
  EXPECT_EQ(EditDistance("spatula", "spatual"), 1);
  EXPECT_EQ(EditDistance("hammer", "hamer"), 1);
  EXPECT_EQ(EditDistance("scissors", "scizzors"), 2);
  EXPECT_EQ(EditDistance("", "abc"), 3);
  EXPECT_EQ(EditDistance("duck", "duck"), 0);
}

struct IntentRow {
  const char* phrase;
  TaskKind kind;
  ObjectClass target_class;
  std::optional<std::string> zone;
};

// What the coordinator's loop runs: its shape, the class it tracks, GetPlaceTarget's override.
const std::vector<IntentRow> kIntentTable = {
    {"put the hammer in the tools zone", kPick, ObjectClass::kHammer, "tools"},
    {"Put the Semi-Cylinder into the blocks zone", kPick, ObjectClass::kSemiCylinder, "blocks"},
    {"put the semi_cylinder in the toys zone", kPick, ObjectClass::kSemiCylinder, "toys"},
    {"put the banana in the fruit zone", kPick, ObjectClass::kBanana, std::nullopt},
    {"pick up the pliers", kPick, ObjectClass::kPliers, std::nullopt},
    {"take the hamer", kPick, ObjectClass::kHammer, std::nullopt},
    {"put the pliers in the toolbox", kPick, ObjectClass::kPliers, "tools"},
    {"put the banana on the left zone", kPick, ObjectClass::kBanana, std::nullopt},
    {"grab a tool", kPick, ObjectClass::kUnknown, std::nullopt},
    {"put all the balls in the blocks zone", kPick, ObjectClass::kBall, "blocks"},
    {"pick up the red one next to the duck", kPick, ObjectClass::kUnknown, std::nullopt},
    {"put every object in its zone", kSort, ObjectClass::kUnknown, std::nullopt},
    {"sort the table", kSort, ObjectClass::kUnknown, std::nullopt},
    {"tidy up the table", kSort, ObjectClass::kUnknown, std::nullopt},
    {"clean up", kSort, ObjectClass::kUnknown, std::nullopt},
    {"put everything away", kSort, ObjectClass::kUnknown, std::nullopt},
    {"put everything in the toys zone", kSort, ObjectClass::kUnknown, "toys"},
    // Not parsable: a pick-and-place of nothing named (perception reports why).
    {"put the giraffe in the toys zone", kPick, ObjectClass::kUnknown, std::nullopt},
    {"", kPick, ObjectClass::kUnknown, std::nullopt},
};

TEST(TaskIntentTest, ReadsKindClassAndZone) {
  for (const IntentRow& row : kIntentTable) {
    const TaskIntent intent = ReadTaskIntent(row.phrase);
    EXPECT_EQ(TaskKindName(intent.kind), std::string(TaskKindName(row.kind)))
        << "phrase \"" << row.phrase << "\"";
    EXPECT_EQ(ObjectClassName(intent.target_class), std::string(ObjectClassName(row.target_class)))
        << "phrase \"" << row.phrase << "\"";
    EXPECT_EQ(intent.destination_zone, row.zone) << "phrase \"" << row.phrase << "\"";
  }
}

TEST(TaskIntentTest, OverlongInstructionIsAPlainPickAndPlace) {
  const TaskIntent intent = ReadTaskIntent("sort the table " + std::string(600, 'a'));
  EXPECT_EQ(intent.kind, kPick);
  EXPECT_EQ(intent.target_class, ObjectClass::kUnknown);
  EXPECT_FALSE(intent.destination_zone.has_value());
}

TEST(TaskKindTest, Names) {
  EXPECT_STREQ(TaskKindName(kPick), "pick_and_place");
  EXPECT_STREQ(TaskKindName(kSort), "sort_table");
}

}  // namespace
}  // namespace clasp::language
