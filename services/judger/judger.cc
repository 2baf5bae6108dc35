#include "services/judger/judger.h"

#include <algorithm>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"

namespace clasp::judger {
namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;
// A contact closer than this to the centre of mass needs no shift.
constexpr double kCentredM = 0.003;

double Fold(double a) {
  a = std::fmod(a, std::numbers::pi);
  if (a <= -std::numbers::pi / 2) a += std::numbers::pi;
  if (a > std::numbers::pi / 2) a -= std::numbers::pi;
  return a;
}

bool SameCamera(const CameraModel& a, const CameraModel& b) {
  const PinholeIntrinsics& p = a.intrinsics;
  const PinholeIntrinsics& q = b.intrinsics;
  return p.width_px == q.width_px && p.height_px == q.height_px &&
         std::abs(p.fx_px - q.fx_px) < 1e-6 && std::abs(p.fy_px - q.fy_px) < 1e-6 &&
         std::abs(p.cx_px - q.cx_px) < 1e-6 && std::abs(p.cy_px - q.cy_px) < 1e-6 &&
         a.X_BC.matrix().isApprox(b.X_BC.matrix(), 1e-6);
}

absl::Status CheckMasks(const Scene& s, const char* name) {
  const PinholeIntrinsics& k = s.camera.intrinsics;
  for (size_t i = 0; i < s.objects.size(); ++i) {
    const cv::Mat& m = s.objects[i].mask;
    if (m.type() != CV_8UC1 || m.cols != k.width_px || m.rows != k.height_px) {
      return absl::InvalidArgumentError(
          absl::StrCat(name, ".objects[", i, "].mask must be CV_8UC1 of the camera's size"));
    }
  }
  return absl::OkStatus();
}

// Mask centroid (pixel centres at +0.5) and principal axis.
struct Pose2 {
  Eigen::Vector2d centroid_px = Eigen::Vector2d::Zero();
  double axis_rad = 0.0;
  double area_px = 0.0;
};
Pose2 MaskPose(const cv::Mat& mask) {
  Pose2 p;
  const cv::Moments m = cv::moments(mask, true);
  if (m.m00 <= 0) return p;
  p.centroid_px = Eigen::Vector2d(m.m10 / m.m00 + 0.5, m.m01 / m.m00 + 0.5);
  p.axis_rad = Fold(0.5 * std::atan2(2.0 * m.mu11, m.mu20 - m.mu02));
  p.area_px = m.m00;
  return p;
}

// A pixel on the plane at the object's top height, base-frame x, y.
Eigen::Vector2d OnTable(const Scene& s, const Eigen::Vector2d& uv, double height_m) {
  const auto p = PixelRayToBasePlane(s.camera, uv, height_m);
  return p ? Eigen::Vector2d(p->x(), p->y()) : Eigen::Vector2d(NAN, NAN);
}

// Centre of the target's footprint in the base frame (x, y): the mean of its mask pixels
// back-projected with their own depth, i.e. the visible surface seen from above. A thin part
// (a spatula's blade beside its raised handle) sits where it is, not where the ray through the
// mask centroid meets the plane of the object's top. Without depth: that ray at `height_m`.
Eigen::Vector2d FootprintCentre(const Scene& s, const cv::Mat& mask, double height_m) {
  if (!s.depth.empty() && s.depth.type() == CV_32FC1 && s.depth.size() == mask.size()) {
    Eigen::Vector2d sum = Eigen::Vector2d::Zero();
    int n = 0;
    for (int r = 0; r < mask.rows; ++r) {
      const uint8_t* m = mask.ptr<uint8_t>(r);
      const float* d = s.depth.ptr<float>(r);
      for (int c = 0; c < mask.cols; ++c) {
        if (m[c] == 0 || !std::isfinite(d[c]) || d[c] <= 0.0f) continue;
        const Eigen::Vector3d p_B =
            s.camera.X_BC *
            PixelToCamera(s.camera.intrinsics, Eigen::Vector2d(c + 0.5, r + 0.5), d[c]);
        sum += p_B.head<2>();
        ++n;
      }
    }
    if (n > 0) return sum / n;
  }
  return OnTable(s, MaskPose(mask).centroid_px, height_m);
}

double MatchCost(const ObjectInstance& b, const Scene& before, const ObjectInstance& a,
                 const Scene& after) {
  double cost = 0.0;
  // Class.
  if (b.best_class != ObjectClass::kUnknown && a.best_class != ObjectClass::kUnknown &&
      a.best_class != b.best_class) {
    cost += 0.8;
  }
  // Appearance: dominant colour and apparent size.
  if (!b.dominant_colours_rgb.empty() && !a.dominant_colours_rgb.empty()) {
    const cv::Vec3b& cb = b.dominant_colours_rgb[0];
    const cv::Vec3b& ca = a.dominant_colours_rgb[0];
    const double d = std::sqrt(std::pow(cb[0] - ca[0], 2) + std::pow(cb[1] - ca[1], 2) +
                               std::pow(cb[2] - ca[2], 2));
    cost += 1.5 * d / 441.7;
  }
  const double ab = std::max(1.0, cv::countNonZero(b.mask) * 1.0);
  const double aa = std::max(1.0, cv::countNonZero(a.mask) * 1.0);
  cost += 0.4 * std::abs(std::log(aa / ab));
  // Position: weak (a placed object travels far), capped.
  const Eigen::Vector2d pb = OnTable(before, MaskPose(b.mask).centroid_px, b.height_m);
  const Eigen::Vector2d pa = OnTable(after, MaskPose(a.mask).centroid_px, a.height_m);
  cost += 0.3 * std::min(1.0, (pa - pb).norm() / 0.5);
  return cost;
}

const Zone* FindZone(const std::vector<Zone>& zones, const std::string& name, Category cat) {
  for (const Zone& z : zones) {
    if (!name.empty() && z.name == name) return &z;
  }
  for (const Zone& z : zones) {
    if (z.category == cat && cat != Category::kUnknown) return &z;
  }
  return nullptr;
}

bool InZone(const Zone& z, const Eigen::Vector2d& p_B) {
  const Eigen::Vector2d d = p_B - z.center_B;
  const double c = std::cos(z.yaw_rad), s = std::sin(z.yaw_rad);
  const Eigen::Vector2d local(c * d.x() + s * d.y(), -s * d.x() + c * d.y());
  return std::abs(local.x()) <= 0.5 * z.size_m.x() && std::abs(local.y()) <= 0.5 * z.size_m.y();
}

// The zone rectangle (table plane) rasterised in the image.
cv::Mat ZoneMask(const Scene& s, const Zone& z) {
  const PinholeIntrinsics& k = s.camera.intrinsics;
  cv::Mat m = cv::Mat::zeros(k.height_px, k.width_px, CV_8UC1);
  const Eigen::Isometry3d X_CB = s.camera.X_BC.inverse();
  const double c = std::cos(z.yaw_rad), sn = std::sin(z.yaw_rad);
  std::vector<cv::Point> poly;
  for (const auto& [sx, sy] : {std::pair{-1, -1}, {1, -1}, {1, 1}, {-1, 1}}) {
    const double lx = 0.5 * sx * z.size_m.x(), ly = 0.5 * sy * z.size_m.y();
    const Eigen::Vector3d p_B(z.center_B.x() + c * lx - sn * ly, z.center_B.y() + sn * lx + c * ly,
                              0.0);
    const auto uv = ProjectToPixel(k, X_CB * p_B);
    if (!uv) return m;
    poly.emplace_back(static_cast<int>(std::lround(uv->x() - 0.5)),
                      static_cast<int>(std::lround(uv->y() - 0.5)));
  }
  cv::fillConvexPoly(m, poly, cv::Scalar(255));
  return m;
}

}  // namespace

