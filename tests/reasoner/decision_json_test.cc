#include "services/reasoner/decision_json.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "tests/status_matchers.h"

namespace clasp::reasoner {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

GraspDecision Sample() {
  GraspDecision d;
  d.target_id = 3;
  d.target_class = ObjectClass::kBanana;
  d.grasp.p1_px = Eigen::Vector2d(100.5, 80.25);
  d.grasp.p2_px = Eigen::Vector2d(110.5, 95.125);
  d.width_m = 0.0312345678901;
  d.category = Category::kToys;
  d.zone = "toys";
  d.energy = 0.1234567890123;
  d.score = 0.87654321;
  d.rationale = "banana: middle \"quoted\"\nline";
  d.source = DecisionSource::kAnalytic;
  d.alternatives.push_back({Eigen::Vector2d(90, 80), Eigen::Vector2d(101, 96)});
  return d;
}

// The JSON of Sample() with one key's value replaced by `value` (raw text, may be invalid JSON).
std::string WithField(const std::string& key, const std::string& value) {
  nlohmann::ordered_json j = nlohmann::ordered_json::parse(DecisionToJson(Sample()));
  EXPECT_TRUE(j.contains(key)) << key;
  j[key] = "@@VALUE@@";
  std::string text = j.dump();
  text.replace(text.find("\"@@VALUE@@\""), 11, value);
  return text;
}

std::string Without(const std::string& key) {
  nlohmann::ordered_json j = nlohmann::ordered_json::parse(DecisionToJson(Sample()));
  j.erase(key);
  return j.dump();
}

TEST(DecisionJson, RoundTripIsExactAndDeterministic) {
  const GraspDecision d = Sample();
  const std::string json = DecisionToJson(d);
  EXPECT_EQ(json, DecisionToJson(d));
  auto back = DecisionFromJson(json);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->target_id, 3);
  EXPECT_EQ(back->target_class, ObjectClass::kBanana);
  EXPECT_EQ(back->grasp.p1_px, d.grasp.p1_px);
  EXPECT_EQ(back->grasp.p2_px, d.grasp.p2_px);
  EXPECT_EQ(back->width_m, d.width_m);
  EXPECT_EQ(back->energy, d.energy);
  EXPECT_EQ(back->score, d.score);
  EXPECT_EQ(back->category, Category::kToys);
  EXPECT_EQ(back->zone, "toys");
  EXPECT_EQ(back->rationale, d.rationale);
  EXPECT_EQ(back->source, DecisionSource::kAnalytic);
  ASSERT_EQ(back->alternatives.size(), 1u);
  EXPECT_EQ(back->alternatives[0].p2_px, Eigen::Vector2d(101, 96));
  EXPECT_EQ(DecisionToJson(*back), json);
  // Key order follows the schema.
  EXPECT_LT(json.find("\"target_id\""), json.find("\"center_px\""));
  EXPECT_LT(json.find("\"center_px\""), json.find("\"p1_px\""));
}

TEST(DecisionJson, AcceptsMarkdownFences) {
  const std::string json = DecisionToJson(Sample());
  for (const std::string& reply :
       {"```json\n" + json + "\n```", "```\n" + json + "\n```", "  \n" + json + "\n\n",
        "Here is the grasp:\n```json\n" + json + "\n```\nGood luck."}) {
    auto d = DecisionFromJson(reply);
    ASSERT_TRUE(d.ok()) << reply << " -> " << d.status();
    EXPECT_EQ(d->grasp.p1_px, Sample().grasp.p1_px);
  }
}

TEST(DecisionJson, RejectsEmptyAndMalformed) {
  EXPECT_THAT(DecisionFromJson(""),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("empty")));
  EXPECT_THAT(DecisionFromJson("```json\n```"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("empty")));
  EXPECT_THAT(DecisionFromJson("{\"target_id\": 3,"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not valid JSON")));
  EXPECT_THAT(DecisionFromJson("[1, 2]"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("JSON object")));
}

TEST(DecisionJson, RejectsNonFiniteNamingTheField) {
  EXPECT_THAT(DecisionFromJson(WithField("width_m", "NaN")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"width_m\"")));
  EXPECT_THAT(DecisionFromJson(WithField("p1_px", "[NaN, 3]")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"p1_px\"")));
  EXPECT_THAT(DecisionFromJson(WithField("angle_rad", "Infinity")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"angle_rad\"")));
  EXPECT_THAT(DecisionFromJson(WithField("width_m", "1e999")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"width_m\"")));
  EXPECT_THAT(DecisionFromJson(WithField("width_m", "null")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"width_m\" is null")));
  GraspDecision nan = Sample();
  nan.width_m = std::nan("");
  EXPECT_THAT(DecisionFromJson(DecisionToJson(nan)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"width_m\"")));
}

TEST(DecisionJson, RejectsMissingFieldsNamingThem) {
  for (const char* key : {"target_id", "center_px", "angle_rad", "width_m", "p1_px", "p2_px",
                          "category", "zone", "rationale"}) {
    EXPECT_THAT(DecisionFromJson(Without(key)),
                StatusIs(absl::StatusCode::kInvalidArgument,
                         HasSubstr("\"" + std::string(key) + "\" is missing")))
        << key;
  }
  // Optional fields may be left out.
  auto d = DecisionFromJson(Without("alternatives"));
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_TRUE(d->alternatives.empty());
  EXPECT_TRUE(DecisionFromJson(Without("score")).ok());
}

TEST(DecisionJson, RejectsWrongTypesAndValues) {
  EXPECT_THAT(DecisionFromJson(WithField("target_id", "\"3\"")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"target_id\"")));
  EXPECT_THAT(
      DecisionFromJson(WithField("width_m", "\"3 cm\"")),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"width_m\" must be a number")));
  EXPECT_THAT(DecisionFromJson(WithField("p1_px", "[1, 2, 3]")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"p1_px\"")));
  EXPECT_THAT(
      DecisionFromJson(WithField("width_m", "-0.01")),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"width_m\" must be positive")));
  EXPECT_THAT(DecisionFromJson(WithField("category", "\"fruit\"")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"category\"")));
  EXPECT_THAT(DecisionFromJson(WithField("target_class", "\"spoon\"")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"target_class\"")));
  EXPECT_THAT(DecisionFromJson(WithField("score", "1.5")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"score\"")));
  EXPECT_THAT(DecisionFromJson(WithField("alternatives", "[{\"p1_px\": [1, 2]}]")),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("\"alternatives[0].p2_px\" is missing")));
  // The redundant centre and angle must agree with the contacts.
  EXPECT_THAT(DecisionFromJson(WithField("center_px", "[10, 10]")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"center_px\"")));
  EXPECT_THAT(DecisionFromJson(WithField("angle_rad", "1.5")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("\"angle_rad\"")));
}

}  // namespace
}  // namespace clasp::reasoner
