#include "services/reasoner/constraint_predicates.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace clasp::reasoner {

const char* PredicateName(Predicate p) {
  switch (p) {
    case Predicate::kTarget:
      return "target";
    case Predicate::kInImage:
      return "in_image";
    case Predicate::kCenterInMask:
      return "center_in_mask";
    case Predicate::kContactsOnBoundary:
      return "contacts_on_boundary";
    case Predicate::kWidthFeasible:
      return "width_feasible";
    case Predicate::kClearance:
      return "clearance";
    case Predicate::kInWorkspace:
      return "in_workspace";
    case Predicate::kZone:
      return "zone";
  }
  return "unknown";
}

FootprintCheck CheckFootprint(const TargetView& view, const Eigen::Vector2d& contact_px,
                              const Eigen::Vector2d& outward, double half_width_px,
                              const GripperConfig& gripper, double step_px) {
  FootprintCheck out;
  const double mpp = view.metres_per_px;
  const Eigen::Vector2d across(-outward.y(), outward.x());
  const double reach_px = std::max(
      0.0, (0.5 * gripper.max_opening_m + gripper.finger_thickness_m) / mpp - half_width_px);
  const double half_w_px = 0.5 * gripper.finger_width_m / mpp;
  // Pixels this close to the contact belong to the contact itself (staircase of the mask).
  constexpr double kOwnBoundaryPx = 2.5;
  const double required_depth_m =
      view.top_depth_m + std::min(gripper.finger_insert_depth_m, 0.5 * view.height_m);
  const cv::Mat& depth = view.scene->depth;
  int samples = 0;
  int blocked = 0;
  // Sampled at half a pixel, half a pixel beyond the pad's edges, so no covered pixel is missed.
  for (double s = 1.0; s <= reach_px + 0.5 + 1e-9; s += step_px) {
    for (double t = -half_w_px - 0.5; t <= half_w_px + 0.5 + 1e-9; t += step_px) {
      const Eigen::Vector2d p = contact_px + s * outward + t * across;
      ++samples;
      if (!view.InImage(p)) {
        ++blocked;
        continue;
      }
      const int r = static_cast<int>(p.y());
      const int c = static_cast<int>(p.x());
      out.min_neighbour_distance_px = std::min(
          out.min_neighbour_distance_px, static_cast<double>(view.dist_others.at<float>(r, c)));
      const bool own = view.mask.at<uint8_t>(r, c) != 0;
      if (own && s <= kOwnBoundaryPx) continue;
      const bool neighbour = view.others.at<uint8_t>(r, c) != 0;
      out.neighbour_hits += neighbour ? 1 : 0;
      bool hit = own || neighbour;
      if (!hit && !depth.empty()) {
        const float z = depth.at<float>(r, c);
        hit = std::isfinite(z) && z < required_depth_m;
      }
      if (hit) ++blocked;
    }
  }
  out.blocked_fraction = samples > 0 ? static_cast<double>(blocked) / samples : 1.0;
  return out;
}

double PalmBlockedFraction(const TargetView& view, const Eigen::Vector2d& centre_px,
                           const Eigen::Vector2d& jaw_dir, const GripperConfig& gripper,
                           double step_px) {
  const cv::Mat& depth = view.scene->depth;
  if (depth.empty() || !(view.metres_per_px > 0.0)) return 0.0;
  const Eigen::Vector2d across(-jaw_dir.y(), jaw_dir.x());
  const double half_span_px = 0.5 * gripper.palm_span_m / view.metres_per_px;
  const double half_thick_px = 0.5 * gripper.palm_thickness_m / view.metres_per_px;
  // The fingertips go where the controller sends them (pix2base.h: the insertion below the
  // top, no lower than the fingertip floor); the palm's underside is then
  // palm_above_fingertip_m nearer the camera (heights as depth differences, as the footprint
  // check does for a camera looking down on the table).
  const double fingertip_depth_m =
      view.top_depth_m + std::clamp(view.height_m - gripper.min_fingertip_height_m, 0.0,
                                    gripper.finger_insert_depth_m);
  const double palm_depth_m = fingertip_depth_m - gripper.palm_above_fingertip_m;
  int samples = 0;
  int blocked = 0;
  for (double s = -half_span_px; s <= half_span_px + 1e-9; s += step_px) {
    for (double t = -half_thick_px; t <= half_thick_px + 1e-9; t += step_px) {
      const Eigen::Vector2d p = centre_px + s * jaw_dir + t * across;
      if (!view.InImage(p)) continue;
      ++samples;
      const float z = depth.at<float>(static_cast<int>(p.y()), static_cast<int>(p.x()));
      blocked += std::isfinite(z) && z <= palm_depth_m;
    }
  }
  return samples > 0 ? static_cast<double>(blocked) / samples : 0.0;
}

