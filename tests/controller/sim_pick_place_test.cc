// Simulated arm end to end (issue 4): ExecuteGrasp with the catalogue's ground-truth grasp
// and the target's footprint, for each of the 15 classes at 10 seeded random placements,
// through ControllerService over SimArm on an in-process SimulatorService; the simulator
// scores the placement. Bar: >= 9 of 10 placed in the correct zone per class. Also: a bad
// target_footprint is refused naming the field, before the arm moves.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/controller/sim_pick_place_trial.h"

namespace clasp::controller::testing {
namespace {

using ::testing::HasSubstr;

constexpr int kPlacementsPerClass = 10;
constexpr int kMinPlacedPerClass = 9;

TEST(SimPickPlaceTest, EveryClassIsPlacedInItsZoneAtLeastNineTimesInTen) {
  absl::StatusOr<std::unique_ptr<SimPickPlaceRig>> rig = SimPickPlaceRig::Start();
  ASSERT_TRUE(rig.ok()) << rig.status();
  const absl::Time start = absl::Now();
  // Classes run two at a time (each trial has its own session and simulated arm).
  absl::StatusOr<std::vector<ClassResult>> results =
      (*rig)->RunAllClasses(kPlacementsPerClass, PickPlaceOptions{}, /*threads=*/2);
  ASSERT_TRUE(results.ok()) << results.status();
  std::printf("%s", FormatClassResults(*results).c_str());
  std::printf("wall time %.1f s\n", absl::ToDoubleSeconds(absl::Now() - start));
  ASSERT_EQ(results->size(), static_cast<size_t>(kNumObjectClasses));
  int placed = 0;
  for (const ClassResult& r : *results) {
    SCOPED_TRACE(ObjectClassName(r.object_class));
    ASSERT_EQ(r.trials.size(), static_cast<size_t>(kPlacementsPerClass));
    EXPECT_GE(r.placed, kMinPlacedPerClass);
    placed += r.placed;
    for (const TrialResult& t : r.trials) {
      SCOPED_TRACE(t.placement);
      // Every command was accepted; its release point lies in the zone and the controller
      // says where it expects the object's centre to land.
      EXPECT_TRUE(t.executed) << t.error;
      EXPECT_TRUE(t.place_point_in_zone);
      EXPECT_TRUE(t.has_predicted_center);
      // A placed object's centre is near the zone centre (the zones are 0.14 m across).
      if (t.placed) {
        EXPECT_LT(t.center_to_zone_center_m, 0.05);
      }
    }
  }
  // Overall just below the measured 150 / 150 (2026-12-18): one miss is tolerated, two fail.
  EXPECT_GE(placed, kNumObjectClasses * kPlacementsPerClass - 1);
}

// Copies of a valid request with one footprint field broken: INVALID_ARGUMENT naming it, and
// the simulated arm does not move (no simulator step, same joints).
TEST(SimPickPlaceTest, BadTargetFootprintIsRefusedNamingTheFieldAndNothingMoves) {
  absl::StatusOr<std::unique_ptr<SimPickPlaceRig>> rig = SimPickPlaceRig::Start();
  ASSERT_TRUE(rig.ok()) << rig.status();
  absl::StatusOr<SimPickPlaceRig::Prepared> p =
      (*rig)->Prepare(ObjectClass::kSpatula, 0, PickPlaceOptions{});
  ASSERT_TRUE(p.ok()) << p.status();

  auto joints = [&]() {
    grpc::ClientContext ctx;
    v1::GetJointStateRequest req;
    req.set_sim_session_id(p->session_id);
    v1::GetJointStateResponse resp;
    EXPECT_TRUE((*rig)->controller().GetJointState(&ctx, req, &resp).ok());
    return resp.joint_state();
  };
  auto step_index = [&]() {
    grpc::ClientContext ctx;
    v1::GetGroundTruthRequest req;
    req.set_session_id(p->session_id);
    v1::GetGroundTruthResponse resp;
    EXPECT_TRUE((*rig)->simulator().GetGroundTruth(&ctx, req, &resp).ok());
    return resp.step_index();
  };
  const v1::JointState before = joints();
  const int steps_before = step_index();

  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    const char* what;
    std::function<void(v1::TargetFootprint*)> breaks;
    const char* field;
  };
  const std::vector<Case> cases = {
      {"NaN centroid u", [&](v1::TargetFootprint* f) { f->mutable_centroid_px()->set_u_px(nan); },
       "target_footprint.centroid_px"},
      {"infinite centroid v",
       [](v1::TargetFootprint* f) {
         f->mutable_centroid_px()->set_v_px(std::numeric_limits<double>::infinity());
       },
       "target_footprint.centroid_px"},
      {"centroid right of the image",
       [](v1::TargetFootprint* f) { f->mutable_centroid_px()->set_u_px(512.5); },
       "target_footprint.centroid_px"},
      {"centroid above the image",
       [](v1::TargetFootprint* f) { f->mutable_centroid_px()->set_v_px(-3.0); },
       "target_footprint.centroid_px"},
      {"no centroid", [](v1::TargetFootprint* f) { f->clear_centroid_px(); },
       "target_footprint.centroid_px"},
      {"NaN axis", [&](v1::TargetFootprint* f) { f->set_principal_angle_rad(nan); },
       "target_footprint.principal_angle_rad"},
      {"negative length", [](v1::TargetFootprint* f) { f->set_length_m(-0.1); },
       "target_footprint.length_m"},
      {"NaN width", [&](v1::TargetFootprint* f) { f->set_width_m(nan); },
       "target_footprint.width_m"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    v1::ExecuteGraspRequest req = p->request;
    c.breaks(req.mutable_target_footprint());
    grpc::ClientContext ctx;
    auto reader = (*rig)->controller().ExecuteGrasp(&ctx, req);
    v1::ExecuteGraspEvent event;
    int events = 0;
    while (reader->Read(&event)) ++events;
    const grpc::Status s = reader->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr(c.field));
    EXPECT_EQ(events, 0);
  }
  EXPECT_EQ(step_index(), steps_before);
  const v1::JointState after = joints();
  ASSERT_EQ(after.position_rad_size(), before.position_rad_size());
  for (int i = 0; i < after.position_rad_size(); ++i) {
    EXPECT_EQ(after.position_rad(i), before.position_rad(i));
  }
  EXPECT_EQ(after.finger_position_m(), before.finger_position_m());
  (*rig)->CloseSession(p->session_id);
}

}  // namespace
}  // namespace clasp::controller::testing
