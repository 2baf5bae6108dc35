// Scripted top-down picks (tests/simulator/grasp_script.h, the catalogue's grasp hints) under
// the realistic profile's world conditions: per-object friction mu 0.5 (1 +- 0.2) and mass
// (1 +- 0.2). Grasps hold by friction alone, so a lighter grip on a heavier, slipperier object
// may fail; the figures printed say how often, beside the ideal world's on the same poses.
#include <cstdio>
#include <random>

#include "gtest/gtest.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "tests/simulator/grasp_script.h"

namespace clasp::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kTrials = 4;

// Transported picks out of kNumObjectClasses * kTrials.
int TransportedPicks(SensingProfile profile) {
  std::mt19937_64 rng(2027);
  std::uniform_real_distribution<double> ux(0.22, 0.36), uy(-0.12, 0.12), uyaw(-kPi, kPi);
  int transported = 0;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    const auto cls = static_cast<ObjectClass>(c);
    const ObjectModel& model = CatalogModel(cls);
    int ok = 0;
    for (int trial = 0; trial < kTrials; ++trial) {
      World world;
      ResetRequest req;
      req.objects = {{ObjectClassName(cls), ux(rng), uy(rng), uyaw(rng)}};
      req.sensing = profile;
      req.sensing_seed = 100 * c + trial + 1;
      EXPECT_TRUE(world.Reset(req).ok());
      const absl::StatusOr<testing::PickOutcome> out =
          testing::ScriptedPick(world, 1, model.grasp.p_OF, model.grasp.jaw_yaw_O_rad);
      EXPECT_TRUE(out.ok()) << out.status();
      if (!out.ok()) continue;
      ok += out->held_after_transport;
      if (!out->failure.empty()) {
        const ObjectVariation& v = world.sensing().objects[0];
        std::printf("  [%s] %s trial %d (mu %.2f, mass x%.2f): %s\n",
                    std::string(SensingProfileName(profile)).c_str(), ObjectClassName(cls), trial,
                    v.friction, v.mass_scale, out->failure.c_str());
      }
    }
    transported += ok;
  }
  std::printf("[%s] transported %d / %d scripted picks\n",
              std::string(SensingProfileName(profile)).c_str(), transported,
              kNumObjectClasses * kTrials);
  return transported;
}

TEST(SensingGraspTest, ScriptedPicksUnderVariedFrictionAndMass) {
  const int ideal = TransportedPicks(SensingProfile::kIdeal);
  const int realistic = TransportedPicks(SensingProfile::kRealistic);
  // Measured 2026-12-24: ideal 60 / 60, realistic 59 / 60 (a scissors pick at mu 0.41 missed).
  EXPECT_GE(ideal, 59);
  EXPECT_GE(realistic, 58);
}

}  // namespace
}  // namespace clasp::sim