int MatchTarget(const Scene& before, const ObjectInstance& target, const Scene& after,
                double max_cost, double* cost_out) {
  // Greedy one-to-one assignment over all before x after pairs, cheapest first.
  struct Pair {
    double cost;
    size_t b, a;
  };
  std::vector<Pair> pairs;
  for (size_t b = 0; b < before.objects.size(); ++b) {
    for (size_t a = 0; a < after.objects.size(); ++a) {
      pairs.push_back({MatchCost(before.objects[b], before, after.objects[a], after), b, a});
    }
  }
  std::stable_sort(pairs.begin(), pairs.end(),
                   [](const Pair& x, const Pair& y) { return x.cost < y.cost; });
  std::vector<bool> used_b(before.objects.size()), used_a(after.objects.size());
  for (const Pair& p : pairs) {
    if (p.cost > max_cost) break;
    if (used_b[p.b] || used_a[p.a]) continue;
    used_b[p.b] = used_a[p.a] = true;
    if (&before.objects[p.b] == &target) {
      if (cost_out) *cost_out = p.cost;
      return static_cast<int>(p.a);
    }
  }
  return -1;
}

namespace {

// Checks the input's invariants; returns the target (decision.target_id) in the before scene.
absl::StatusOr<const ObjectInstance*> FindCheckedTarget(const JudgeInput& in) {
  if (in.before == nullptr) return absl::InvalidArgumentError("before scene is null");
  if (in.after == nullptr) return absl::InvalidArgumentError("after scene is null");
  const Scene& before = *in.before;
  const Scene& after = *in.after;
  if (!SameCamera(before.camera, after.camera)) {
    return absl::InvalidArgumentError(
        "after.camera differs from before.camera: both observations must share one camera");
  }
  if (before.objects.empty()) {
    return absl::InvalidArgumentError(
        "before.objects is empty: the scene the decision was reasoned on must hold its target");
  }
  if (auto s = CheckMasks(before, "before"); !s.ok()) return s;
  if (auto s = CheckMasks(after, "after"); !s.ok()) return s;
  const ObjectInstance* target = nullptr;
  for (const ObjectInstance& o : before.objects) {
    if (o.id == in.decision.target_id) target = &o;
  }
  if (target == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("decision.target_id ", in.decision.target_id, " is not in the before scene"));
  }
  if (cv::countNonZero(target->mask) == 0) {
    return absl::InvalidArgumentError("decision.target_id names an object with an empty mask");
  }
  return target;
}

