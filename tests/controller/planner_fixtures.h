#pragma once
// Planner inputs shared by the controller's unit tests: zones, a planner config and a
// grasp-and-place command inside the default safety envelope.

#include <vector>

#include "absl/time/time.h"
#include "services/common/scene.h"
#include "services/controller/motion_plan.h"

namespace clasp::controller::testing {

inline std::vector<Zone> TestZones() {
  Zone toys{Category::kToys, "toys", {0.10, 0.32}, {0.12, 0.12}, 0.0};
  Zone blocks{Category::kBlocks, "blocks", {0.10, -0.32}, {0.12, 0.12}, 0.0};
  Zone tools{Category::kTools, "tools", {0.28, 0.26}, {0.10, 0.16}, 0.5};
  return {toys, blocks, tools};
}

inline PlannerConfig TestConfig(absl::Duration period = absl::Milliseconds(200)) {
  PlannerConfig config;
  config.control_period = period;
  config.zones = TestZones();
  return config;
}

inline GraspPlaceCommand TestCommand() {
  GraspPlaceCommand cmd;
  cmd.p_BG = {0.32, -0.05, 0.03};
  cmd.yaw_rad = 0.6;
  cmd.width_m = 0.04;
  cmd.zone = "toys";
  return cmd;
}

}  // namespace clasp::controller::testing
