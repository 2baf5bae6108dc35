// Issue 11's tight-clutter bar on the in-process stack (real stage services, the committed
// classifier), scored by the simulator's ground truth: each of the 15 classes three times as
// the target of "put the <class> in its zone", with three neighbours of other classes 3, 5.5
// and 8 mm away (SortEvaluation::ClutterScene). A target its neighbours block is reached by
// moving the blocking neighbour to its own zone first (LoopOptions::max_room_moves).
//
// Measured (session 8): 44/45 correct by ground truth (25/45 in session 7, when "no feasible
// grasp" ended the task), room made in 17 tasks, no false success, one neighbour knocked off
// the table (a ball pushed by the closing pads), 5 neighbours moved > 1 cm. The miss: a lego
// whose palm brushes a tall cylinder on every remaining grasp (motion_stopped three times).

#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "gtest/gtest.h"
#include "tests/coordinator/sort_evaluation.h"

namespace clasp::testing {
namespace {

TEST(ClutterEvalTest, TargetsAmongTouchingNeighboursArePlacedAndNoFailureIsCalledSuccess) {
  absl::StatusOr<std::unique_ptr<SortEvaluation>> eval = SortEvaluation::Start();
  ASSERT_TRUE(eval.ok()) << eval.status();
  coordinator::LoopOptions options;
  int tasks = 0, correct = 0, false_success = 0, room_made = 0, knocked_off = 0;
  std::string log;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    for (int variant = 0; variant < 3; ++variant) {
      const auto target = static_cast<ObjectClass>(c);
      const double gap_m = 0.003 + 0.0025 * variant;
      const std::string name = ObjectClassName(target);
      SortTaskFigures f =
          (*eval)->Run(SortEvaluation::ClutterScene(target, variant, gap_m),
                       absl::StrCat("put the ", name, " in its zone"), options, name);
      f.scene = absl::StrFormat("%s gap %.1f mm", name, 1000 * gap_m);
      ASSERT_EQ(f.objects, 1) << FiguresLine(f);  // the scene is valid: one target in it
      ++tasks;
      const bool placed = f.in_zone == 1;
      correct += placed;
      false_success += f.reported_success && !placed;
      room_made += absl::StrContains(f.summary, "made room");
      knocked_off += f.others_off_table;
      absl::StrAppend(&log, FiguresLine(f), "\n");
    }
  }
  EXPECT_EQ(tasks, 45);
  EXPECT_GE(correct, 43) << log;  // measured 44 / 45; issue 11: at least 90 % (41 of 45)
  EXPECT_EQ(false_success, 0) << log;
  EXPECT_GE(room_made, 15) << log;   // measured 17 of the 45 tasks
  EXPECT_LE(knocked_off, 1) << log;  // measured 1 (a ball pushed off at CLOSE)
  RecordProperty("correct", correct);
  RecordProperty("room_made", room_made);
  RecordProperty("knocked_off", knocked_off);
  std::printf("%s\ncorrect %d / %d, room made in %d, neighbours knocked off %d\n", log.c_str(),
              correct, tasks, room_made, knocked_off);
}

}  // namespace
}  // namespace clasp::testing