// What the judger knows about the target once it has been found after the attempt.
struct TargetMotion {
  const ObjectInstance* before = nullptr;
  Pose2 pose_before;             // mask pose in the before image
  Eigen::Vector2d com_before_B;  // footprint centre before, base x, y
  const char* class_name = "";
  const std::vector<Zone>* zones =
      nullptr;  // the request's, else the after, else the before scene's
  const Zone* expected_zone = nullptr;
};

// The correction for a target left on the table outside its zone (toward the centre of
// mass, bounded; against the rotation; wider if the jaws closed on nothing), and its text.
std::string CorrectGrasp(const JudgeInput& in, const JudgerConfig& cfg, const TargetMotion& t,
                         const Eigen::Vector2d& grasp_B, bool missed, bool slipped,
                         JudgeEvidence& ev, GraspCorrection& c) {
  std::string fix;
  const Eigen::Vector2d to_com_px = t.pose_before.centroid_px - in.decision.grasp.center_px();
  // A slip is a torque about the grip the squeeze could not hold: any offset from the centre
  // of mass is worth removing (kCentredM is for grasps that held).
  const double centred_m = slipped ? 1e-4 : kCentredM;
  if (ev.contact_offset_m > centred_m) {
    const double step = std::min(ev.contact_offset_m, cfg.max_shift_m);
    c.shift_px = to_com_px * (step / ev.contact_offset_m);
    c.shift_m = (t.com_before_B - grasp_B) * (step / ev.contact_offset_m);
    fix = absl::StrFormat("shift %.1f cm toward it", 100 * step);
  }
  if (std::abs(ev.rotation_rad) > cfg.still_angle_rad) {
    c.rotate_rad = std::clamp(-ev.rotation_rad, -cfg.max_rotate_rad, cfg.max_rotate_rad);
    absl::StrAppend(&fix, fix.empty() ? "" : ", ",
                    absl::StrFormat("rotate the jaws %.0f deg", c.rotate_rad * kRadToDeg));
  }
  if (missed) {
    c.width_change_m = cfg.widen_step_m;
    absl::StrAppend(&fix, fix.empty() ? "" : ", ",
                    absl::StrFormat("open %.1f cm wider", 100 * c.width_change_m));
  }
  if (fix.empty()) {
    // Centred, unmoved and not missed: try another orientation.
    c.rotate_rad = std::min(cfg.max_rotate_rad, 30.0 / kRadToDeg);
    fix = absl::StrFormat("rotate the jaws %.0f deg", c.rotate_rad * kRadToDeg);
  }
  return fix;
}

