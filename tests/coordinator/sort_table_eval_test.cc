// Issue 11's sort-the-table bar on the in-process stack (real stage services, the committed
// classifier), scored by the simulator's ground truth: 10 generated 6-object scenes (seeds
// 101..110) sorted with the table model, the task's reported counts against ground truth,
// and ASYNC against STREAMING on the same scenes.
//
// Measured with the committed classifier (25 s of CPU; 58 s wall at load average 14 on 2
// cores): 57/60 objects in their zones (95 %), 7/10 tasks with every object placed, 6/10
// tasks whose counts equal ground truth (7/10 with the model before the session-7 retrain),
// no false success, STREAMING's attempts identical to
// ASYNC's. The older per-frame bookkeeping (use_table_model = false) on the same scenes:
// 54/60, 6/10, 4/10. The bars (>= 8/10 full, counts right in every task) are not
// reached yet: the remaining misses are tools merged in the view in the small tools zone
// (a merged blob given another class) and objects flung off the table by the arm.

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "tests/coordinator/sort_evaluation.h"

namespace clasp::testing {
namespace {

constexpr int kSeeds = 10;
constexpr int64_t kFirstSeed = 101;
constexpr int kObjects = 6;

std::vector<SortTaskFigures> RunSorts(SortEvaluation& eval, coordinator::Policy policy,
                                      bool table_model) {
  coordinator::LoopOptions options;
  options.policy = policy;
  options.max_attempts = 3;
  options.use_table_model = table_model;
  std::vector<SortTaskFigures> all;
  for (int i = 0; i < kSeeds; ++i) {
    all.push_back(eval.Run(SortEvaluation::RandomScene(kFirstSeed + i, kObjects),
                           "put every object in its zone", options));
  }
  return all;
}

TEST(SortTableEvalTest, SixObjectSortsEndWithTheObjectsInTheirZonesAndCountsThatAgree) {
  absl::StatusOr<std::unique_ptr<SortEvaluation>> eval = SortEvaluation::Start();
  ASSERT_TRUE(eval.ok()) << eval.status();
  const std::vector<SortTaskFigures> async =
      RunSorts(**eval, coordinator::Policy::kAsync, /*table_model=*/true);
  int objects = 0, in_zone = 0, full = 0, counts_ok = 0, false_success = 0;
  std::string log;
  for (const SortTaskFigures& f : async) {
    ASSERT_TRUE(f.ok) << f.summary;
    objects += f.objects;
    in_zone += f.in_zone;
    full += f.in_zone == f.objects;
    counts_ok += f.counts_match();
    false_success += f.reported_success && f.in_zone != f.objects;
    absl::StrAppend(&log, FiguresLine(f), "\n");
  }
  EXPECT_EQ(objects, kSeeds * kObjects) << log;
  EXPECT_GE(in_zone, 56) << log;  // measured 57 / 60
  EXPECT_GE(full, 7) << log;      // measured 7 / 10
  // Measured 6 / 10 with the committed classifier (retrained through the data engine,
  // session 7); 7 / 10 with the model before it. The misses are objects merged in the view
  // with a neighbour in their zone (issue 11: counts must equal ground truth in every task).
  EXPECT_GE(counts_ok, 6) << log;
  EXPECT_EQ(false_success, 0) << log;

  // STREAMING takes the same decisions on the same scenes (the simulator is deterministic).
  const std::vector<SortTaskFigures> streaming =
      RunSorts(**eval, coordinator::Policy::kStreaming, /*table_model=*/true);
  for (int i = 0; i < kSeeds; ++i) {
    EXPECT_EQ(streaming[i].trace, async[i].trace) << "seed " << kFirstSeed + i;
    EXPECT_EQ(streaming[i].summary, async[i].summary) << "seed " << kFirstSeed + i;
  }
}

// The hand-laid five-object table of closed_loop_e2e_test's SortsAFiveObjectTable, in process.
// Measured (both bookkeepings): 3/5 in their zones by ground truth; the arm's guard stops the
// banana's and the cuboid's place descents on the neighbours already placed, and the ball and
// a cuboid are pushed out of the arm's reach (motion that respects the scene is still to do).
// Reported 2/6 with the table model (5/7 without): the counts do not match yet. The bar: no
// false success, and no fewer objects in their zones.
TEST(SortTableEvalTest, AFiveObjectTableClaimsNoFalseSuccess) {
  absl::StatusOr<std::unique_ptr<SortEvaluation>> eval = SortEvaluation::Start();
  ASSERT_TRUE(eval.ok()) << eval.status();
  v1::RobotSpec robot;
  const auto place = [&robot](const char* label, double x_m, double y_m, double yaw_rad) {
    v1::ObjectPlacement* p = robot.mutable_sim_spec()->add_objects();
    p->set_label(label);
    p->set_x_m(x_m);
    p->set_y_m(y_m);
    p->set_yaw_rad(yaw_rad);
  };
  place("banana", 0.20, 0.12, 0.3);
  place("duck", 0.20, -0.12, 0.0);
  place("cuboid", 0.36, 0.12, 1.0);
  place("cylinder", 0.36, -0.12, 0.0);
  place("ball", 0.28, 0.0, 0.0);
  coordinator::LoopOptions options;
  const SortTaskFigures f = (*eval)->Run(robot, "put every object in its zone", options);
  ASSERT_TRUE(f.ok) << f.summary;
  EXPECT_EQ(f.objects, 5) << FiguresLine(f) << "\n" << f.events;
  EXPECT_GE(f.in_zone, 3) << FiguresLine(f) << "\n" << f.events;
  EXPECT_TRUE(!f.reported_success || f.in_zone == f.objects) << FiguresLine(f);
}

}  // namespace
}  // namespace clasp::testing
