#include "services/common/cell/cell.h"

#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"

namespace clasp::cell {

const Cell& DefaultCell() {
  static const Cell* const kCell = [] {
    auto* cell = new Cell;
    // Within reach and clear of the spawn area: toys and blocks on the arm's left, tools on
    // its right.
    cell->zones = {
        {Category::kToys, "toys", Eigen::Vector2d(0.14, 0.29), Eigen::Vector2d(0.14, 0.14), 0.0},
        {Category::kBlocks, "blocks", Eigen::Vector2d(0.32, 0.29), Eigen::Vector2d(0.14, 0.14),
         0.0},
        {Category::kTools, "tools", Eigen::Vector2d(0.22, -0.30), Eigen::Vector2d(0.26, 0.14), 0.0},
    };
    return cell;
  }();
  return *kCell;
}

double MinPadGap_m(const Cell& cell) {
  return 2.0 * (cell.arm->gripper.finger_min_m - cell.gripper.pad.inward_m());
}

double MaxPadGap_m(const Cell& cell) {
  return 2.0 * (cell.arm->gripper.finger_max_m - cell.gripper.pad.inward_m());
}

double MinGraspWidth_m(const Cell& cell) {
  return MinPadGap_m(cell) + cell.gripper.min_squeeze_travel_m;
}

double MaxGraspWidth_m(const Cell& cell) {
  return MaxPadGap_m(cell) - 2.0 * cell.gripper.jaw_clearance_m;
}

namespace {

absl::Status Positive(double value, const char* field) {
  if (std::isfinite(value) && value > 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be finite and > 0, got ", value));
}

absl::Status NonNegative(double value, const char* field) {
  if (std::isfinite(value) && value >= 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be finite and >= 0, got ", value));
}

bool Inside(const Eigen::Vector2d& p, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi) {
  return (p.array() >= lo.array()).all() && (p.array() <= hi.array()).all();
}

}  // namespace

absl::Status ValidateCell(const Cell& cell) {
  if (cell.arm == nullptr) return absl::InvalidArgumentError("arm: no arm description");
  const GripperCell& g = cell.gripper;
  for (const auto& [value, field] :
       {std::pair{g.pad.thickness_m, "gripper.pad.thickness_m"},
        {g.pad.length_m, "gripper.pad.length_m"},
        {g.pad.width_m, "gripper.pad.width_m"},
        {g.max_squeeze_force_n, "gripper.max_squeeze_force_n"},
        {cell.floors.min_fingertip_height_m, "floors.min_fingertip_height_m"},
        {cell.floors.min_link_height_m, "floors.min_link_height_m"},
        {cell.table.thickness_m, "table.thickness_m"},
        {cell.camera.distance_m, "camera.distance_m"},
        {cell.contact.pad_stiffness_n_m, "contact.pad_stiffness_n_m"},
        {cell.contact.link_stiffness_n_m, "contact.link_stiffness_n_m"}}) {
    if (absl::Status s = Positive(value, field); !s.ok()) return s;
  }
  for (const auto& [value, field] :
       {std::pair{g.finger_insertion_m, "gripper.finger_insertion_m"},
        {g.jaw_clearance_m, "gripper.jaw_clearance_m"},
        {g.min_squeeze_travel_m, "gripper.min_squeeze_travel_m"},
        {cell.contact.friction_coefficient, "contact.friction_coefficient"},
        {cell.contact.pad_damping_n_s_m, "contact.pad_damping_n_s_m"},
        {cell.contact.link_damping_n_s_m, "contact.link_damping_n_s_m"}}) {
    if (absl::Status s = NonNegative(value, field); !s.ok()) return s;
  }
  if (!(MinPadGap_m(cell) > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("gripper.pad.thickness_m: ", g.pad.thickness_m,
                     " leaves no gap between the closed fingers (each ",
                     cell.arm->gripper.finger_min_m, " m from the centre)"));
  }
  if (!(MinGraspWidth_m(cell) < MaxGraspWidth_m(cell))) {
    return absl::InvalidArgumentError(absl::StrCat(
        "gripper: no object width fits: the narrowest graspable (", MinGraspWidth_m(cell),
        " m) is not below the widest (", MaxGraspWidth_m(cell), " m)"));
  }
  const TableLayout& t = cell.table;
  if (!std::isfinite(t.surface_z_m)) {
    return absl::InvalidArgumentError("table.surface_z_m must be finite");
  }
  if (!t.table_min.allFinite() || !t.table_max.allFinite() ||
      !(t.table_min.array() < t.table_max.array()).all()) {
    return absl::InvalidArgumentError("table.table_min must be finite and below table.table_max");
  }
  if (!t.spawn_min.allFinite() || !t.spawn_max.allFinite() ||
      !(t.spawn_min.array() < t.spawn_max.array()).all() ||
      !Inside(t.spawn_min, t.table_min, t.table_max) ||
      !Inside(t.spawn_max, t.table_min, t.table_max)) {
    return absl::InvalidArgumentError(
        "table.spawn_min/spawn_max must be a non-empty box on the table");
  }
  for (size_t i = 0; i < cell.zones.size(); ++i) {
    const Zone& z = cell.zones[i];
    if (!z.center_B.allFinite() || !z.size_m.allFinite() || !std::isfinite(z.yaw_rad) ||
        !(z.size_m.array() > 0.0).all() || !t.Contains(z.center_B)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "zones[", i, "] (", z.name, "): needs a finite centre on the table and a positive size"));
    }
  }
  const CameraMount& c = cell.camera;
  if (!(c.horizontal_fov_rad > 0.0 && c.horizontal_fov_rad < 3.14159265358979323846)) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera.horizontal_fov_rad must be in (0, pi), got ", c.horizontal_fov_rad));
  }
  if (!c.look_at_B.allFinite() || !c.up_B.allFinite() || c.up_B.norm() < 1e-9 ||
      std::abs(c.up_B.normalized().z()) > 0.99) {
    return absl::InvalidArgumentError(
        "camera.look_at_B and camera.up_B must be finite, and up_B not along the view (z)");
  }
  return absl::OkStatus();
}

}  // namespace clasp::cell
