// Instruction parsing on a phrase table: every row asserts the whole parse through
// ParsedInstruction::Describe() (target, attributes, relation, anchor, destination).

#include "services/perception/instruction.h"

#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"

namespace clasp::perception {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

struct Row {
  const char* phrase;
  const char* expected;
};

// clang-format off
const std::vector<Row> kPhraseTable = {
    // Plain class names, one per class.
    {"pick up the banana", "target=class:banana"},
    {"grab the duck", "target=class:duck"},
    {"take the lego", "target=class:lego"},
    {"get the pear", "target=class:pear"},
    {"pick up the teddy", "target=class:teddy"},
    {"move the cuboid", "target=class:cuboid"},
    {"lift the cylinder", "target=class:cylinder"},
    {"pick the semi-cylinder", "target=class:semi_cylinder"},
    {"grab the ball", "target=class:ball"},
    {"pick up the triangular block", "target=class:triangular"},
    {"take the hammer", "target=class:hammer"},
    {"grab the scissors", "target=class:scissors"},
    {"pick up the screwdriver", "target=class:screwdriver"},
    {"take the spatula", "target=class:spatula"},
    {"get the pliers", "target=class:pliers"},
    // Synonyms.
    {"pick up the rubber duck", "target=class:duck"},
    {"grab the rubber ducky", "target=class:duck"},
    {"take the teddy bear", "target=class:teddy"},
    {"pick up the bear", "target=class:teddy"},
    {"grab the stuffed animal", "target=class:teddy"},
    {"pick up the block of wood", "target=class:cuboid"},
    {"grab the wooden block", "target=class:cuboid"},
    {"take the brick", "target=class:cuboid"},
    {"pick up the cube", "target=class:cuboid"},
    {"move the box", "target=class:cuboid"},
    {"grab the sphere", "target=class:ball"},
    {"pick up the wedge", "target=class:triangular"},
    {"take the triangle", "target=class:triangular"},
    {"grab the triangular prism", "target=class:triangular"},
    {"pick up the half cylinder", "target=class:semi_cylinder"},
    {"grab the semicylinder", "target=class:semi_cylinder"},
    {"pick up the screw driver", "target=class:screwdriver"},
    {"take the pair of scissors", "target=class:scissors"},
    {"grab the pair of pliers", "target=class:pliers"},
    {"pick up the mallet", "target=class:hammer"},
    {"grab the lego brick", "target=class:lego"},
    {"pick up the lego block", "target=class:lego"},
    {"take the tube", "target=class:cylinder"},
    {"grab the shears", "target=class:scissors"},
    {"Pick up the Teddy-Bear, please!", "target=class:teddy"},
    // Misspellings (edit distance 1-2 on words of 5+ letters).
    {"pick up the bananna", "target=class:banana"},
    {"grab the scisors", "target=class:scissors"},
    {"take the hamer", "target=class:hammer"},
    {"pick up the screwdiver", "target=class:screwdriver"},
    {"grab the spatual", "target=class:spatula"},
    {"pick the cylindre", "target=class:cylinder"},
    {"get the pleirs", "target=class:pliers"},
    {"grab the trianglar block", "target=class:triangular"},
    {"pick up the teddie", "target=class:teddy"},
    {"take the scizzors", "target=class:scissors"},
    // Categories.
    {"pick up a toy", "target=category:toys"},
    {"grab a tool", "target=category:tools"},
    {"take a block", "target=category:blocks"},
    {"pick up one of the tools", "target=category:tools"},
    {"put all the tools in the tools zone", "target=category:tools all dest=tools"},
    {"move the toys to the toys area", "target=category:toys all dest=toys"},
    // Colours and sizes.
    {"pick up the red ball", "target=class:ball colour=red"},
    {"grab the yellow duck", "target=class:duck colour=yellow"},
    {"take the blue block", "target=category:blocks colour=blue"},
    {"pick up the green one", "target=any colour=green"},
    {"grab the grey hammer", "target=class:hammer colour=grey"},
    {"pick up the gray pliers", "target=class:pliers colour=grey"},
    {"take the big ball", "target=class:ball size=large"},
    {"grab the small cube", "target=class:cuboid size=small"},
    {"pick up the long screwdriver", "target=class:screwdriver size=long"},
    {"grab the tall cylinder", "target=class:cylinder size=tall"},
    {"take the little red block", "target=category:blocks colour=red size=small"},
    {"pick up the purple thing", "target=any colour=purple"},
    // Superlatives and ordinals.
    {"pick up the biggest ball", "target=class:ball sup=largest"},
    {"grab the smallest block", "target=category:blocks sup=smallest"},
    {"take the largest toy", "target=category:toys sup=largest"},
    {"pick up the longest tool", "target=category:tools sup=longest"},
    {"grab the tallest object", "target=any sup=tallest"},
    {"pick up the leftmost block", "target=category:blocks sup=leftmost"},
    {"grab the rightmost tool", "target=category:tools sup=rightmost"},
    {"take the nearest object", "target=any sup=nearest"},
    {"grab the closest toy", "target=category:toys sup=nearest"},
    {"pick up the farthest ball", "target=class:ball sup=farthest"},
    {"pick up the ball on the left", "target=class:ball sup=leftmost"},
    {"grab the cube on the right", "target=class:cuboid sup=rightmost"},
    {"pick up the second ball", "target=class:ball ord=2"},
    {"take the third block from the left", "target=category:blocks sup=leftmost ord=3"},
    {"grab the first tool", "target=category:tools ord=1"},
    {"pick up the biggest red ball", "target=class:ball colour=red sup=largest"},
    // Spatial relations.
    {"pick up the block left of the banana",
     "target=category:blocks rel=left_of anchor=class:banana"},
    {"grab the ball to the left of the duck", "target=class:ball rel=left_of anchor=class:duck"},
    {"take the tool right of the cube", "target=category:tools rel=right_of anchor=class:cuboid"},
    {"pick up the toy to the right of the hammer",
     "target=category:toys rel=right_of anchor=class:hammer"},
    {"grab the object nearest to the pear", "target=any rel=nearest_to anchor=class:pear"},
    {"pick up the ball closest to the teddy bear",
     "target=class:ball rel=nearest_to anchor=class:teddy"},
    {"take the block next to the scissors",
     "target=category:blocks rel=nearest_to anchor=class:scissors"},
    {"grab the duck behind the cylinder", "target=class:duck rel=behind anchor=class:cylinder"},
    {"pick up the cube in front of the wedge",
     "target=class:cuboid rel=in_front_of anchor=class:triangular"},
    {"grab the tool farthest from the banana",
     "target=category:tools rel=farthest_from anchor=class:banana"},
    {"pick up the red block near the yellow duck",
     "target=category:blocks colour=red rel=nearest_to anchor=class:duck colour=yellow"},
    {"take the thing beside the lego", "target=any rel=nearest_to anchor=class:lego"},
    // Destinations.
    {"put the ball into the blocks zone", "target=class:ball dest=blocks"},
    {"place the duck in the toys zone", "target=class:duck dest=toys"},
    {"move the hammer to the tools area", "target=class:hammer dest=tools"},
    {"put the banana on the left zone", "target=class:banana dest=unknown/left"},
    {"put the pear in the right zone", "target=class:pear dest=unknown/right"},
    {"place the cube in the middle zone", "target=class:cuboid dest=unknown/middle"},
    {"move the spatula to the zone on the left", "target=class:spatula dest=unknown/left"},
    {"put the teddy with the other toys", "target=class:teddy dest=toys"},
    {"put the pliers in the toolbox", "target=class:pliers dest=tools"},
    {"drop the duck into the toy box", "target=class:duck dest=toys"},
    {"put the scissors into the tool region", "target=class:scissors dest=tools"},
    {"place the ball on the left into the blocks zone",
     "target=class:ball sup=leftmost dest=blocks"},
    {"put the block left of the banana in the blocks zone",
     "target=category:blocks rel=left_of anchor=class:banana dest=blocks"},
    {"move the biggest ball to the toys zone", "target=class:ball sup=largest dest=toys"},
    // All objects.
    {"sort the table", "target=any all"},
    {"clean up the table", "target=any all"},
    {"tidy up the desk", "target=any all"},
    {"put every object in its zone", "target=any all"},
    {"sort everything", "target=any all"},
    {"organise the table please", "target=any all"},
    {"put all the balls in the blocks zone", "target=class:ball all dest=blocks"},
    {"move every tool to the tools zone", "target=category:tools all dest=tools"},
    {"pick up all the bananas", "target=class:banana all"},
    {"put the cubes into the blocks area", "target=class:cuboid all dest=blocks"},
    // Plain "any".
    {"pick up something", "target=any"},
    {"grab an object", "target=any"},
};
// clang-format on

TEST(InstructionParserTest, PhraseTableHasEnoughRows) { EXPECT_GE(kPhraseTable.size(), 100u); }

TEST(InstructionParserTest, ParsesEveryPhraseInTheTable) {
  int failures = 0;
  for (const Row& row : kPhraseTable) {
    const auto parsed = ParseInstruction(row.phrase);
    if (!parsed.ok()) {
      ADD_FAILURE() << "\"" << row.phrase << "\": " << parsed.status();
      ++failures;
      continue;
    }
    EXPECT_EQ(parsed->Describe(), row.expected)
        << "phrase \"" << row.phrase << "\" normalized to \"" << parsed->normalized << "\"";
    if (parsed->Describe() != row.expected) ++failures;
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

TEST(ColourOfTest, NamesBasicColours) {
  EXPECT_EQ(ColourOf({220, 30, 30}), ColourName::kRed);
  EXPECT_EQ(ColourOf({240, 220, 40}), ColourName::kYellow);
  EXPECT_EQ(ColourOf({40, 180, 60}), ColourName::kGreen);
  EXPECT_EQ(ColourOf({40, 70, 220}), ColourName::kBlue);
  EXPECT_EQ(ColourOf({130, 60, 190}), ColourName::kPurple);
  EXPECT_EQ(ColourOf({245, 140, 30}), ColourName::kOrange);
  EXPECT_EQ(ColourOf({120, 120, 125}), ColourName::kGrey);
  EXPECT_EQ(ColourOf({250, 250, 250}), ColourName::kWhite);
  EXPECT_EQ(ColourOf({10, 10, 10}), ColourName::kBlack);
}

}  // namespace
}  // namespace clasp::perception
