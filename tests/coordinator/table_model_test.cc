// The table model (issue 11): tracks keep their identity when perception renumbers its
// objects, follow an object carried into its zone, survive a frame that hides them, and tell
// the sort which perception ids are done.

#include "services/coordinator/table_model.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace clasp::coordinator {
namespace {

using ::testing::ElementsAre;
using ::testing::IsEmpty;

std::vector<Zone> Zones() {
  Zone toys;
  toys.category = Category::kToys;
  toys.name = "toys";
  toys.center_B = {0.30, 0.20};
  toys.size_m = {0.10, 0.10};
  Zone blocks;
  blocks.category = Category::kBlocks;
  blocks.name = "blocks";
  blocks.center_B = {0.30, -0.20};
  blocks.size_m = {0.10, 0.10};
  return {toys, blocks};
}

ObjectInstance Object(int id, ObjectClass c, double x_m, double y_m) {
  ObjectInstance o;
  o.id = id;
  o.best_class = c;
  o.p_BCentroid = {x_m, y_m, 0.02};
  o.length_m = 0.05;
  o.width_m = 0.03;
  return o;
}

Scene SceneOf(std::vector<ObjectInstance> objects) {
  Scene s;
  s.objects = std::move(objects);
  return s;
}

TEST(TableModelTest, TracksKeepTheirIdentityWhenPerceptionRenumbers) {
  TableModel model;
  model.Observe("a",
                SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0),
                         Object(2, ObjectClass::kCuboid, 0.35, 0.05)}),
                Zones());
  ASSERT_EQ(model.tracks().size(), 2u);
  // The same table, numbered the other way round and shifted by 5 mm.
  model.Observe("b",
                SceneOf({Object(1, ObjectClass::kCuboid, 0.355, 0.05),
                         Object(2, ObjectClass::kDuck, 0.25, 0.005)}),
                Zones());
  ASSERT_EQ(model.tracks().size(), 2u);
  EXPECT_EQ(model.TrackIdOf("b", 2), 1);
  EXPECT_EQ(model.TrackIdOf("b", 1), 2);
  EXPECT_EQ(model.tracks()[0].seen, 2);
  EXPECT_EQ(model.tracks()[0].label, ObjectClass::kDuck);
}

TEST(TableModelTest, AnObjectCarriedIntoItsZoneIsDoneAndExcluded) {
  TableModel model;
  model.Observe("a",
                SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0),
                         Object(2, ObjectClass::kCuboid, 0.35, 0.05)}),
                Zones());
  EXPECT_THAT(model.ExcludedIds("a"), IsEmpty());
  EXPECT_THAT(model.ExcludedIds("a", 1), ElementsAre(1));
  // The duck is now in the toys zone, 20 cm away: matched by class (and by the loop's hint).
  model.Observe("b",
                SceneOf({Object(7, ObjectClass::kCuboid, 0.35, 0.05),
                         Object(9, ObjectClass::kDuck, 0.30, 0.20)}),
                Zones(), /*hint_track=*/1, /*hint_id=*/9);
  ASSERT_EQ(model.tracks().size(), 2u);
  EXPECT_EQ(model.tracks()[0].state, TrackState::kInZone);
  EXPECT_EQ(model.tracks()[1].state, TrackState::kOnTable);
  EXPECT_THAT(model.ExcludedIds("b"), ElementsAre(9));
  // Displaced out of its zone later: on the table again, to be sorted.
  model.Observe("c",
                SceneOf({Object(1, ObjectClass::kDuck, 0.30, 0.10),
                         Object(2, ObjectClass::kCuboid, 0.35, 0.05)}),
                Zones());
  EXPECT_EQ(model.tracks()[0].state, TrackState::kOnTable);
  EXPECT_THAT(model.ExcludedIds("c"), IsEmpty());
  EXPECT_EQ(model.Confirmed().size(), 2u);
}

TEST(TableModelTest, AHiddenObjectIsLostOnlyAfterTwoFramesWithoutIt) {
  TableModel model;
  model.Observe("a",
                SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0),
                         Object(2, ObjectClass::kCuboid, 0.35, 0.05)}),
                Zones());
  model.Observe("b", SceneOf({Object(1, ObjectClass::kCuboid, 0.35, 0.05)}), Zones());
  EXPECT_EQ(model.tracks()[0].state, TrackState::kOnTable);  // hidden once: still there
  EXPECT_EQ(model.tracks()[0].misses, 1);
  model.Observe("c",
                SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0),
                         Object(2, ObjectClass::kCuboid, 0.35, 0.05)}),
                Zones());
  EXPECT_EQ(model.tracks().size(), 2u);  // seen again: the same track, not a new one
  model.Observe("d", SceneOf({Object(1, ObjectClass::kCuboid, 0.35, 0.05)}), Zones());
  model.Observe("e", SceneOf({Object(1, ObjectClass::kCuboid, 0.35, 0.05)}), Zones());
  EXPECT_EQ(model.tracks()[0].state, TrackState::kLost);
  // A lost object seen at least twice is still one of the table's objects (it fell off).
  EXPECT_EQ(model.Confirmed().size(), 2u);
}

