// Honest grasps: scripted top-down picks of every class hold by contact friction alone.
#include <cstdio>
#include <cstdlib>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "tests/simulator/grasp_script.h"
#include "tests/status_matchers.h"

namespace clasp::sim {
namespace {

using ::clasp::sim::testing::PickOutcome;
using ::clasp::sim::testing::ScriptedPick;
using ::clasp::testing::IsOk;

constexpr double kPi = 3.14159265358979323846;

TEST(GraspTest, EveryClassLiftsHoldsAndTransports) {
  std::mt19937_64 rng(2026);
  std::uniform_real_distribution<double> ux(0.22, 0.36), uy(-0.12, 0.12), uyaw(-kPi, kPi);
  int total_failures = 0;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    if (std::getenv("CLASS") && std::atoi(std::getenv("CLASS")) != c) continue;
    const auto cls = static_cast<ObjectClass>(c);
    const ObjectModel& model = CatalogModel(cls);
    int lifted = 0, held = 0, transported = 0;
    for (int trial = 0; trial < 10; ++trial) {
      World world;
      ResetRequest req;
      req.objects = {{ObjectClassName(cls), ux(rng), uy(rng), uyaw(rng)}};
      ASSERT_THAT(world.Reset(req), IsOk());
      absl::StatusOr<PickOutcome> out =
          ScriptedPick(world, 1, model.grasp.p_OF, model.grasp.jaw_yaw_O_rad);
      ASSERT_THAT(out, IsOk());
      if (!out->failure.empty())
        std::printf("  %s trial %d: %s\n", ObjectClassName(cls), trial, out->failure.c_str());
      lifted += out->lifted;
      held += out->held_after_hold;
      transported += out->held_after_transport;
    }
    std::printf("%-14s lifted %2d/10  held 2 s %2d/10  transported %2d/10\n", ObjectClassName(cls),
                lifted, held, transported);
    EXPECT_GE(transported, 9) << ObjectClassName(cls);
    total_failures += 10 - transported;
  }
  std::printf("total failed picks: %d / 150\n", total_failures);
}

}  // namespace
}  // namespace clasp::sim
