// Pick-and-place with ground-truth grasps through the controller service on simulated arms:
// for each of the 15 classes and N seeded random placements, the catalogue's grasp is turned
// into an image decision (as the reasoner would send it), executed by ControllerService over
// SimArm, and scored by the simulator (placed in the correct zone). Prints per-class figures.
// The trials are those of the ctest clasp_controller_sim_pick_place_test
// (tests/controller/sim_pick_place_trial.h).
//
//   sim_pick_place_eval [placements per class, default 10] [--no_footprint] [--threads=N]
//
// --no_footprint leaves ExecuteGraspRequest.target_footprint unset: the grasp point, not the
// object's centre, goes to the zone centre (the behaviour before the field existed).

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "absl/time/clock.h"
#include "tests/controller/sim_pick_place_trial.h"

int main(int argc, char** argv) {
  using namespace clasp::controller::testing;  // NOLINT
  int placements = 10;
  int threads = 1;
  PickPlaceOptions options;
  options.verbose = std::getenv("CLASP_EVAL_VERBOSE") != nullptr;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--no_footprint") {
      options.send_footprint = false;
    } else if (arg.rfind("--threads=", 0) == 0) {
      threads = std::atoi(arg.c_str() + std::strlen("--threads="));
    } else {
      placements = std::atoi(arg.c_str());
    }
  }
  absl::StatusOr<std::unique_ptr<SimPickPlaceRig>> rig = SimPickPlaceRig::Start();
  if (!rig.ok()) {
    std::fprintf(stderr, "%s\n", std::string(rig.status().message()).c_str());
    return 1;
  }
  const absl::Time start = absl::Now();
  absl::StatusOr<std::vector<ClassResult>> results =
      (*rig)->RunAllClasses(placements, options, threads);
  if (!results.ok()) {
    std::fprintf(stderr, "%s\n", std::string(results.status().message()).c_str());
    return 1;
  }
  std::printf("target_footprint %s, %d placements per class\n",
              options.send_footprint ? "sent" : "not sent", placements);
  std::printf("%s", FormatClassResults(*results).c_str());
  std::printf("wall time %.1f s\n", absl::ToDoubleSeconds(absl::Now() - start));
  return 0;
}
