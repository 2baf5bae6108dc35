#include "services/reasoner/analytic_planner.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <optional>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "services/reasoner/constraint_predicates.h"

namespace clasp::reasoner {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kRayStepPx = 0.5;
// Neighbours beyond this from a finger footprint cost nothing.
constexpr double kClearanceScaleM = 0.03;
// A pad counts as touching where the face lies within this of the pad plane.
constexpr double kContactBandM = 0.003;
// Slack on the friction cone for face tilts measured from depth (pixel quantisation).
constexpr double kTiltToleranceRad = 2.0 * kPi / 180.0;

double Clamp01(double x) { return std::clamp(x, 0.0, 1.0); }

double AngleBetween(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return std::acos(std::clamp(a.dot(b) / (a.norm() * b.norm() + 1e-12), -1.0, 1.0));
}

// Index of each contour pixel in view.contour (-1 elsewhere), to find p2's normal.
cv::Mat ContourIndex(const TargetView& view) {
  cv::Mat idx(view.height_px, view.width_px, CV_32SC1, cv::Scalar(-1));
  for (size_t i = 0; i < view.contour.size(); ++i) {
    const Eigen::Vector2d& p = view.contour[i].p_px;
    idx.at<int>(static_cast<int>(p.y()), static_cast<int>(p.x())) = static_cast<int>(i);
  }
  return idx;
}

int NearestContour(const cv::Mat& idx, const TargetView& view, const Eigen::Vector2d& p) {
  const int r0 = static_cast<int>(p.y());
  const int c0 = static_cast<int>(p.x());
  int best = -1;
  double best_d = 1e9;
  for (int dr = -2; dr <= 2; ++dr) {
    for (int dc = -2; dc <= 2; ++dc) {
      const int r = r0 + dr;
      const int c = c0 + dc;
      if (r < 0 || c < 0 || r >= idx.rows || c >= idx.cols) continue;
      const int i = idx.at<int>(r, c);
      if (i < 0) continue;
      const double d = (view.contour[i].p_px - p).norm();
      if (d < best_d) {
        best_d = d;
        best = i;
      }
    }
  }
  return best;
}

// Fraction of a pad (finger_width across the closing axis) whose line meets the object's face
// within the contact band of the pad plane through `contact`.
double PadContactFraction(const TargetView& view, const Eigen::Vector2d& contact,
                          const Eigen::Vector2d& inward, const GripperConfig& g) {
  const Eigen::Vector2d across(-inward.y(), inward.x());
  const double half_w = 0.5 * g.finger_width_m / view.metres_per_px;
  const double band = std::max(1.5, kContactBandM / view.metres_per_px);
  int n = 0;
  int touching = 0;
  for (double t = -half_w; t <= half_w + 1e-9; t += 1.0) {
    ++n;
    for (double s = 0.0; s <= band; s += 0.5) {
      if (view.InMask(contact + t * across + s * inward)) {
        ++touching;
        break;
      }
    }
  }
  return n > 0 ? static_cast<double>(touching) / n : 0.0;
}

// Height above the table plane z = 0 of the surface seen at pixel p, from the depth image
// interpolated bilinearly between pixel centres (nearest pixel where a neighbour is invalid);
// NaN without valid depth there.
double SurfaceHeightM(const TargetView& view, const Eigen::Vector2d& p) {
  const cv::Mat& depth = view.scene->depth;
  if (depth.empty() || !view.InImage(p)) return std::nan("");
  const double x = p.x() - 0.5;
  const double y = p.y() - 0.5;
  const int c0 = std::clamp(static_cast<int>(std::floor(x)), 0, depth.cols - 2);
  const int r0 = std::clamp(static_cast<int>(std::floor(y)), 0, depth.rows - 2);
  const double fx = std::clamp(x - c0, 0.0, 1.0);
  const double fy = std::clamp(y - r0, 0.0, 1.0);
  const float d00 = depth.at<float>(r0, c0), d01 = depth.at<float>(r0, c0 + 1);
  const float d10 = depth.at<float>(r0 + 1, c0), d11 = depth.at<float>(r0 + 1, c0 + 1);
  double z = 0.0;
  if (std::isfinite(d00) && std::isfinite(d01) && std::isfinite(d10) && std::isfinite(d11) &&
      d00 > 0 && d01 > 0 && d10 > 0 && d11 > 0) {
    z = (1 - fy) * ((1 - fx) * d00 + fx * d01) + fy * ((1 - fx) * d10 + fx * d11);
  } else {
    z = depth.at<float>(static_cast<int>(p.y()), static_cast<int>(p.x()));
    if (!std::isfinite(z) || z <= 0.0) return std::nan("");
  }
  const Eigen::Vector3d p_C = PixelToCamera(view.scene->camera.intrinsics, p, z);
  return (view.scene->camera.X_BC * p_C).z();
}

// Height of the pads when they close, as the controller will place them: the top surface
// read from depth the way Pix2Base reads it, minus the cell's insertion, never below the
// fingertip floor. NaN without depth.
double PadHeightM(const TargetView& view, const ImageGrasp& grasp, const GripperConfig& g) {
  const std::optional<TopSurfaceEstimate> top = EstimateTopSurface(
      view.scene->camera, view.scene->depth, grasp, TopSurfaceSampling{}, /*table_z_m=*/0.0);
  if (!top.has_value()) return std::nan("");
  return std::max(top->height_m - g.finger_insert_depth_m, g.min_fingertip_height_m);
}

// Inclination from the vertical of the face a pad meets at height `pad_z_m` when it closes from
// `contact` along `inward` (radians): the horizontal run over which the surface seen in depth
// rises through a 1 cm band around the pad height. A wedge or the upper half of a sphere leans
// away from the pad, so the squeeze pushes the object out of the jaws; the 2D contour cannot
// see that. 0 when the depth cannot tell (no depth, an object too low for the band, or the
// band's top never reached along the ray).
double FaceTiltRad(const TargetView& view, const Eigen::Vector2d& contact,
                   const Eigen::Vector2d& inward, double max_run_px, double pad_z_m, double top_m) {
  if (!std::isfinite(pad_z_m) || !std::isfinite(top_m)) return 0.0;
  const double lo = std::max(0.002, pad_z_m - 0.005);
  const double hi = std::min(pad_z_m + 0.005, 0.85 * top_m);
  if (hi - lo < 0.004) return 0.0;
  // Where the profile crosses lo and hi, interpolated between samples.
  double s_lo = std::nan("");
  double prev_s = std::nan(""), prev_h = std::nan("");
  for (double s = -2.0; s <= max_run_px; s += 0.5) {
    const double h = SurfaceHeightM(view, contact + s * inward);
    if (!std::isfinite(h)) continue;
    const auto crossing = [&](double level) {
      if (!std::isfinite(prev_h) || h <= prev_h) return s;
      return prev_s + (s - prev_s) * std::clamp((level - prev_h) / (h - prev_h), 0.0, 1.0);
    };
    if (std::isnan(s_lo) && h >= lo) s_lo = crossing(lo);
    if (h >= hi) {
      return std::atan2(std::max(0.0, crossing(hi) - s_lo) * view.metres_per_px, hi - lo);
    }
    prev_s = s;
    prev_h = h;
  }
  return 0.0;
}

// Position of a point along the principal axis as a fraction of the length, 0 at min_along.
double AlongFraction(const TargetView& view, const Eigen::Vector2d& p) {
  const ObjectFrame& f = view.frame;
  const double span = std::max(f.max_along_px - f.min_along_px, 1e-6);
  return Clamp01((f.ToFrame(p).x() - f.min_along_px) / span);
}

double MeanWidth(const std::vector<double>& w, size_t from, size_t to) {
  double s = 0.0;
  for (size_t i = from; i < to; ++i) s += w[i];
  return to > from ? s / static_cast<double>(to - from) : 0.0;
}

// True when the wide end of the profile is at min_along (station 0).
bool WideEndAtMin(const std::vector<double>& w) {
  const size_t q = w.size() / 4;
  return MeanWidth(w, 0, q) >= MeanWidth(w, w.size() - q, w.size());
}

bool IsBlockLike(ObjectClass c) {
  return c == ObjectClass::kCuboid || c == ObjectClass::kCylinder ||
         c == ObjectClass::kSemiCylinder || c == ObjectClass::kTriangular ||
         c == ObjectClass::kLego;
}

}  // namespace

