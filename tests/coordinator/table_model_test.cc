// The table model (issue 11): tracks keep their identity when perception renumbers its
// objects, follow an object carried into its zone, survive a frame that hides them, and tell
// the sort which perception ids are done. The final observation's counts: an object merged in
// the view with a touching neighbour stays in its zone (only when the blob has the area for
// it), a fragment of a split blob is no new object, the depth image keeps an object that
// perception left out, and an object that is really gone is not counted as placed.

#include "services/coordinator/table_model.h"

#include <cmath>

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

// A tool laid across a placed one in the tools zone (here: blocks): one blob, with more area
// than the placed one had alone. The covered object is merged in the view, in its zone, even
// though the blob's centroid is on its very spot.
TEST(TableModelTest, AnObjectMergedWithOneLaidAcrossItStaysInItsZone) {
  TableModel model;
  ObjectInstance cube = Object(1, ObjectClass::kCuboid, 0.30, -0.20);  // in the blocks zone
  cube.mask = Square(4, 4);                                            // 64 px
  ObjectInstance block = Object(2, ObjectClass::kCylinder, 0.40, 0.0);
  block.mask = Square(24, 24);
  model.Observe("a", SceneOf({cube, block}), Zones());
  ASSERT_EQ(model.tracks()[0].state, TrackState::kInZone);
  // The cylinder is carried onto the cuboid's spot; one blob of 64 + 48 px (they overlap).
  ObjectInstance blob = block;
  blob.id = 5;
  blob.p_BCentroid = cube.p_BCentroid;
  blob.mask = Square(4, 4) | Square(10, 4);
  model.Observe("b", SceneOf({blob}), Zones(), /*hint_track=*/2, /*hint_id=*/5);
  model.Observe("c", SceneOf({blob}), Zones());
  model.Observe("d", SceneOf({blob}), Zones());
  const ObjectTrack& t = model.tracks()[0];
  EXPECT_EQ(t.hidden_by, 2);
  EXPECT_EQ(t.state, TrackState::kInZone);
  EXPECT_TRUE(TableModel::Unseen(t));
  EXPECT_TRUE(TableModel::InZoneNow(t));
  EXPECT_STREQ(TableModel::CountedAs(t), "placed");
  EXPECT_THAT(model.Summary(), ::testing::HasSubstr("2 in zone (1 merged in the view: cuboid)"));
}

// Perception splits a placed block in two where another object lies across it; the piece
// (given another class) is part of the block's track, in this frame and the next: no new
// object, and the piece is not to be picked while the block is done.
TEST(TableModelTest, AFragmentOfASplitObjectIsNoNewObject) {
  TableModel model;
  ObjectInstance block = Object(1, ObjectClass::kCuboid, 0.30, -0.20);  // in its zone
  block.mask = cv::Mat::zeros(40, 40, CV_8UC1);
  block.mask(cv::Rect(4, 4, 30, 8)).setTo(255);
  model.Observe("a", SceneOf({block}), Zones());
  ObjectInstance handle = block;
  handle.mask = cv::Mat(40, 40, CV_8UC1, cv::Scalar(0));  // new pixels, not the block's
  handle.mask(cv::Rect(4, 4, 16, 8)).setTo(255);
  ObjectInstance head = Object(2, ObjectClass::kLego, 0.32, -0.40);
  head.mask = cv::Mat::zeros(40, 40, CV_8UC1);
  head.mask(cv::Rect(24, 4, 10, 8)).setTo(255);
  for (const char* image : {"b", "c"}) model.Observe(image, SceneOf({handle, head}), Zones());
  ASSERT_EQ(model.tracks().size(), 1u);
  EXPECT_EQ(model.TrackIdOf("c", 2), 1);
  EXPECT_THAT(model.ExcludedIds("c"), ElementsAre(1, 2));
  EXPECT_EQ(model.tracks()[0].label, ObjectClass::kCuboid);
  EXPECT_EQ(model.Confirmed().size(), 1u);
}

