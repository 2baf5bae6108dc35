// Issue 11: sort-the-table on seeded random scenes, in-process on the real stage services,
// scored by the simulator's ground truth: objects in their zones, tasks with every object
// placed, tasks whose reported counts equal ground truth, objects the arm disturbed, time per
// object; printed next to the paper's categorization figure (83.33 % overall).
//
//   coordinator_sort_table_bench [--tasks=10] [--objects=10] [--seed=1] [--policy=async]
//       [--max_attempts=3] [--camera_px=512] [--table_model=false] [--verbose]

#include <cstdio>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/common/grpc/server.h"
#include "tests/coordinator/sort_evaluation.h"

ABSL_FLAG(int, tasks, 10, "Sort tasks (one seeded scene each)");
ABSL_FLAG(int, objects, 10, "Objects per scene (1..10)");
ABSL_FLAG(int64_t, seed, 1, "First scene seed (then seed+1, ...)");
ABSL_FLAG(std::string, policy, "async", "async or streaming");
ABSL_FLAG(int, max_attempts, 3, "Attempts per object");
ABSL_FLAG(int, camera_px, 512, "Observation size (square)");
ABSL_FLAG(bool, table_model, true, "LoopOptions::use_table_model (false: the older bookkeeping)");
ABSL_FLAG(bool, verbose, false, "Print every task's attempt records and ground truth");
ABSL_FLAG(bool, events, false, "Print every task's events");
ABSL_FLAG(bool, clutter, false,
          "Instead: tight clutter, each class 3 times with 3 neighbours 3..8 mm away");
ABSL_FLAG(std::string, dump_dir, "", "Write each task's final camera view there (seed-N.png)");

namespace {

// Tight clutter: each class 3 times as a single task's target, 3 neighbours 3..8 mm away.
int RunClutter(clasp::testing::SortEvaluation& eval,
               const clasp::coordinator::LoopOptions& options) {
  int correct = 0, false_success = 0, knocked_off = 0, disturbed = 0, n = 0;
  for (int c = 1; c <= clasp::kNumObjectClasses; ++c) {
    for (int variant = 0; variant < 3; ++variant) {
      const auto target = static_cast<clasp::ObjectClass>(c);
      const double gap_m = 0.003 + 0.0025 * variant;
      const std::string name = clasp::ObjectClassName(target);
      clasp::testing::SortTaskFigures f =
          eval.Run(clasp::testing::SortEvaluation::ClutterScene(target, variant, gap_m),
                   absl::StrCat("put the ", name, " in its zone"), options, name);
      f.scene = absl::StrFormat("%s gap %.1f mm", name, 1000 * gap_m);
      std::printf("%s%s\n", clasp::testing::FiguresLine(f).c_str(),
                  f.others_off_table > 0 ? " NEIGHBOUR OFF TABLE" : "");
      if (absl::GetFlag(FLAGS_events)) std::printf("%s", f.events.c_str());
      std::fflush(stdout);
      ++n;
      const bool ok = f.objects == 1 && f.in_zone == 1;
      correct += ok;
      false_success += f.reported_success && !ok;
      knocked_off += f.others_off_table;
      disturbed += f.disturbed;
    }
  }
  std::printf(
      "\ntight clutter, %d tasks: correct by ground truth %d / %d = %.1f %%, false successes "
      "%d, neighbours knocked off the table %d, disturbed by > 1 cm %d\n",
      n, correct, n, 100.0 * correct / n, false_success, knocked_off, disturbed);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  clasp::InitBinary(argc, argv, "coordinator_sort_table_bench",
                    "coordinator_sort_table_bench: sort-the-table by ground truth");
  auto eval = clasp::testing::SortEvaluation::Start(absl::GetFlag(FLAGS_camera_px));
  if (!eval.ok()) {
    std::fprintf(stderr, "error: %s\n", eval.status().ToString().c_str());
    return 1;
  }
  clasp::coordinator::LoopOptions options;
  options.policy = absl::GetFlag(FLAGS_policy) == "streaming"
                       ? clasp::coordinator::Policy::kStreaming
                       : clasp::coordinator::Policy::kAsync;
  options.max_attempts = absl::GetFlag(FLAGS_max_attempts);
  options.use_table_model = absl::GetFlag(FLAGS_table_model);
  if (absl::GetFlag(FLAGS_clutter)) return RunClutter(**eval, options);
  const int tasks = absl::GetFlag(FLAGS_tasks);
  int objects = 0, in_zone = 0, full = 0, counts_ok = 0, disturbed = 0, false_success = 0;
  double seconds = 0.0, sim_seconds = 0.0;
  for (int i = 0; i < tasks; ++i) {
    const int64_t seed = absl::GetFlag(FLAGS_seed) + i;
    const clasp::testing::SortTaskFigures f = (*eval)->Run(
        clasp::testing::SortEvaluation::RandomScene(seed, absl::GetFlag(FLAGS_objects)),
        "put every object in its zone", options);
    std::printf("%s\n", clasp::testing::FiguresLine(f).c_str());
    if (absl::GetFlag(FLAGS_verbose)) std::printf("%s", f.trace.c_str());
    if (absl::GetFlag(FLAGS_events)) std::printf("%s", f.events.c_str());
    if (!absl::GetFlag(FLAGS_dump_dir).empty()) {
      (void)(*eval)->SaveView(absl::StrCat(absl::GetFlag(FLAGS_dump_dir), "/seed-", seed, ".png"));
    }
    std::fflush(stdout);
    objects += f.objects;
    in_zone += f.in_zone;
    full += f.objects > 0 && f.in_zone == f.objects;
    counts_ok += f.counts_match();
    disturbed += f.disturbed;
    false_success += f.reported_success && f.in_zone != f.objects;
    seconds += f.elapsed_s;
    sim_seconds += f.sim_time_s;
  }
  std::printf(
      "\n%d-object sorts, %d seeds from %lld, policy %s, table model %s:\n"
      "  objects in their zones by ground truth  %d / %d = %.2f %%   (paper, categorization "
      "overall: 83.33 %%)\n"
      "  tasks with every object placed          %d / %d\n"
      "  tasks whose counts equal ground truth   %d / %d\n"
      "  false successes                         %d\n"
      "  objects disturbed by > 1 cm             %d\n"
      "  time per object                         %.1f s wall (in-process), %.1f s of simulated "
      "arm time\n",
      absl::GetFlag(FLAGS_objects), tasks, static_cast<long long>(absl::GetFlag(FLAGS_seed)),
      absl::GetFlag(FLAGS_policy).c_str(), absl::GetFlag(FLAGS_table_model) ? "on" : "off", in_zone,
      objects, 100.0 * in_zone / std::max(1, objects), full, tasks, counts_ok, tasks, false_success,
      disturbed, seconds / std::max(1, objects), sim_seconds / std::max(1, objects));
  return 0;
}