// ADJUSTMENT_NEEDED for a target still on the table but not placed: diagnoses from its
// motion relative to the jaw axis and the contact offset; says what happened, why, and the fix.
Judgement DiagnoseAdjustment(const JudgeInput& in, const JudgerConfig& cfg, const TargetMotion& t,
                             JudgeEvidence& ev) {
  Judgement j;
  j.verdict = Verdict::kAdjustmentNeeded;
  const ImageGrasp& g = in.decision.grasp;
  const double height_m = t.before->height_m;
  const Eigen::Vector2d p1_B = OnTable(*in.before, g.p1_px, height_m);
  const Eigen::Vector2d p2_B = OnTable(*in.before, g.p2_px, height_m);
  Eigen::Vector2d jaw = p2_B - p1_B;
  jaw = jaw.norm() > 1e-9 ? jaw.normalized() : Eigen::Vector2d(1, 0);
  ev.along_jaw_m = ev.displacement_m.dot(jaw);
  ev.across_jaw_m = ev.displacement_m.x() * jaw.y() - ev.displacement_m.y() * jaw.x();
  const Eigen::Vector2d grasp_B = 0.5 * (p1_B + p2_B);
  ev.contact_offset_m = (grasp_B - t.com_before_B).norm();
  const bool moved = ev.displacement_m.norm() > cfg.still_distance_m ||
                     std::abs(ev.rotation_rad) > cfg.still_angle_rad;
  // The controller's outcome outranks the opening (a narrow object's grip may look closed).
  const bool missed =
      in.execution_outcome == ExecutionOutcome::kClosedOnNothing ||
      (std::isfinite(in.final_opening_m) && in.final_opening_m <= cfg.closed_opening_m &&
       in.execution_outcome != ExecutionOutcome::kSlippedInLift &&
       in.execution_outcome != ExecutionOutcome::kSlippedInTransport);
  const bool slipped = in.execution_outcome == ExecutionOutcome::kSlippedInLift ||
                       in.execution_outcome == ExecutionOutcome::kSlippedInTransport;
  const std::string fix = CorrectGrasp(in, cfg, t, grasp_B, missed, slipped, ev, j.correction);

  const char* name = t.class_name;
  const Zone* expected = t.expected_zone;
  std::string what;
  if (!ev.zone_found.empty() && (expected == nullptr || ev.zone_found != expected->name)) {
    what = absl::StrFormat("the %s landed in the %s zone, not the %s zone", name, ev.zone_found,
                           expected ? expected->name : "expected");
  } else if (moved) {
    what = absl::StrFormat(
        "the %s moved %.1f cm along the jaw axis and %.1f cm across it and rotated %.0f deg", name,
        100 * std::abs(ev.along_jaw_m), 100 * std::abs(ev.across_jaw_m),
        std::abs(ev.rotation_rad) * kRadToDeg);
  } else {
    what = absl::StrFormat("the %s did not move (%.1f cm, %.0f deg)", name,
                           100 * ev.displacement_m.norm(), std::abs(ev.rotation_rad) * kRadToDeg);
  }
  std::string why;
  if (missed) {
    why = std::isfinite(in.final_opening_m)
              ? absl::StrFormat("the jaws closed to %.1f cm, on nothing", 100 * in.final_opening_m)
              : std::string("the jaws closed on nothing");
  } else if (slipped) {
    why = absl::StrFormat(
        "it slipped out of the jaws during %s",
        in.execution_outcome == ExecutionOutcome::kSlippedInLift ? "the lift" : "transport");
  } else if (in.execution_outcome == ExecutionOutcome::kReleaseBlocked) {
    why = "the release was blocked";
  }
  absl::StrAppend(&why, why.empty() ? "" : " and ",
                  ev.contact_offset_m > kCentredM
                      ? absl::StrFormat("the contact was %.1f cm off its centre of mass",
                                        100 * ev.contact_offset_m)
                      : std::string("the contact was on its centre of mass"));
  j.rationale = absl::StrCat(what, ": ", why, "; ", fix);
  return j;
}

