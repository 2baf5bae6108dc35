#include "services/common/grpc/cell_conversions.h"

#include "absl/strings/str_cat.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/status_macros.h"

namespace clasp {
namespace {

v1::Vector2 Vec2(const Eigen::Vector2d& v) {
  v1::Vector2 out;
  out.set_x(v.x());
  out.set_y(v.y());
  return out;
}

v1::Vector3 Vec3(const Eigen::Vector3d& v) {
  v1::Vector3 out;
  out.set_x(v.x());
  out.set_y(v.y());
  out.set_z(v.z());
  return out;
}

Eigen::Vector2d FromVec2(const v1::Vector2& v) { return {v.x(), v.y()}; }
Eigen::Vector3d FromVec3(const v1::Vector3& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

v1::Cell ToProtoCell(const cell::Cell& c) {
  v1::Cell m;
  m.set_arm("wx250s");
  v1::GripperCell* g = m.mutable_gripper();
  g->mutable_pad()->set_thickness_m(c.gripper.pad.thickness_m);
  g->mutable_pad()->set_length_m(c.gripper.pad.length_m);
  g->mutable_pad()->set_width_m(c.gripper.pad.width_m);
  g->set_max_squeeze_force_n(c.gripper.max_squeeze_force_n);
  g->set_finger_insertion_m(c.gripper.finger_insertion_m);
  g->set_jaw_clearance_m(c.gripper.jaw_clearance_m);
  g->set_min_squeeze_travel_m(c.gripper.min_squeeze_travel_m);
  m.mutable_floors()->set_min_fingertip_height_m(c.floors.min_fingertip_height_m);
  m.mutable_floors()->set_min_link_height_m(c.floors.min_link_height_m);
  v1::TableLayout* t = m.mutable_table();
  t->set_surface_z_m(c.table.surface_z_m);
  t->set_thickness_m(c.table.thickness_m);
  *t->mutable_table_min_m() = Vec2(c.table.table_min);
  *t->mutable_table_max_m() = Vec2(c.table.table_max);
  *t->mutable_spawn_min_m() = Vec2(c.table.spawn_min);
  *t->mutable_spawn_max_m() = Vec2(c.table.spawn_max);
  for (const Zone& zone : c.zones) *m.add_zones() = ToProtoZone(zone);
  *m.mutable_camera()->mutable_look_at_m() = Vec3(c.camera.look_at_B);
  m.mutable_camera()->set_distance_m(c.camera.distance_m);
  m.mutable_camera()->set_horizontal_fov_rad(c.camera.horizontal_fov_rad);
  *m.mutable_camera()->mutable_up() = Vec3(c.camera.up_B);
  v1::ContactParameters* k = m.mutable_contact();
  k->set_friction_coefficient(c.contact.friction_coefficient);
  k->set_pad_stiffness_n_m(c.contact.pad_stiffness_n_m);
  k->set_pad_damping_n_s_m(c.contact.pad_damping_n_s_m);
  k->set_link_stiffness_n_m(c.contact.link_stiffness_n_m);
  k->set_link_damping_n_s_m(c.contact.link_damping_n_s_m);
  return m;
}

absl::StatusOr<cell::Cell> FromProtoCell(const v1::Cell& m, const std::string& field) {
  if (m.arm() != "wx250s") {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".arm: \"", m.arm(), "\" is not a described arm (\"wx250s\")"));
  }
  cell::Cell c;
  c.arm = &robot::Wx250s();
  c.gripper.pad.thickness_m = m.gripper().pad().thickness_m();
  c.gripper.pad.length_m = m.gripper().pad().length_m();
  c.gripper.pad.width_m = m.gripper().pad().width_m();
  c.gripper.max_squeeze_force_n = m.gripper().max_squeeze_force_n();
  c.gripper.finger_insertion_m = m.gripper().finger_insertion_m();
  c.gripper.jaw_clearance_m = m.gripper().jaw_clearance_m();
  c.gripper.min_squeeze_travel_m = m.gripper().min_squeeze_travel_m();
  c.floors.min_fingertip_height_m = m.floors().min_fingertip_height_m();
  c.floors.min_link_height_m = m.floors().min_link_height_m();
  c.table.surface_z_m = m.table().surface_z_m();
  c.table.thickness_m = m.table().thickness_m();
  c.table.table_min = FromVec2(m.table().table_min_m());
  c.table.table_max = FromVec2(m.table().table_max_m());
  c.table.spawn_min = FromVec2(m.table().spawn_min_m());
  c.table.spawn_max = FromVec2(m.table().spawn_max_m());
  for (int i = 0; i < m.zones_size(); ++i) {
    ASSIGN_OR_RETURN(Zone zone, FromProtoZone(m.zones(i), absl::StrCat(field, ".zones[", i, "]")));
    c.zones.push_back(std::move(zone));
  }
  c.camera.look_at_B = FromVec3(m.camera().look_at_m());
  c.camera.distance_m = m.camera().distance_m();
  c.camera.horizontal_fov_rad = m.camera().horizontal_fov_rad();
  c.camera.up_B = FromVec3(m.camera().up());
  c.contact.friction_coefficient = m.contact().friction_coefficient();
  c.contact.pad_stiffness_n_m = m.contact().pad_stiffness_n_m();
  c.contact.pad_damping_n_s_m = m.contact().pad_damping_n_s_m();
  c.contact.link_stiffness_n_m = m.contact().link_stiffness_n_m();
  c.contact.link_damping_n_s_m = m.contact().link_damping_n_s_m();
  if (absl::Status s = cell::ValidateCell(c); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".", s.message()));
  }
  return c;
}

}  // namespace clasp