double SemanticEnergy(const TargetView& view, ObjectClass cls, const ImageGrasp& grasp,
                      std::string* description) {
  const std::vector<double>& w = view.width_profile_px;
  const double t = AlongFraction(view, grasp.center_px());
  // 0 when the jaws close across the principal axis, 1 when along it.
  const double along_axis = std::abs(std::cos(grasp.angle_rad() - view.frame.axis_rad));
  // How much the object's orientation matters: 0 for round blobs, 1 from elongation 1.5.
  const double elong = Clamp01((view.frame.elongation - 1.0) / 0.5);
  auto position_cost = [](double t_now, double t_want, double tol) {
    return Clamp01(std::abs(t_now - t_want) / tol);
  };
  std::string what;
  double e = 0.0;
  switch (cls) {
    case ObjectClass::kHammer: {
      // Handle just beside the head: the head is the wide end; its extent is where the profile
      // stays above 60% of the maximum width.
      const bool head_at_min = WideEndAtMin(w);
      const double w_max = *std::max_element(w.begin(), w.end());
      size_t head = 0;
      for (size_t i = 0; i < w.size(); ++i) {
        const size_t s = head_at_min ? i : w.size() - 1 - i;
        if (w[s] < 0.6 * w_max) break;
        head = i + 1;
      }
      const double head_frac = static_cast<double>(head) / w.size();
      const double from_head = head_at_min ? t : 1.0 - t;
      const double want = std::min(head_frac + std::max(0.08, 0.2 * (1.0 - head_frac)), 0.9);
      const double on_head = from_head < head_frac ? 1.0 : 0.0;
      e = std::max(on_head, 0.7 * position_cost(from_head, want, 0.4) + 0.3 * along_axis);
      what = absl::StrFormat("hammer: handle near the head (%.0f%% from the head, want %.0f%%)",
                             100 * from_head, 100 * want);
      break;
    }
    case ObjectClass::kScrewdriver: {
      // Handle = the thicker end; grasp in its middle.
      const double from_wide = WideEndAtMin(w) ? t : 1.0 - t;
      e = 0.7 * position_cost(from_wide, 0.25, 0.4) + 0.3 * along_axis;
      what = absl::StrFormat("screwdriver: handle (%.0f%% from the handle end)", 100 * from_wide);
      break;
    }
    case ObjectClass::kSpatula: {
      // Handle = the narrow end; the blade is wide.
      const double from_narrow = WideEndAtMin(w) ? 1.0 - t : t;
      e = 0.7 * position_cost(from_narrow, 0.3, 0.4) + 0.3 * along_axis;
      what = absl::StrFormat("spatula: handle (%.0f%% from the handle end)", 100 * from_narrow);
      break;
    }
    case ObjectClass::kScissors:
    case ObjectClass::kPliers: {
      // The joint sits between the jaws (narrow end) and the handles (wide end).
      const double from_narrow = WideEndAtMin(w) ? 1.0 - t : t;
      e = 0.7 * position_cost(from_narrow, 0.45, 0.35) + 0.3 * along_axis;
      what = absl::StrFormat("%s: joint region (%.0f%% from the tip)", ObjectClassName(cls),
                             100 * from_narrow);
      break;
    }
    case ObjectClass::kBanana:
      e = 0.6 * position_cost(t, 0.5, 0.35) + 0.4 * along_axis;
      what = absl::StrFormat("banana: middle (%.0f%% of its length)", 100 * t);
      break;
    default:
      if (IsBlockLike(cls)) {
        e = 0.7 * elong * along_axis + 0.3 * position_cost(t, 0.5, 0.5);
        what = absl::StrFormat(
            "%s: across the narrow side (%.0f deg from the minor axis)", ObjectClassName(cls),
            90.0 - UndirectedAngleDiff(grasp.angle_rad(), view.frame.axis_rad) * 180.0 / kPi);
      } else {
        e = 0.3 * elong * along_axis + 0.7 * position_cost(t, 0.5, 0.5);
        what = absl::StrFormat("%s: near the middle (%.0f%% of its length)", ObjectClassName(cls),
                               100 * t);
      }
  }
  if (description) *description = what;
  return Clamp01(e);
}

