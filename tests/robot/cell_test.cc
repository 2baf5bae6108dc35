// Issue 17: every service derives its limits from the one cell model
// (services/common/cell/cell.h). Each check compares a service's own default, as that
// service would run with it, against the cell: a copy that drifts fails here.
#include "services/common/cell/cell.h"

#include <cmath>

#include "gmock/gmock.h"
#include "google/protobuf/util/json_util.h"
#include "gtest/gtest.h"
#include "services/common/grpc/cell_conversions.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/controller/motion_plan.h"
#include "services/controller/pix2base.h"
#include "services/controller/safety_envelope.h"
#include "services/judger/judger.h"
#include "services/reasoner/reasoner_config.h"
#include "services/simulator/world.h"
#include "tests/status_matchers.h"

namespace clasp::cell {
namespace {

const Cell& kCell = DefaultCell();

TEST(CellTest, DerivedGripperFiguresAreTheWidowXGripper) {
  // widowx250s.md: each finger 0.015-0.037 m from the centre; the pads 16 mm thick.
  EXPECT_NEAR(MinPadGap_m(kCell), 0.014, 1e-12);
  EXPECT_NEAR(MaxPadGap_m(kCell), 0.058, 1e-12);
  EXPECT_NEAR(MinGraspWidth_m(kCell), 0.016, 1e-12);
  EXPECT_NEAR(MaxGraspWidth_m(kCell), 0.054, 1e-12);
  EXPECT_EQ(kCell.arm, &robot::Wx250s());
  ASSERT_EQ(kCell.zones.size(), 3u);
  for (const Zone& zone : kCell.zones) {
    EXPECT_TRUE(kCell.table.Contains(zone.center_B)) << zone.name;
  }
}

TEST(CellTest, TheSimulatorBuildsItsWorldFromTheCell) {
  EXPECT_EQ(&sim::DefaultTableLayout(), &kCell.table);
  const std::vector<Zone> zones = sim::DefaultZones();
  ASSERT_EQ(zones.size(), kCell.zones.size());
  for (size_t i = 0; i < zones.size(); ++i) {
    EXPECT_EQ(zones[i].name, kCell.zones[i].name);
    EXPECT_EQ(zones[i].center_B, kCell.zones[i].center_B);
    EXPECT_EQ(zones[i].size_m, kCell.zones[i].size_m);
  }
  // The camera looks at the mount's point from the mount's distance.
  auto camera = sim::DefaultCamera(640, 480);
  ASSERT_TRUE(camera.ok());
  const Eigen::Vector3d p_BCamera = camera->X_BC.translation();
  EXPECT_NEAR((p_BCamera - kCell.camera.look_at_B).norm(), kCell.camera.distance_m, 1e-9);
  const Eigen::Vector3d optical_axis_B = camera->X_BC.linear().col(2);
  EXPECT_NEAR(optical_axis_B.dot((kCell.camera.look_at_B - p_BCamera).normalized()), 1.0, 1e-9);
  // The open pads leave the cell's widest gap: every catalogue grasp fits it.
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    EXPECT_LT(sim::CatalogModel(static_cast<ObjectClass>(c)).grasp.width_m, MaxPadGap_m(kCell));
  }
}

TEST(CellTest, TheControllerDerivesItsLimitsFromTheCell) {
  const controller::SafetyEnvelope envelope;
  EXPECT_EQ(envelope.table_z_m, kCell.table.surface_z_m);
  EXPECT_EQ(envelope.min_fingertip_height_m, kCell.floors.min_fingertip_height_m);
  EXPECT_EQ(envelope.min_link_height_m, kCell.floors.min_link_height_m);
  const controller::Pix2BaseOptions pix2base;
  EXPECT_EQ(pix2base.table_z_m, kCell.table.surface_z_m);
  EXPECT_EQ(pix2base.finger_insertion_m, kCell.gripper.finger_insertion_m);
  EXPECT_EQ(pix2base.min_fingertip_height_m, kCell.floors.min_fingertip_height_m);
  // The simulated arms the stack runs use the same figures.
  const controller::ControllerServiceOptions sim = controller::SimControllerOptions();
  EXPECT_EQ(sim.planner.finger_pad_thickness_m, kCell.gripper.pad.inward_m());
  EXPECT_EQ(sim.planner.width_clearance_m, kCell.gripper.jaw_clearance_m);
  EXPECT_EQ(sim.planner.envelope.min_fingertip_height_m, kCell.floors.min_fingertip_height_m);
  EXPECT_EQ(sim.pix2base.min_fingertip_height_m, kCell.floors.min_fingertip_height_m);
  // The planner accepts exactly the widths the reasoner proposes.
  controller::GraspPlaceCommand command;
  command.p_BG = Eigen::Vector3d(0.3, 0.0, 0.02);
  command.zone = "toys";
  controller::PlannerConfig planner = sim.planner;
  planner.zones = kCell.zones;
  for (const double width_m : {MinGraspWidth_m(kCell), MaxGraspWidth_m(kCell)}) {
    command.width_m = width_m;
    EXPECT_TRUE(controller::ValidateGraspPlaceCommand(command, planner).ok()) << width_m;
  }
  command.width_m = MaxGraspWidth_m(kCell) + 0.001;
  EXPECT_FALSE(controller::ValidateGraspPlaceCommand(command, planner).ok());
}

TEST(CellTest, TheReasonerDerivesItsGripperFromTheCell) {
  const reasoner::GripperConfig gripper;
  EXPECT_EQ(gripper.min_object_width_m, MinGraspWidth_m(kCell));
  EXPECT_EQ(gripper.max_object_width_m, MaxGraspWidth_m(kCell));
  EXPECT_EQ(gripper.finger_thickness_m, kCell.gripper.pad.thickness_m);
  EXPECT_EQ(gripper.finger_width_m, kCell.gripper.pad.width_m);
  EXPECT_EQ(gripper.finger_insert_depth_m, kCell.gripper.finger_insertion_m);
  EXPECT_EQ(gripper.min_fingertip_height_m, kCell.floors.min_fingertip_height_m);
  EXPECT_EQ(gripper.friction_coefficient, kCell.contact.friction_coefficient);
}

TEST(CellTest, TheJudgerKnowsTheCellsTable) {
  const judger::JudgerConfig config;
  EXPECT_EQ(config.table.table_min, kCell.table.table_min);
  EXPECT_EQ(config.table.table_max, kCell.table.table_max);
}

TEST(CellTest, TheDefaultCellIsValidAndSurvivesItsMessageAndJson) {
  ASSERT_TRUE(ValidateCell(kCell).ok());
  std::string json;
  ASSERT_TRUE(google::protobuf::util::MessageToJsonString(ToProtoCell(kCell), &json).ok());
  v1::Cell parsed;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(json, &parsed).ok()) << json;
  absl::StatusOr<Cell> back = FromProtoCell(parsed, "cell");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->gripper.pad.thickness_m, kCell.gripper.pad.thickness_m);
  EXPECT_EQ(back->gripper.finger_insertion_m, kCell.gripper.finger_insertion_m);
  EXPECT_EQ(back->floors.min_fingertip_height_m, kCell.floors.min_fingertip_height_m);
  EXPECT_EQ(back->table.spawn_max, kCell.table.spawn_max);
  ASSERT_EQ(back->zones.size(), kCell.zones.size());
  EXPECT_EQ(back->zones[2].center_B, kCell.zones[2].center_B);
  EXPECT_EQ(back->camera.look_at_B, kCell.camera.look_at_B);
  EXPECT_EQ(back->contact.link_stiffness_n_m, kCell.contact.link_stiffness_n_m);
  EXPECT_EQ(MaxGraspWidth_m(*back), MaxGraspWidth_m(kCell));
}