// A straight-down camera 1 m above the table at (0.30, 0): depth along the optical axis is
// 1 m less the surface's height.
CameraModel DownCamera() {
  CameraModel c;
  c.intrinsics = IntrinsicsFromFov(40, 40, 0.5);
  c.X_BC = LookAt({0.30, 0.0, 1.0}, {0.30, 0.0, 0.0}, {0.0, -1.0, 0.0});
  return c;
}

cv::Point PixelOf(const CameraModel& c, double x_m, double y_m, double z_m) {
  const std::optional<Eigen::Vector2d> uv =
      ProjectToPixel(c.intrinsics, c.X_BC.inverse() * Eigen::Vector3d(x_m, y_m, z_m));
  return {static_cast<int>(std::lround(uv->x())), static_cast<int>(std::lround(uv->y()))};
}

// Depth of the bare table, with a box of `height_m` over `box`.
cv::Mat DepthWith(const cv::Rect& box, double height_m) {
  cv::Mat d(40, 40, CV_32FC1, cv::Scalar(1.0));
  if (box.area() > 0) d(box).setTo(1.0 - height_m);
  return d;
}

TEST(TableModelTest, TheDepthKeepsAnObjectPerceptionLeftOutButNotOneThatIsGone) {
  const CameraModel camera = DownCamera();
  ObjectInstance duck = Object(1, ObjectClass::kDuck, 0.30, 0.02);
  duck.p_BCentroid.z() = 0.04;
  const cv::Point px = PixelOf(camera, 0.30, 0.02, 0.04);
  const cv::Rect box(px.x - 2, px.y - 2, 5, 5);
  duck.mask = cv::Mat::zeros(40, 40, CV_8UC1);
  duck.mask(box).setTo(255);
  TableModel model;
  for (const char* image : {"a", "a2"}) {
    model.Observe(image, SceneOf({duck}), Zones(), 0, 0, &camera, DepthWith(box, 0.04));
  }
  // Perception reports nothing (e.g. the duck's component touched the arm), the depth still
  // shows its top there, three frames in a row: still there.
  for (const char* image : {"b", "c", "d"}) {
    model.Observe(image, SceneOf({}), Zones(), 0, 0, &camera, DepthWith(box, 0.04));
  }
  EXPECT_TRUE(model.tracks()[0].still_there);
  EXPECT_EQ(model.tracks()[0].misses, 0);
  EXPECT_STREQ(TableModel::CountedAs(model.tracks()[0]), "not_placed");
  // The arm over it (something far taller): hidden, still there.
  model.Observe("e", SceneOf({}), Zones(), 0, 0, &camera, DepthWith(box, 0.25));
  EXPECT_TRUE(model.tracks()[0].still_there);
  // Bare table where it was: gone.
  for (const char* image : {"f", "g"}) {
    model.Observe(image, SceneOf({}), Zones(), 0, 0, &camera, DepthWith(cv::Rect(), 0.0));
  }
  EXPECT_EQ(model.tracks()[0].state, TrackState::kLost);
  EXPECT_STREQ(TableModel::CountedAs(model.tracks()[0]), "removed");
  EXPECT_EQ(model.Confirmed().size(), 1u);  // still one of the table's objects
}