void ChooseDestination(const TargetView& view, const std::string& instruction, Category* category,
                       std::string* zone, std::string* reason) {
  const std::string lower = absl::AsciiStrToLower(instruction);
  // A zone named in the instruction ("... in the tools zone") wins when exactly one is named.
  const Zone* named = nullptr;
  int hits = 0;
  for (const Zone& z : view.scene->zones) {
    if (!z.name.empty() && lower.find(absl::AsciiStrToLower(z.name)) != std::string::npos) {
      named = &z;
      ++hits;
    }
  }
  if (hits == 1) {
    *category = named->category;
    *zone = named->name;
    *reason = absl::StrCat("the instruction names the ", named->name, " zone");
    return;
  }
  *category = CategoryOf(view.target->best_class);
  *zone = CategoryName(*category);
  for (const Zone& z : view.scene->zones) {
    if (z.category == *category) *zone = z.name;
  }
  *reason = absl::StrCat(ObjectClassName(view.target->best_class), " belongs to ",
                         CategoryName(*category));
}

namespace {

// The far contact of a closing ray from `start` along `dir`: the centre of the last mask
// pixel before the ray leaves the mask for three steps in a row (or the image).
Eigen::Vector2d MarchToExit(const TargetView& view, const Eigen::Vector2d& start,
                            const Eigen::Vector2d& dir) {
  Eigen::Vector2d last_in = start;
  int outside = 0;
  for (double s = kRayStepPx; outside < 3; s += kRayStepPx) {
    const Eigen::Vector2d p = start + s * dir;
    if (!view.InImage(p)) break;
    if (view.InMask(p)) {
      last_in = Eigen::Vector2d(std::floor(p.x()) + 0.5, std::floor(p.y()) + 0.5);
      outside = 0;
    } else {
      ++outside;
    }
  }
  return last_in;
}

// The 3D angles between the closing line and each contact face (in the image plane from
// the contour normals, tilted by the faces' slope in the depth); nullopt when either falls
// outside the friction cone (with kTiltToleranceRad for depth quantisation).
std::optional<std::pair<double, double>> ConeAngles(const TargetView& view, const cv::Mat& idx,
                                                    const ContourPoint& c1, const ImageGrasp& grasp,
                                                    const GripperConfig& g, double alpha) {
  const int j = NearestContour(idx, view, grasp.p2_px);
  if (j < 0) return std::nullopt;
  const Eigen::Vector2d dir = (grasp.p2_px - grasp.p1_px).normalized();
  const double b1 = AngleBetween(dir, -c1.normal);
  const double b2 = AngleBetween(-dir, -view.contour[j].normal);
  if (b1 > alpha || b2 > alpha) return std::nullopt;
  const double pad_z = PadHeightM(view, grasp, g);
  const double top = SurfaceHeightM(view, grasp.center_px());
  const double half_px = 0.5 * grasp.width_px();
  const double t1 = FaceTiltRad(view, grasp.p1_px, dir, half_px, pad_z, top);
  const double t2 = FaceTiltRad(view, grasp.p2_px, -dir, half_px, pad_z, top);
  const double a1 = std::acos(std::cos(b1) * std::cos(t1));
  const double a2 = std::acos(std::cos(b2) * std::cos(t2));
  if (std::max(a1, a2) > alpha + kTiltToleranceRad) return std::nullopt;
  return std::pair{a1, a2};
}

// The energy terms of a feasible candidate with cone angles `a1`, `a2` (paper, Eq. 6-8).
ScoredCandidate ScoreCandidate(const TargetView& view, const ReasonerConfig& config,
                               const PlanRequest& request, const ImageGrasp& grasp, double width_m,
                               double a1, double a2) {
  const GripperConfig& g = config.gripper;
  const EnergyWeights& wt = config.weights;
  const double alpha = std::atan(g.friction_coefficient);
  const double mpp = view.metres_per_px;
  const double half_len_px =
      std::max({std::abs(view.frame.min_along_px), std::abs(view.frame.max_along_px), 1.0});
  const double geo_sum =
      wt.antipodal + wt.contact + wt.clearance + wt.com + wt.torque + wt.width + 1e-12;
  const Eigen::Vector2d dir = (grasp.p2_px - grasp.p1_px).normalized();
  const double half_px = 0.5 * grasp.width_px();
  ScoredCandidate sc;
  sc.grasp = grasp;
  sc.width_m = width_m;
  EnergyTerms& e = sc.terms;
  e.antipodal = Clamp01(0.5 * (a1 + a2) / alpha);
  e.contact = 1.0 - 0.5 * (PadContactFraction(view, grasp.p1_px, dir, g) +
                           PadContactFraction(view, grasp.p2_px, -dir, g));
  const FootprintCheck f1 = CheckFootprint(view, grasp.p1_px, -dir, half_px, g, 1.0);
  const FootprintCheck f2 = CheckFootprint(view, grasp.p2_px, dir, half_px, g, 1.0);
  const double blocked = std::max(f1.blocked_fraction, f2.blocked_fraction) +
                         (f1.neighbour_hits + f2.neighbour_hits > 0 ? 1.0 : 0.0);
  const double near_m = std::min(f1.min_neighbour_distance_px, f2.min_neighbour_distance_px) * mpp;
  e.clearance = Clamp01(std::max(10.0 * blocked, 1.0 - near_m / kClearanceScaleM));
  const Eigen::Vector2d com = view.frame.centroid_px;
  e.com = Clamp01((grasp.center_px() - com).norm() / half_len_px);
  const Eigen::Vector2d rel = com - grasp.p1_px;
  e.torque = Clamp01(std::abs(rel.x() * dir.y() - rel.y() * dir.x()) / half_len_px);
  const double span = g.max_object_width_m - g.min_object_width_m;
  const double margin = std::min(width_m - g.min_object_width_m, g.max_object_width_m - width_m);
  e.width = Clamp01(1.0 - margin / (0.25 * span));
  e.geo = (wt.antipodal * e.antipodal + wt.contact * e.contact + wt.clearance * e.clearance +
           wt.com * e.com + wt.torque * e.torque + wt.width * e.width) /
          geo_sum;
  e.sem = SemanticEnergy(view, view.target->best_class, grasp, &sc.affordance);
  if (request.bias) {
    const double dc = (grasp.center_px() - request.bias->center_px).norm() * mpp;
    const double da = UndirectedAngleDiff(grasp.angle_rad(), request.bias->angle_rad);
    e.bias = Clamp01(0.5 * Clamp01(dc / 0.02) + 0.5 * da / (0.5 * kPi));
  }
  e.total = wt.lambda_geo * e.geo + wt.lambda_sem * e.sem +
            (request.bias ? config.heuristic.bias_weight * e.bias : 0.0);
  return sc;
}

}  // namespace