TEST(CellTest, ABadCellIsRefusedNamingTheField) {
  using ::testing::HasSubstr;
  using testing::StatusIs;
  const auto refused = [](auto mutate) {
    v1::Cell m = ToProtoCell(DefaultCell());
    mutate(m);
    return FromProtoCell(m, "robot.cell").status();
  };
  EXPECT_THAT(refused([](v1::Cell& m) { m.set_arm("ur5"); }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("robot.cell.arm")));
  EXPECT_THAT(
      refused([](v1::Cell& m) { m.mutable_gripper()->mutable_pad()->set_width_m(0); }),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("robot.cell.gripper.pad.width_m")));
  EXPECT_THAT(
      refused([](v1::Cell& m) { m.mutable_gripper()->mutable_pad()->set_thickness_m(0.04); }),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("no gap")));
  EXPECT_THAT(
      refused([](v1::Cell& m) { m.mutable_floors()->set_min_fingertip_height_m(std::nan("")); }),
      StatusIs(absl::StatusCode::kInvalidArgument,
               HasSubstr("robot.cell.floors.min_fingertip_height_m")));
  EXPECT_THAT(refused([](v1::Cell& m) { m.mutable_table()->mutable_spawn_max_m()->set_x(2.0); }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("table.spawn")));
  EXPECT_THAT(refused([](v1::Cell& m) { m.mutable_zones(0)->mutable_center_m()->set_y(5.0); }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("zones[0]")));
  EXPECT_THAT(refused([](v1::Cell& m) { m.mutable_camera()->set_horizontal_fov_rad(4.0); }),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("camera.horizontal_fov_rad")));
}

}  // namespace
}  // namespace clasp::cell
