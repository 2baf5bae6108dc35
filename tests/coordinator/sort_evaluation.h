#pragma once
// Issue 11: sort-the-table (and single tasks) on seeded simulator scenes, run in-process
// through the coordinator's closed loop on the real stage services (tools/in_process_stack.h:
// simulator, SimArm controller, geometric perception with the committed classifier, analytic
// reasoner, judger), scored by the simulator's ground truth (GetGroundTruth / ScorePlacement)
// next to what the task reported. Shared by the eval tests and bench/coordinator.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "clasp/v1/coordinator.pb.h"
#include "services/common/scene.h"
#include "services/coordinator/closed_loop.h"
#include "tools/in_process_stack.h"

namespace clasp::testing {

// One task's figures: ground truth at the end against the task's own report.
struct SortTaskFigures {
  std::string scene;              // "seed 7" or the hand-laid scene's name
  int objects = 0;                // objects in the simulator's world
  int in_zone = 0;                // of them, in their category's zone by ScorePlacement
  int off_table = 0;              // of them, removed (off the table)
  int others_off_table = 0;       // single task: objects other than the target off the table
  int reported_total = 0;         // LoopResult::objects.size() (the Task's objects_total)
  int reported_placed = 0;        // ObjectResult kPlaced (the Task's objects_placed)
  bool reported_success = false;  // LoopResult::succeeded
  // Objects the arm did not carry that moved more than 1 cm during one ExecuteGrasp (ground
  // truth before and after each motion; the object moved farthest counts as carried).
  int disturbed = 0;
  double max_disturbance_m = 0.0;
  double elapsed_s = 0.0;   // wall time of the task (the in-process simulator runs faster)
  double sim_time_s = 0.0;  // simulated time of the task: the arm's motions at real speed
  std::string summary;  // LoopResult::summary, or the error
  std::string trace;    // compact attempt records and ground truth (for failure messages)
  std::string events;   // every event of the task, one line each
  bool ok = true;       // the loop returned OK
  bool counts_match() const {
    return ok && reported_total == objects && reported_placed == in_zone;
  }
};

class SortEvaluation {
 public:
  // The in-process stack with the committed classifier and one simulated robot.
  static absl::StatusOr<std::unique_ptr<SortEvaluation>> Start(int camera_px = 512);

  // Resets the world to `robot`'s scene and runs `instruction` on it; the figures by ground
  // truth. `target_label`: for a single task, the one object that counts (empty: every one).
  SortTaskFigures Run(const v1::RobotSpec& robot, const std::string& instruction,
                      const coordinator::LoopOptions& options,
                      const std::string& target_label = "");

  // Writes the robot's camera view now (RGB) to `png_path`.
  absl::Status SaveView(const std::string& png_path);

  // Tight clutter (issue 11): the target of class `target` at (0.28, 0) m with three
  // neighbours of other classes on its +x, +y and -y sides (the side ones flush with its +x
  // edge, turned to lie along y when longer in x), `gap_m` (3..8 mm) between the footprint boxes
  // (catalogue footprints).
  static v1::RobotSpec ClutterScene(ObjectClass target, int variant, double gap_m);

  // A seeded scene of `objects` distinct random classes.
  static v1::RobotSpec RandomScene(int64_t seed, int objects);

 private:
  SortEvaluation() = default;
  std::unique_ptr<InProcessStack> stack_;
  std::string session_id_;
  coordinator::RobotStages stages_;
};

// "6/6 in zone, reported 6/6 ok, 12.3 s: placed 6 of 6 object(s)".
std::string FiguresLine(const SortTaskFigures& f);

}  // namespace clasp::testing