double MeasuredWidthM(const TargetView& view, const ImageGrasp& grasp) {
  return (grasp.width_px() + 1.0) * view.metres_per_px;
}

namespace {

void Add(std::vector<Violation>& v, Predicate p, std::string message) {
  v.push_back({p, std::move(message)});
}

// Both contacts in the image (else nothing further can be checked: returns false), the
// centre in the target's mask and the contacts on its boundary.
bool CheckContacts(const TargetView& view, const ImageGrasp& g, const ReasonerConfig& config,
                   std::vector<Violation>& v) {
  const std::pair<const char*, Eigen::Vector2d> contacts[] = {{"p1_px", g.p1_px},
                                                              {"p2_px", g.p2_px}};
  bool in_image = true;
  for (const auto& [name, p] : contacts) {
    if (!view.InImage(p)) {
      Add(v, Predicate::kInImage,
          absl::StrFormat("%s (%.1f, %.1f) is outside the %dx%d image", name, p.x(), p.y(),
                          view.width_px, view.height_px));
      in_image = false;
    }
  }
  if (!in_image) return false;
  const Eigen::Vector2d c = g.center_px();
  if (!view.InMask(c)) {
    Add(v, Predicate::kCenterInMask,
        absl::StrFormat("centre (%.1f, %.1f) is outside the target's mask", c.x(), c.y()));
  }
  const double tol = config.predicates.contact_boundary_tol_px;
  for (const auto& [name, p] : contacts) {
    const double dist = view.BoundaryDistancePx(p);
    if (dist > tol) {
      Add(v, Predicate::kContactsOnBoundary,
          absl::StrFormat(
              "%s (%.1f, %.1f) is %.1f px from the mask boundary (tolerance %.1f px, %s)", name,
              p.x(), p.y(), dist, tol, view.InMask(p) ? "inside" : "outside"));
    }
  }
  return true;
}

// The width between the contacts, and the decision's width_m, inside the gripper's range
// and consistent with each other.
void CheckWidth(const TargetView& view, const GraspDecision& d, const ReasonerConfig& config,
                std::vector<Violation>& v) {
  const GripperConfig& gr = config.gripper;
  const double measured = MeasuredWidthM(view, d.grasp);
  if (measured < gr.min_object_width_m || measured > gr.max_object_width_m) {
    Add(v, Predicate::kWidthFeasible,
        absl::StrFormat("width between the contacts %.4f m is outside [%.3f, %.3f] m", measured,
                        gr.min_object_width_m, gr.max_object_width_m));
  } else if (d.width_m < gr.min_object_width_m || d.width_m > gr.max_object_width_m) {
    Add(v, Predicate::kWidthFeasible,
        absl::StrFormat("width_m %.4f m is outside [%.3f, %.3f] m", d.width_m,
                        gr.min_object_width_m, gr.max_object_width_m));
  } else if (std::abs(d.width_m - measured) > config.predicates.width_consistency * measured) {
    Add(v, Predicate::kWidthFeasible,
        absl::StrFormat("width_m %.4f m disagrees with the contacts' %.4f m", d.width_m, measured));
  }
}

// Room for the open fingers on both sides.
void CheckClearance(const TargetView& view, const ImageGrasp& g, const ReasonerConfig& config,
                    std::vector<Violation>& v) {
  if (g.width_px() <= 1e-9) return;
  const Eigen::Vector2d dir = (g.p2_px - g.p1_px).normalized();
  const double half_px = 0.5 * (g.p2_px - g.p1_px).norm();
  const FootprintCheck f1 = CheckFootprint(view, g.p1_px, -dir, half_px, config.gripper);
  const FootprintCheck f2 = CheckFootprint(view, g.p2_px, dir, half_px, config.gripper);
  const double worst = std::max(f1.blocked_fraction, f2.blocked_fraction);
  if (f1.neighbour_hits + f2.neighbour_hits > 0) {
    Add(v, Predicate::kClearance,
        absl::StrFormat("a finger footprint touches a neighbouring object (%d samples on the p1 "
                        "side, %d on the p2 side)",
                        f1.neighbour_hits, f2.neighbour_hits));
  } else if (worst > config.predicates.max_blocked_fraction) {
    Add(v, Predicate::kClearance,
        absl::StrFormat("finger footprint %.0f%% occupied (p1 side %.0f%%, p2 side %.0f%%, "
                        "allowed %.0f%%)",
                        100 * worst, 100 * f1.blocked_fraction, 100 * f2.blocked_fraction,
                        100 * config.predicates.max_blocked_fraction));
  }
  // Any sample counts: depth noise is millimetres against the centimetres between the palm
  // and the table, and a neighbour's edge the palm's corner lands on is a sample or two.
  const double palm = PalmBlockedFraction(view, g.center_px(), dir, config.gripper);
  if (palm > 0.0) {
    Add(v, Predicate::kClearance,
        absl::StrFormat("something under the palm reaches up to it (%.0f%% of its footprint): "
                        "a neighbour taller than the grasp depth plus %.3f m",
                        100 * palm, config.gripper.palm_above_fingertip_m));
  }
}

// The reachable workspace: where the centre's viewing ray meets the table plane.
void CheckWorkspace(const TargetView& view, const ImageGrasp& g, const WorkspaceConfig& ws,
                    std::vector<Violation>& v) {
  const auto p_B = PixelRayToBasePlane(view.scene->camera, g.center_px(), 0.0);
  if (!p_B) {
    Add(v, Predicate::kInWorkspace, "the centre's viewing ray does not meet the table plane");
    return;
  }
  const double r = std::hypot(p_B->x(), p_B->y());
  if (r < ws.min_radius_m || r > ws.max_radius_m || p_B->x() < ws.min_x_m ||
      p_B->x() > ws.max_x_m || p_B->y() < ws.min_y_m || p_B->y() > ws.max_y_m) {
    Add(v, Predicate::kInWorkspace,
        absl::StrFormat("centre at base (%.3f, %.3f) m, radius %.3f m, is outside the "
                        "workspace (radius [%.2f, %.2f] m)",
                        p_B->x(), p_B->y(), r, ws.min_radius_m, ws.max_radius_m));
  }
}

// The decision's zone is one of the scene's and holds its category.
void CheckZone(const TargetView& view, const GraspDecision& d, std::vector<Violation>& v) {
  if (view.scene->zones.empty()) return;
  const Zone* zone = nullptr;
  for (const Zone& z : view.scene->zones) {
    if (z.name == d.zone) zone = &z;
  }
  if (zone == nullptr) {
    Add(v, Predicate::kZone, absl::StrCat("zone \"", d.zone, "\" is not one of the scene's zones"));
  } else if (zone->category != d.category) {
    Add(v, Predicate::kZone,
        absl::StrCat("zone \"", d.zone, "\" holds ", CategoryName(zone->category), ", not ",
                     CategoryName(d.category)));
  }
}

}  // namespace

std::vector<Violation> CheckDecision(const TargetView& view, const GraspDecision& d,
                                     const ReasonerConfig& config) {
  std::vector<Violation> v;
  const ImageGrasp& g = d.grasp;
  if (!g.p1_px.allFinite() || !g.p2_px.allFinite() || !std::isfinite(d.width_m)) {
    Add(v, Predicate::kInImage, "contacts or width are not finite");
    return v;
  }
  if (d.target_id != view.target->id) {
    Add(v, Predicate::kTarget,
        absl::StrCat("target_id ", d.target_id, " is not the requested target ", view.target->id));
  }
  if (!CheckContacts(view, g, config, v)) return v;
  CheckWidth(view, d, config, v);
  CheckClearance(view, g, config, v);
  if (config.predicates.check_workspace) CheckWorkspace(view, g, config.workspace, v);
  CheckZone(view, d, v);
  return v;
}

std::string DescribeViolations(const std::vector<Violation>& violations) {
  std::string out;
  for (const Violation& v : violations) {
    absl::StrAppend(&out, out.empty() ? "" : "; ", PredicateName(v.predicate), ": ", v.message);
  }
  return out;
}

}  // namespace clasp::reasoner