// The loop carried a flat tool into its zone and released it; perception merges it with the
// tool it lies across. The depth rose over its footprint: it is in its zone, merged. Without
// that rise (it fell on the way), or where the rise is outside the zone, it is not taken into
// the zone (no false success).
TEST(TableModelTest, ACarriedObjectUnseenInItsZoneIsTakenIntoItOnlyWhereTheDepthRose) {
  const CameraModel camera = DownCamera();
  const cv::Point pz = PixelOf(camera, 0.30, -0.20, 0.0);  // the blocks zone's centre
  const cv::Rect placed_box(pz.x - 4, pz.y - 2, 8, 4), carried_box(pz.x - 2, pz.y - 3, 4, 6);
  // Where it lands: on the cuboid (in the zone), nowhere (it fell on the way), or beside the
  // cuboid just outside the zone's edge (the blob straddles the edge; its centroid is inside).
  enum Landing { kInZone, kFell, kOutside };
  const cv::Rect outside_box(pz.x - 12, pz.y - 2, 6, 4);  // 15 cm from the zone's centre
  for (Landing landing : {kInZone, kFell, kOutside}) {
    const bool rose = landing == kInZone;
    TableModel model;
    ObjectInstance base = Object(1, ObjectClass::kCuboid, 0.30, -0.20);
    base.mask = cv::Mat::zeros(40, 40, CV_8UC1);
    base.mask(placed_box).setTo(255);
    ObjectInstance carried = Object(2, ObjectClass::kCylinder, 0.40, 0.10);
    carried.mask = cv::Mat::zeros(40, 40, CV_8UC1);
    carried.mask(cv::Rect(30, 30, 4, 6)).setTo(255);
    cv::Mat before = DepthWith(placed_box, 0.01);
    before(cv::Rect(30, 30, 4, 6)).setTo(1.0 - 0.01);
    model.Observe("p", SceneOf({base, carried}), Zones(), 0, 0, &camera, before);
    model.Track(2)->state = TrackState::kBeingHandled;
    // Q: one blob, the carried block's area mostly over the cuboid's (no new area to speak of).
    ObjectInstance blob = base;
    blob.mask = base.mask.clone();
    blob.mask(landing == kOutside ? outside_box : carried_box).setTo(255);
    cv::Mat after = DepthWith(placed_box, 0.01);
    if (rose) after(carried_box).setTo(1.0 - 0.02);
    if (landing == kOutside) after(outside_box).setTo(1.0 - 0.02);
    model.Observe("q", SceneOf({blob}), Zones(), 0, 0, &camera, after);
    const int by = model.TakeIntoZone(2, "blocks");
    if (rose) {
      EXPECT_EQ(by, 1);
      EXPECT_EQ(model.tracks()[1].state, TrackState::kInZone);
      EXPECT_EQ(model.tracks()[1].hidden_by, 1);
      EXPECT_STREQ(TableModel::CountedAs(model.tracks()[1]), "placed");
      // The next frame, unchanged: still merged there.
      model.Observe("r", SceneOf({blob}), Zones(), 0, 0, &camera, after);
      EXPECT_STREQ(TableModel::CountedAs(model.tracks()[1]), "placed");
    } else {
      EXPECT_EQ(by, 0) << landing;
      EXPECT_EQ(model.tracks()[1].state, TrackState::kBeingHandled) << landing;
    }
  }
}

// Given up, then pushed into its zone by the arm: the final observation sees it there, and
// that is what the task counts.
TEST(TableModelTest, AGivenUpObjectSeenInItsZoneCountsAsPlaced) {
  TableModel model;
  model.Observe("a", SceneOf({Object(1, ObjectClass::kDuck, 0.25, 0.0)}), Zones());
  model.Track(1)->state = TrackState::kGivenUp;
  model.Observe("b", SceneOf({Object(3, ObjectClass::kDuck, 0.30, 0.21)}), Zones());
  EXPECT_EQ(model.tracks()[0].state, TrackState::kGivenUp);
  EXPECT_STREQ(TableModel::CountedAs(model.tracks()[0]), "placed");
  EXPECT_THAT(model.Summary(), ::testing::HasSubstr("1 tracked: 1 in zone"));
}

TEST(TableModelTest, AnObjectLostAtTheEdgeOfTheViewIsOffTheTable) {
  TableModel model;
  ObjectInstance ball = Object(1, ObjectClass::kBall, 0.25, 0.0);
  ball.mask = cv::Mat::zeros(40, 40, CV_8UC1);
  ball.mask(cv::Rect(34, 10, 6, 6)).setTo(255);  // touches the right border
  model.Observe("a", SceneOf({ball}), Zones());
  model.Observe("b", SceneOf({ball}), Zones());
  for (const char* image : {"c", "d"}) model.Observe(image, SceneOf({}), Zones());
  EXPECT_EQ(model.tracks()[0].state, TrackState::kOffTable);
  EXPECT_STREQ(TableModel::CountedAs(model.tracks()[0]), "removed");
  EXPECT_EQ(model.Confirmed().size(), 1u);
}

