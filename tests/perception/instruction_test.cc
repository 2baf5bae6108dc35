// Perception's side of the language front end (services/common/language, tested on its
// phrase table in tests/common/language_test.cc): the colour words of an instruction are
// matched against the basic colour name of an instance's dominant colour.

#include "gtest/gtest.h"
#include "services/perception/target_resolver.h"

namespace clasp::perception {
namespace {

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