absl::StatusOr<std::vector<ScoredCandidate>> ScoreCandidates(const TargetView& view,
                                                             const ReasonerConfig& config,
                                                             const PlanRequest& request) {
  const GripperConfig& g = config.gripper;
  const double alpha = std::atan(g.friction_coefficient);
  const cv::Mat idx = ContourIndex(view);
  const int n = static_cast<int>(view.contour.size());
  const int step = std::max(1, static_cast<int>(std::round(config.sampler.contour_step_px)));
  const int dirs = std::max(1, config.sampler.directions_per_contact);

  std::vector<ScoredCandidate> out;
  int evaluated = 0;
  for (int i = 0; i < n && evaluated < config.sampler.max_candidates; i += step) {
    if ((i / step) % 16 == 0) {
      if (request.cancelled && request.cancelled())
        return absl::CancelledError("reasoning cancelled");
      if (request.deadline && absl::Now() > *request.deadline) {
        return absl::DeadlineExceededError("deadline passed while scoring analytic candidates");
      }
    }
    const ContourPoint& c1 = view.contour[i];
    for (int k = 0; k < dirs && evaluated < config.sampler.max_candidates; ++k) {
      // Rays spread over 80% of the friction cone around the inward normal.
      const double phi = dirs == 1 ? 0.0 : (-0.8 + 1.6 * k / (dirs - 1)) * alpha;
      const Eigen::Vector2d in = -c1.normal;
      const Eigen::Vector2d d(in.x() * std::cos(phi) - in.y() * std::sin(phi),
                              in.x() * std::sin(phi) + in.y() * std::cos(phi));
      const ImageGrasp grasp{c1.p_px, MarchToExit(view, c1.p_px, d)};
      if (grasp.width_px() < 1.0) continue;
      const double width_m = MeasuredWidthM(view, grasp);
      if (width_m < g.min_object_width_m || width_m > g.max_object_width_m) continue;
      const auto cone = ConeAngles(view, idx, c1, grasp, g, alpha);
      if (!cone) continue;
      ScoredCandidate sc =
          ScoreCandidate(view, config, request, grasp, width_m, cone->first, cone->second);
      if (request.on_candidate && !request.on_candidate(sc)) {
        return absl::CancelledError("reasoning cancelled by the candidate callback");
      }
      out.push_back(std::move(sc));
      ++evaluated;
    }
  }
  // Lowest energy first; ties broken by position so the order is deterministic.
  std::stable_sort(out.begin(), out.end(), [](const ScoredCandidate& a, const ScoredCandidate& b) {
    return a.terms.total < b.terms.total;
  });
  return out;
}

