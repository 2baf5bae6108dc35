// Scene layouts: the generator of seeded collision-free scenes (GenerateLayout, world.h) and
// the footprint boxes it and Reset test with.

#include "services/simulator/scene_layout.h"

#include <algorithm>
#include <numbers>
#include <optional>
#include <random>

#include "absl/strings/str_cat.h"
#include "services/common/status_macros.h"
#include "services/simulator/world.h"

namespace clasp::sim {

FootprintBox FootprintOf(const ObjectModel& m, double x, double y, double yaw, double margin) {
  FootprintBox b;
  b.centre = Eigen::Vector2d(x, y);
  b.R = Eigen::Rotation2Dd(yaw).toRotationMatrix();
  b.half = m.footprint_half_extents_m + Eigen::Vector2d::Constant(margin);
  return b;
}

bool Overlap(const FootprintBox& a, const FootprintBox& b) {
  // Separating axis test over the four box axes.
  const auto ca = a.Corners(), cb = b.Corners();
  for (const FootprintBox* box : {&a, &b}) {
    for (int k = 0; k < 2; ++k) {
      const Eigen::Vector2d axis = box->R.col(k);
      double amin = 1e9, amax = -1e9, bmin = 1e9, bmax = -1e9;
      for (const auto& p : ca) {
        amin = std::min(amin, axis.dot(p));
        amax = std::max(amax, axis.dot(p));
      }
      for (const auto& p : cb) {
        bmin = std::min(bmin, axis.dot(p));
        bmax = std::max(bmax, axis.dot(p));
      }
      if (amax < bmin || bmax < amin) return false;
    }
  }
  return true;
}

bool InsideRect(const FootprintBox& b, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi) {
  for (const auto& c : b.Corners()) {
    if (c.x() < lo.x() || c.y() < lo.y() || c.x() > hi.x() || c.y() > hi.y()) return false;
  }
  return true;
}

namespace {

constexpr double kPi = std::numbers::pi;

// The generator keeps footprints (with their margin) out of the robot's boxes that reach
// down below the object's top: conservative, so generated scenes need no exact check.
bool NearRobot(const ObjectModel& m, const FootprintBox& box) {
  for (const auto& [lo, hi] : RobotBoundsAtSleep()) {
    if (lo.z() > m.height_m + kSpawnMargin_m) continue;
    FootprintBox robot;
    robot.centre = 0.5 * (lo + hi).head<2>();
    robot.R = Eigen::Matrix2d::Identity();
    robot.half = 0.5 * (hi - lo).head<2>();
    if (Overlap(box, robot)) return true;
  }
  return false;
}

absl::StatusOr<std::vector<ObjectClass>> SceneClasses(const ResetRequest& request,
                                                      std::mt19937_64& rng) {
  std::vector<ObjectClass> classes;
  if (!request.class_names.empty()) {
    if (request.class_names.size() > kMaxObjects) {
      return absl::InvalidArgumentError(absl::StrCat("class_names: ", request.class_names.size(),
                                                     " classes, at most ", kMaxObjects));
    }
    for (size_t i = 0; i < request.class_names.size(); ++i) {
      const ObjectClass c = ObjectClassFromName(request.class_names[i]);
      if (c == ObjectClass::kUnknown) {
        return absl::InvalidArgumentError(
            absl::StrCat("class_names[", i, "]: unknown class '", request.class_names[i], "'"));
      }
      classes.push_back(c);
    }
    return classes;
  }
  if (request.num_objects < 0 || request.num_objects > kMaxObjects) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_objects: ", request.num_objects, " outside [0, ", kMaxObjects, "]"));
  }
  int n = request.num_objects;
  if (n == 0) n = std::uniform_int_distribution<int>(1, kMaxObjects)(rng);
  std::vector<int> all(kNumObjectClasses);
  for (int i = 0; i < kNumObjectClasses; ++i) all[i] = i + 1;
  for (int i = 0; i < n; ++i) {
    const int j = std::uniform_int_distribution<int>(i, kNumObjectClasses - 1)(rng);
    std::swap(all[i], all[j]);
    classes.push_back(static_cast<ObjectClass>(all[i]));
  }
  return classes;
}

// One layout attempt's state: the objects (largest first), where each went, and the boxes
// taken so far.
struct LayoutPlan {
  std::vector<ObjectClass> classes;
  std::vector<int> order;  // indices into classes, largest footprint first
  std::vector<std::optional<ObjectSpec>> placed;
  std::vector<FootprintBox> boxes;