// The verdict once the target is matched after the attempt: OBJECT_REMOVED off the table,
// SUCCESS inside its expected zone, else ADJUSTMENT_NEEDED with a correction.
Judgement JudgeMatched(const JudgeInput& in, const JudgerConfig& cfg, const TargetMotion& t,
                       const ObjectInstance& now, JudgeEvidence& ev) {
  const Scene& after = *in.after;
  const Pose2 pa = MaskPose(now.mask);
  const Eigen::Vector2d now_B = FootprintCentre(after, now.mask, now.height_m);
  ev.displacement_m = now_B - t.com_before_B;
  ev.rotation_rad = Fold(pa.axis_rad - t.pose_before.axis_rad);
  Judgement j;
  if (!cfg.table.Contains(now_B)) {  // a NaN centre is off the table too
    j.verdict = Verdict::kObjectRemoved;
    j.rationale = absl::StrFormat("the %s is off the table, at base (%.2f, %.2f) m", t.class_name,
                                  now_B.x(), now_B.y());
    return j;
  }
  for (const Zone& z : *t.zones) {
    if (InZone(z, now_B)) ev.zone_found = z.name;
  }
  const Zone* expected = t.expected_zone;
  if (expected != nullptr) {
    const cv::Mat zm = ZoneMask(after, *expected);
    const double inter = cv::countNonZero(zm & now.mask);
    const double uni = cv::countNonZero(zm | now.mask);
    const double area = std::max(1, cv::countNonZero(now.mask));
    ev.zone_coverage = inter / area;
    j.placement_iou = uni > 0 ? inter / uni : 0.0;
    if (ev.zone_coverage >= cfg.min_zone_coverage && InZone(*expected, now_B)) {
      j.verdict = Verdict::kSuccess;
      j.placed_in_correct_zone = true;
      j.rationale = absl::StrFormat(
          "the %s is in the %s zone: %.0f%% of its footprint inside (IoU %.2f with the zone), "
          "centre at base (%.2f, %.2f) m, %.1f cm from where it was",
          t.class_name, expected->name, 100 * ev.zone_coverage, j.placement_iou, now_B.x(),
          now_B.y(), 100 * ev.displacement_m.norm());
      return j;
    }
  }
  const double placement_iou = j.placement_iou;
  j = DiagnoseAdjustment(in, cfg, t, ev);
  j.placement_iou = placement_iou;
  return j;
}

}  // namespace

std::string ExecutionOutcomeLine(const JudgeInput& in) {
  if (in.execution_outcome == ExecutionOutcome::kUnspecified) return "";
  std::string line =
      absl::StrCat("execution outcome: ", ExecutionOutcomeText(in.execution_outcome));
  if (!in.execution_message.empty()) absl::StrAppend(&line, " (", in.execution_message, ")");
  return line;
}

absl::StatusOr<Judgement> Judge(const JudgeInput& in, const JudgerConfig& cfg,
                                JudgeEvidence* evidence) {
  absl::StatusOr<const ObjectInstance*> target = FindCheckedTarget(in);
  if (!target.ok()) return target.status();
  const Scene& before = *in.before;
  const Scene& after = *in.after;
  TargetMotion t;
  t.zones = !in.zones.empty() ? &in.zones : !after.zones.empty() ? &after.zones : &before.zones;
  t.before = *target;
  t.class_name = ObjectClassName(t.before->best_class);
  t.pose_before = MaskPose(t.before->mask);
  t.com_before_B = FootprintCentre(before, t.before->mask, t.before->height_m);
  const Category expected_cat = in.decision.category != Category::kUnknown
                                    ? in.decision.category
                                    : CategoryOf(t.before->best_class);
  t.expected_zone = FindZone(*t.zones, in.decision.zone, expected_cat);

  JudgeEvidence ev;
  double cost = 0.0;
  const int ai = MatchTarget(before, *t.before, after, cfg.max_match_cost, &cost);
  Judgement j;
  if (ai < 0) {
    // Not visible any more: removed (carried off, fallen, or still in the gripper).
    const bool lost = ObjectLostInMotion(in.execution_outcome);
    const bool holding =
        !lost && std::isfinite(in.final_opening_m) && in.final_opening_m > cfg.closed_opening_m;
    j.verdict = Verdict::kObjectRemoved;
    std::string note;
    if (in.execution_outcome == ExecutionOutcome::kReleaseBlocked) {
      note = "; the release was blocked, so the gripper may still hold it";
    } else if (lost && in.execution_outcome != ExecutionOutcome::kClosedOnNothing) {
      note = "; it slipped out of the jaws on the way";
    } else if (holding) {
      note = absl::StrFormat("; the gripper is still open %.1f cm, so it may hold it",
                             100 * in.final_opening_m);
    }
    j.rationale = absl::StrFormat(
        "the %s (id %d) is no longer visible: no instance after the attempt matches its class, "
        "colour and size%s",
        t.class_name, t.before->id, note);
  } else {
    ev.matched_after_id = after.objects[ai].id;
    ev.match_cost = cost;
    j = JudgeMatched(in, cfg, t, after.objects[ai], ev);
  }
  j.execution_outcome = in.execution_outcome;
  if (in.execution_outcome != ExecutionOutcome::kUnspecified &&
      in.execution_outcome != ExecutionOutcome::kCompleted) {
    j.rationale = absl::StrCat(ExecutionOutcomeLine(in), "; ", j.rationale);
  }
  if (evidence) *evidence = ev;
  return j;
}

}  // namespace clasp::judger