namespace {

bool NearForbidden(const ImageGrasp& g, const std::vector<ImageGrasp>& forbidden,
                   const TargetView& view, const HeuristicConfig& h) {
  for (const ImageGrasp& f : forbidden) {
    const double dc = (g.center_px() - f.center_px()).norm() * view.metres_per_px;
    if (dc < h.memory_radius_m &&
        UndirectedAngleDiff(g.angle_rad(), f.angle_rad()) < h.memory_angle_rad) {
      return true;
    }
  }
  return false;
}

bool Distinct(const ImageGrasp& a, const ImageGrasp& b) {
  return (a.center_px() - b.center_px()).norm() > 3.0 ||
         UndirectedAngleDiff(a.angle_rad(), b.angle_rad()) > 10.0 * kPi / 180.0;
}

GraspDecision MakeDecision(const TargetView& view, const ScoredCandidate& c, Category category,
                           const std::string& zone, double width_change_m, const GripperConfig& g) {
  GraspDecision d;
  d.target_id = view.target->id;
  d.target_class = view.target->best_class;
  d.grasp = c.grasp;
  d.width_m = std::clamp(c.width_m + width_change_m, g.min_object_width_m, g.max_object_width_m);
  d.category = category;
  d.zone = zone;
  d.energy = c.terms.total;
  d.score = Clamp01(1.0 - c.terms.total);
  d.source = DecisionSource::kAnalytic;
  return d;
}

std::string Rationale(const TargetView& view, const ScoredCandidate& c, const ReasonerConfig& cfg,
                      const std::string& dest_reason, const std::string& zone, size_t considered,
                      const std::string& extra) {
  const EnergyTerms& e = c.terms;
  const double alpha_deg = std::atan(cfg.gripper.friction_coefficient) * 180.0 / kPi;
  return absl::StrFormat(
      "%s #%d: %s; jaws at %.0f deg, width %.3f m; antipodal %.0f%% of the %.1f deg friction "
      "cone; pads %.0f%% in contact; centre %.1f cm from the centre of mass; E = %.2f*%.3f "
      "(geo) + %.2f*%.3f (sem)%s = %.3f, best of %d candidates; place in %s (%s)%s",
      ObjectClassName(view.target->best_class), view.target->id, c.affordance,
      c.grasp.angle_rad() * 180.0 / kPi, c.width_m, 100 * e.antipodal, alpha_deg,
      100 * (1.0 - e.contact),
      100 * (c.grasp.center_px() - view.frame.centroid_px).norm() * view.metres_per_px,
      cfg.weights.lambda_geo, e.geo, cfg.weights.lambda_sem, e.sem,
      e.bias > 0 ? absl::StrFormat(" + %.1f*%.3f (correction)", cfg.heuristic.bias_weight, e.bias)
                 : "",
      e.total, static_cast<int>(considered), zone, dest_reason, extra);
}

}  // namespace