  void Clear() {
    boxes.clear();
    std::fill(placed.begin(), placed.end(), std::nullopt);
  }
  // Inside the spawn area up to `area_hi`, clear of the robot and of every box so far.
  bool Fits(const ObjectModel& m, const FootprintBox& box, const TableLayout& t,
            const Eigen::Vector2d& area_hi) const {
    return InsideRect(box, t.spawn_min, area_hi) && !NearRobot(m, box) &&
           std::none_of(boxes.begin(), boxes.end(),
                        [&](const FootprintBox& o) { return Overlap(box, o); });
  }
  void Place(int idx, const FootprintBox& box, double x, double y, double yaw) {
    boxes.push_back(box);
    placed[idx] = ObjectSpec{std::string(ObjectClassName(classes[idx])), x, y, yaw};
  }
};

// Pass 1: uniform rejection sampling with kSpawnMargin_m between footprints; a dead end
// restarts the whole layout. Most scenes come from here. Returns whether every object fits.
bool SampleUniformly(const TableLayout& t, std::mt19937_64& rng, LayoutPlan& plan) {
  std::uniform_real_distribution<double> ux(t.spawn_min.x(), t.spawn_max.x());
  std::uniform_real_distribution<double> uy(t.spawn_min.y(), t.spawn_max.y());
  std::uniform_real_distribution<double> uyaw(-kPi, kPi);
  for (int restart = 0; restart < 50; ++restart) {
    plan.Clear();
    bool complete = true;
    for (int idx : plan.order) {
      const ObjectModel& m = CatalogModel(plan.classes[idx]);
      for (int attempt = 0; attempt < 300 && !plan.placed[idx]; ++attempt) {
        const double x = ux(rng), y = uy(rng), yaw = uyaw(rng);
        const FootprintBox box = FootprintOf(m, x, y, yaw, kSpawnMargin_m);
        if (plan.Fits(m, box, t, t.spawn_max)) plan.Place(idx, box, x, y, yaw);
      }
      if (!plan.placed[idx]) {
        complete = false;
        break;
      }
    }
    if (complete) return true;
  }
  return false;
}

// Denser passes for crowded tables: every candidate of a 4 mm x 15 degree grid over the
// spawn area in a seeded random order, each object (largest first) at the first that fits,
// with the gap between footprints shrinking from kSpawnMargin_m to 3 mm and then 1 mm; the
// last passes also use the reachable strip beyond the spawn area's far edge (to x 0.54 m,
// clear of the zones), and a final packed pass tries the candidates column by column from
// the robot outward (each column in the seeded order), which leaves the least unusable
// space between objects. Returns whether every object fits.
bool PackOnGrid(const TableLayout& t, std::mt19937_64& rng, LayoutPlan& plan) {
  constexpr double kGridStep_m = 0.004;
  constexpr int kGridYaws = 24;
  constexpr double kExtendedSpawnMaxX_m = 0.54;
  Eigen::Vector2d area_max = t.spawn_max;
  area_max.x() = kExtendedSpawnMaxX_m;
  const int nx = static_cast<int>((area_max.x() - t.spawn_min.x()) / kGridStep_m) + 1;
  const int ny = static_cast<int>((t.spawn_max.y() - t.spawn_min.y()) / kGridStep_m) + 1;
  std::vector<int> candidates(static_cast<size_t>(nx) * ny * kGridYaws);
  for (size_t i = 0; i < candidates.size(); ++i) candidates[i] = static_cast<int>(i);
  std::shuffle(candidates.begin(), candidates.end(), rng);
  struct Pass {
    double margin_m;
    bool extended;
    bool packed;
  };
  for (const Pass& pass :
       {Pass{kSpawnMargin_m, false, false}, Pass{0.003, false, false}, Pass{0.001, false, false},
        Pass{0.001, true, false}, Pass{0.001, true, true}}) {
    if (pass.packed) {
      std::stable_sort(candidates.begin(), candidates.end(),
                       [&](int a, int b) { return a / (ny * kGridYaws) < b / (ny * kGridYaws); });
    }
    const Eigen::Vector2d hi = pass.extended ? area_max : t.spawn_max;
    plan.Clear();
    bool complete = true;
    for (int idx : plan.order) {
      const ObjectModel& m = CatalogModel(plan.classes[idx]);
      for (const int c : candidates) {
        // Candidate c is grid cell (column, row) at yaw step c % kGridYaws.
        const int column = c / (ny * kGridYaws);
        const int row = (c / kGridYaws) % ny;
        const double x = t.spawn_min.x() + kGridStep_m * column;
        const double y = t.spawn_min.y() + kGridStep_m * row;
        const double yaw = -kPi + 2.0 * kPi * (c % kGridYaws) / kGridYaws;
        const FootprintBox box = FootprintOf(m, x, y, yaw, pass.margin_m);
        if (!plan.Fits(m, box, t, hi)) continue;
        plan.Place(idx, box, x, y, yaw);
        break;
      }
      if (!plan.placed[idx]) {
        complete = false;
        break;
      }
    }
    if (complete) return true;
  }
  return false;
}

}  // namespace

absl::StatusOr<std::vector<ObjectSpec>> GenerateLayout(const ResetRequest& request) {
  std::mt19937_64 rng(request.seed);
  LayoutPlan plan;
  ASSIGN_OR_RETURN(plan.classes, SceneClasses(request, rng));
  const std::vector<ObjectClass>& classes = plan.classes;
  // Largest objects first so they find room.
  plan.order.resize(classes.size());
  for (size_t i = 0; i < plan.order.size(); ++i) plan.order[i] = static_cast<int>(i);
  std::stable_sort(plan.order.begin(), plan.order.end(), [&](int a, int b) {
    return CatalogModel(classes[a]).footprint_half_extents_m.norm() >
           CatalogModel(classes[b]).footprint_half_extents_m.norm();
  });
  plan.placed.resize(classes.size());
  const TableLayout& t = DefaultTableLayout();
  if (!SampleUniformly(t, rng, plan) && !PackOnGrid(t, rng, plan)) {
    return absl::ResourceExhaustedError(absl::StrCat("seed ", request.seed,
                                                     ": no collision-free layout found for ",
                                                     classes.size(), " objects"));
  }
  std::vector<ObjectSpec> specs;
  for (const auto& p : plan.placed) specs.push_back(*p);
  return specs;
}

}  // namespace clasp::sim