// Knocked away and lost, then seen again elsewhere on the table, given another class: the
// same object (objects do not appear), not a new one. A new blob inside a zone does not take a
// lost object's place (it could count a gone object as placed).
TEST(TableModelTest, ALostObjectSeenAgainOutsideTheZonesIsTheSameTrack) {
  TableModel model;
  for (const char* image : {"a", "a2"}) {
    model.Observe(image,
                  SceneOf({Object(1, ObjectClass::kTeddy, 0.25, 0.0),
                           Object(2, ObjectClass::kCuboid, 0.40, 0.05)}),
                  Zones());
  }
  for (const char* image : {"b", "c"}) {
    model.Observe(image, SceneOf({Object(2, ObjectClass::kCuboid, 0.40, 0.05)}), Zones());
  }
  ASSERT_EQ(model.tracks()[0].state, TrackState::kLost);
  model.Observe("d",
                SceneOf({Object(2, ObjectClass::kCuboid, 0.40, 0.05),
                         Object(3, ObjectClass::kLego, 0.20, -0.08)}),
                Zones());
  ASSERT_EQ(model.tracks().size(), 2u);
  EXPECT_EQ(model.TrackIdOf("d", 3), 1);
  EXPECT_EQ(model.tracks()[0].state, TrackState::kOnTable);
  EXPECT_EQ(model.tracks()[0].label, ObjectClass::kTeddy);
  EXPECT_STREQ(TableModel::CountedAs(model.tracks()[0]), "not_placed");

  // Lost again; a blob of another class in the toys zone now is not the teddy.
  for (const char* image : {"e", "f"}) {
    model.Observe(image, SceneOf({Object(2, ObjectClass::kCuboid, 0.40, 0.05)}), Zones());
  }
  model.Observe("g",
                SceneOf({Object(2, ObjectClass::kCuboid, 0.40, 0.05),
                         Object(4, ObjectClass::kDuck, 0.30, 0.20)}),
                Zones());
  EXPECT_EQ(model.tracks().size(), 3u);
  EXPECT_EQ(model.tracks()[0].state, TrackState::kLost);
  EXPECT_STREQ(TableModel::CountedAs(model.tracks()[0]), "removed");
}

// Knocked 10 cm away between two frames and given another class: the same frame that misses
// it shows the "new" object; it is that track, and no new object is counted.
TEST(TableModelTest, AnObjectKnockedAwayAndRenamedInOneFrameIsNoNewObject) {
  TableModel model;
  for (const char* image : {"a", "a2"}) {
    model.Observe(image,
                  SceneOf({Object(1, ObjectClass::kTeddy, 0.25, 0.0),
                           Object(2, ObjectClass::kCuboid, 0.40, 0.05)}),
                  Zones());
  }
  model.Observe("b",
                SceneOf({Object(1, ObjectClass::kCuboid, 0.40, 0.05),
                         Object(2, ObjectClass::kLego, 0.20, -0.08)}),
                Zones());
  EXPECT_EQ(model.TrackIdOf("b", 2), 1);
  EXPECT_EQ(model.tracks()[0].misses, 0);
  EXPECT_EQ(model.Confirmed().size(), 2u);
  EXPECT_THAT(model.Summary(), ::testing::HasSubstr("2 tracked"));
  // It stays that track in the next frames.
  model.Observe("c",
                SceneOf({Object(1, ObjectClass::kCuboid, 0.40, 0.05),
                         Object(2, ObjectClass::kLego, 0.20, -0.08)}),
                Zones());
  EXPECT_EQ(model.TrackIdOf("c", 2), 1);
  EXPECT_EQ(model.Confirmed().size(), 2u);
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