absl::StatusOr<GraspDecision> PlanAnalytic(const TargetView& view, const ReasonerConfig& config,
                                           const PlanRequest& request) {
  auto scored = ScoreCandidates(view, config, request);
  if (!scored.ok()) return scored.status();
  Category category;
  std::string zone, dest_reason;
  ChooseDestination(view, request.instruction, &category, &zone, &dest_reason);
  const double width_change = request.bias ? request.bias->width_change_m : 0.0;

  int remembered = 0;
  int infeasible = 0;
  std::string first_violation;
  const ScoredCandidate* best = nullptr;
  std::optional<GraspDecision> decision;
  for (const ScoredCandidate& c : *scored) {
    if (decision && static_cast<int>(decision->alternatives.size()) >= config.sampler.top_k) break;
    if (NearForbidden(c.grasp, request.forbidden, view, config.heuristic)) {
      ++remembered;
      continue;
    }
    GraspDecision d = MakeDecision(view, c, category, zone, width_change, config.gripper);
    const std::vector<Violation> v = CheckDecision(view, d, config);
    if (!v.empty()) {
      if (first_violation.empty()) first_violation = DescribeViolations(v);
      ++infeasible;
      continue;
    }
    if (!decision) {
      best = &c;
      decision = std::move(d);
      continue;
    }
    bool distinct = Distinct(c.grasp, decision->grasp);
    for (const ImageGrasp& a : decision->alternatives) distinct = distinct && Distinct(c.grasp, a);
    if (distinct) decision->alternatives.push_back(c.grasp);
  }
  if (!decision) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no feasible grasp on target %d (%s): %d antipodal candidates within the width limits, "
        "%d rejected by the constraint predicates (first: %s), %d by the failed-grasp memory",
        view.target->id, ObjectClassName(view.target->best_class), static_cast<int>(scored->size()),
        infeasible, first_violation.empty() ? "none" : first_violation, remembered));
  }
  std::string extra;
  if (request.bias) absl::StrAppend(&extra, "; correction: ", request.bias->reason);
  if (remembered > 0) {
    absl::StrAppend(&extra,
                    absl::StrFormat("; %d candidates skipped near failed grasps", remembered));
  }
  decision->rationale = Rationale(view, *best, config, dest_reason, zone, scored->size(), extra);
  return *decision;
}

