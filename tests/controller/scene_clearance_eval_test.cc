// Issue 11, "motion that respects the scene", on the in-process stack (real stage services, the
// committed classifier), checked by the simulator's ground truth: the objects the arm does not
// carry do not move more than 1 cm during an ExecuteGrasp (SortEvaluation reads ground truth
// before and after each one; the object moved farthest is the carried one).
//
// Measured (scene clearance on; in brackets with PlannerConfig::use_scene_clearance = false,
// the fixed lift, hover and retreat heights, on the same tree), load average 5-8 on 2 cores:
//  - 6-object sorts, seeds 101, 102, 104, 105, 106 (those with disturbances before): 0 to 1
//    object moved by more than 1 cm, by at most 1.9 cm, over runs [15, up to 44 cm]; over the
//    10 sorts 101..110: 0 to 1 [16 to 21];
//  - tight clutter, the hammer with its three neighbours 3, 5.5 and 8 mm away (its long handle
//    swung through a neighbour in TRANSPORT): 0 [3, up to 27 cm].

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "gtest/gtest.h"
#include "tests/coordinator/sort_evaluation.h"

namespace clasp::testing {
namespace {

TEST(SceneClearanceEvalTest, SortsAndClutterLeaveTheObjectsNotCarriedWhereTheyWere) {
  absl::StatusOr<std::unique_ptr<SortEvaluation>> eval = SortEvaluation::Start();
  ASSERT_TRUE(eval.ok()) << eval.status();
  coordinator::LoopOptions options;
  options.max_attempts = 3;
  int disturbed = 0;
  double max_m = 0.0;
  std::string log;
  for (int64_t seed : {101, 102, 104, 105, 106}) {
    const SortTaskFigures f =
        (*eval)->Run(SortEvaluation::RandomScene(seed, 6), "put every object in its zone", options);
    ASSERT_TRUE(f.ok) << f.summary;
    disturbed += f.disturbed;
    max_m = std::max(max_m, f.max_disturbance_m);
    absl::StrAppend(&log, FiguresLine(f), "\n");
  }
  EXPECT_LE(disturbed, 2) << log;  // measured 0-1 (15 without scene clearance)
  EXPECT_LT(max_m, 0.03) << log;   // measured <= 0.019 m (0.44 m)

  int clutter_disturbed = 0;
  for (int variant = 0; variant < 3; ++variant) {
    const double gap_m = 0.003 + 0.0025 * variant;
    SortTaskFigures f =
        (*eval)->Run(SortEvaluation::ClutterScene(ObjectClass::kHammer, variant, gap_m),
                     "put the hammer in its zone", options, "hammer");
    f.scene = absl::StrFormat("hammer gap %.1f mm", 1000 * gap_m);
    ASSERT_TRUE(f.ok) << f.summary;
    EXPECT_EQ(f.in_zone, 1) << FiguresLine(f);
    clutter_disturbed += f.disturbed;
    absl::StrAppend(&log, FiguresLine(f), "\n");
  }
  EXPECT_EQ(clutter_disturbed, 0) << log;  // measured 0 (3 without scene clearance)
}

}  // namespace
}  // namespace clasp::testing