TEST(TableModelTest, AOneFrameMisdetectionIsNotAnObject) {
  TableModel model;
  model.Observe("a",
                SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0),
                         Object(2, ObjectClass::kHammer, 0.40, -0.10)}),
                Zones());
  model.Observe("b", SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0)}), Zones());
  ASSERT_EQ(model.Confirmed().size(), 1u);
  EXPECT_EQ(model.Confirmed()[0]->label, ObjectClass::kDuck);
  EXPECT_THAT(model.Summary(), ::testing::HasSubstr("1 tracked"));
}

TEST(TableModelTest, AClassFlickerKeepsTheTrackByItsFootprint) {
  TableModel model;
  ObjectInstance a = Object(1, ObjectClass::kPear, 0.25, 0.0);
  a.mask = cv::Mat::zeros(20, 20, CV_8UC1);
  a.mask(cv::Rect(2, 2, 8, 8)).setTo(255);
  model.Observe("a", SceneOf({a}), Zones());
  ObjectInstance b = a;
  b.best_class = ObjectClass::kBall;  // perception calls it something else this once
  b.p_BCentroid.x() += 0.04;          // and its depth centroid jumps
  model.Observe("b", SceneOf({b}), Zones());
  ASSERT_EQ(model.tracks().size(), 1u);
  EXPECT_EQ(model.tracks()[0].label, ObjectClass::kPear);  // the majority keeps the first
  EXPECT_EQ(model.tracks()[0].seen, 2);
}

cv::Mat Square(int x, int y) {
  cv::Mat m = cv::Mat::zeros(40, 40, CV_8UC1);
  m(cv::Rect(x, y, 8, 8)).setTo(255);
  return m;
}

TEST(TableModelTest, AnObjectUnderANeighboursMaskIsHiddenNotLost) {
  TableModel model;
  ObjectInstance duck = Object(1, ObjectClass::kDuck, 0.25, 0.0);
  duck.mask = Square(4, 4);
  ObjectInstance banana = Object(2, ObjectClass::kBanana, 0.30, 0.0);
  banana.mask = Square(20, 20);
  model.Observe("a", SceneOf({duck, banana}), Zones());
  model.Observe("a2", SceneOf({duck, banana}), Zones());
  // The banana now covers where the duck was (one blob): the duck is hidden, not missing.
  ObjectInstance blob = banana;
  blob.mask = Square(4, 4) | Square(20, 20);
  for (const char* image : {"b", "c", "d"}) model.Observe(image, SceneOf({blob}), Zones());
  EXPECT_EQ(model.tracks()[0].state, TrackState::kOnTable);
  EXPECT_EQ(model.tracks()[0].hidden_by, 2);
  EXPECT_EQ(model.Confirmed().size(), 2u);
}

TEST(TableModelTest, AnObjectCoveredByOneCarriedOntoItsSpotWasDisplaced) {
  TableModel model;
  ObjectInstance ball = Object(1, ObjectClass::kBall, 0.30, -0.20);
  ball.mask = Square(4, 4);
  ObjectInstance cube = Object(2, ObjectClass::kCuboid, 0.40, 0.0);
  cube.mask = Square(20, 20);
  model.Observe("a", SceneOf({ball, cube}), Zones());
  // The cuboid is carried onto the ball's spot (the loop's hint); the ball is gone.
  ObjectInstance placed = cube;
  placed.id = 5;
  placed.p_BCentroid = ball.p_BCentroid;
  placed.mask = Square(4, 4);
  model.Observe("b", SceneOf({placed}), Zones(), /*hint_track=*/2, /*hint_id=*/5);
  model.Observe("c", SceneOf({placed}), Zones());
  EXPECT_EQ(model.tracks()[0].hidden_by, 0);
  EXPECT_EQ(model.tracks()[0].state, TrackState::kLost);
  EXPECT_EQ(model.tracks()[1].state, TrackState::kInZone);
}

TEST(TableModelTest, ObservingTheSameImageTwiceIsANoOp) {
  TableModel model;
  const Scene s = SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0)});
  model.Observe("a", s, Zones());
  model.Observe("a", s, Zones());
  EXPECT_EQ(model.tracks()[0].seen, 1);
}

}  // namespace
}  // namespace clasp::coordinator