absl::StatusOr<GraspDecision> NearestFeasible(const TargetView& view, const ReasonerConfig& config,
                                              const ImageGrasp& wanted,
                                              const PlanRequest& request) {
  PlanRequest biased = request;
  biased.on_candidate = nullptr;
  PoseBias bias;
  bias.center_px = wanted.center_px();
  bias.angle_rad = wanted.angle_rad();
  bias.reason = "nearest feasible analytic candidate to the rejected grasp";
  biased.bias = bias;
  ReasonerConfig strong = config;
  strong.heuristic.bias_weight = std::max(config.heuristic.bias_weight, 10.0);
  return PlanAnalytic(view, strong, biased);
}

PoseBias CorrectedPose(const FailedAttempt& a, const TargetView& view, const HeuristicConfig& h) {
  const GraspCorrection& corr = a.judgement.correction;
  // Bounded shift in the image of the failed attempt.
  Eigen::Vector2d shift_px = corr.shift_px;
  const double max_px = h.max_shift_m / a.metres_per_px;
  if (shift_px.norm() > max_px) shift_px *= max_px / shift_px.norm();
  const double rotate = std::clamp(corr.rotate_rad, -h.max_rotate_rad, h.max_rotate_rad);
  const Eigen::Vector2d wanted_before = a.decision.grasp.center_px() + shift_px;
  // Map through the object frames: the object may have moved since.
  // The principal axis has no sign: when its folded direction flipped between the frames (the
  // object turned across +-90 deg), map through the opposite axis, assuming it turned < 90 deg.
  const double sign = a.frame.axis().dot(view.frame.axis()) >= 0.0 ? 1.0 : -1.0;
  const Eigen::Vector2d q_m = sign * a.frame.ToFrame(wanted_before) * a.metres_per_px;
  PoseBias bias;
  bias.center_px = view.frame.FromFrame(q_m / view.metres_per_px);
  const double rel_angle = a.decision.grasp.angle_rad() - a.frame.axis_rad + rotate;
  bias.angle_rad = FoldAngle(view.frame.axis_rad + rel_angle);
  bias.width_change_m =
      std::clamp(corr.width_change_m, -h.max_width_change_m, h.max_width_change_m);
  bias.reason = absl::StrFormat(
      "shift %.1f cm, rotate %.0f deg, width %+.1f cm after %s",
      100 * shift_px.norm() * a.metres_per_px, rotate * 180.0 / kPi, 100 * bias.width_change_m,
      a.judgement.rationale.empty() ? "a failed attempt" : a.judgement.rationale);
  return bias;
}

}  // namespace clasp::reasoner
