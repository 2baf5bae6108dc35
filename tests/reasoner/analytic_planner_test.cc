#include "services/reasoner/analytic_planner.h"

#include <cmath>
#include <numbers>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "services/reasoner/constraint_predicates.h"
#include "tests/reasoner/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::reasoner {
namespace {

using ::clasp::testing::Footprint;
using ::clasp::testing::SceneBuilder;
using ::clasp::testing::StatusIs;
using ::clasp::testing::SyntheticObject;
using ::testing::HasSubstr;
constexpr double kPi = std::numbers::pi;

absl::StatusOr<GraspDecision> Plan(const Scene& scene, int id, const ReasonerConfig& config = {},
                                   const PlanRequest& request = {}) {
  auto view = BuildTargetView(scene, id);
  if (!view.ok()) return view.status();
  return PlanAnalytic(*view, config, request);
}

SyntheticObject Obj(ObjectClass cls, Footprint local, Eigen::Vector2d c, double yaw, double h) {
  SyntheticObject o;
  o.cls = cls;
  o.footprint_B = ::clasp::testing::Transform(local, c, yaw);
  o.height_m = h;
  return o;
}

// A random object: rectangle, ellipse, L or T, sized so that most have a graspable part.
SyntheticObject RandomObject(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Eigen::Vector2d c(0.17 + 0.30 * u(rng), -0.19 + 0.38 * u(rng));
  const double yaw = kPi * (2 * u(rng) - 1);
  const double h = 0.015 + 0.05 * u(rng);
  switch (rng() % 4) {
    case 0:
      return Obj(ObjectClass::kCuboid,
                 testing::RectangleFootprint(0.03 + 0.09 * u(rng), 0.018 + 0.03 * u(rng)), c, yaw,
                 h);
    case 1:
      return Obj(ObjectClass::kBanana,
                 testing::EllipseFootprint(0.03 + 0.12 * u(rng), 0.02 + 0.03 * u(rng)), c, yaw, h);
    case 2:
      return Obj(
          ObjectClass::kLego,
          testing::LFootprint(0.06 + 0.05 * u(rng), 0.04 + 0.04 * u(rng), 0.018 + 0.015 * u(rng)),
          c, yaw, h);
    default:
      return Obj(ObjectClass::kHammer,
                 testing::TFootprint(0.08 + 0.08 * u(rng), 0.018 + 0.012 * u(rng),
                                     0.06 + 0.04 * u(rng), 0.02 + 0.015 * u(rng)),
                 c, yaw, h);
  }
}

// Random cluttered scene: 1-4 objects whose masks are at least 2 px apart.
Scene RandomScene(std::mt19937& rng, int size_px = 256) {
  SceneBuilder b(testing::TopDownCamera(size_px));
  std::vector<cv::Mat> masks;
  const int n = 1 + static_cast<int>(rng() % 4);
  for (int tries = 0; static_cast<int>(masks.size()) < n && tries < 40; ++tries) {
    const SyntheticObject o = RandomObject(rng);
    cv::Mat m = b.Rasterise(o);
    cv::Mat grown;
    cv::dilate(m, grown, cv::Mat(), cv::Point(-1, -1), 2);
    bool overlap = false;
    for (const cv::Mat& other : masks) overlap = overlap || cv::countNonZero(grown & other) > 0;
    if (overlap) continue;
    masks.push_back(m);
    b.Add(o);
  }
  return b.Build();
}

// Base-frame point of pixel (u, v) on the plane z = h, for the independent checks.
Eigen::Vector3d OnPlane(const Scene& s, const Eigen::Vector2d& uv, double h) {
  return *PixelRayToBasePlane(s.camera, uv, h);
}

// Independent re-check of the predicates with the ground truth of the synthetic scene (not the
// planner's own TargetView): returns the first failure or "".
std::string IndependentCheck(const Scene& s, const GraspDecision& d, const ReasonerConfig& cfg) {
  const ObjectInstance& t = s.objects[d.target_id - 1];
  const int W = s.camera.intrinsics.width_px, H = s.camera.intrinsics.height_px;
  const auto in_image = [&](const Eigen::Vector2d& p) {
    return p.x() >= 0 && p.y() >= 0 && p.x() < W && p.y() < H;
  };
  const auto mask_at = [&](const cv::Mat& m, const Eigen::Vector2d& p) {
    return in_image(p) && m.at<uint8_t>(static_cast<int>(p.y()), static_cast<int>(p.x())) != 0;
  };
  if (!in_image(d.grasp.p1_px) || !in_image(d.grasp.p2_px)) return "off image";
  if (!mask_at(t.mask, d.grasp.center_px())) return "centre outside mask";
  // Each contact: inside the mask with an outside pixel within 3 px along the closing line.
  const Eigen::Vector2d dir = (d.grasp.p2_px - d.grasp.p1_px).normalized();
  for (const auto& [p, out] : {std::pair{d.grasp.p1_px, Eigen::Vector2d(-dir)},
                               std::pair{d.grasp.p2_px, Eigen::Vector2d(dir)}}) {
    bool found_outside = false;
    for (double s2 = 0.5; s2 <= 3.0; s2 += 0.5) found_outside |= !mask_at(t.mask, p + s2 * out);
    if (!found_outside) return "contact not on the boundary";
  }
  // Width measured on the top plane in metres.
  const double h = t.height_m;
  const double w = (OnPlane(s, d.grasp.p1_px, h) - OnPlane(s, d.grasp.p2_px, h)).norm();
  const double px_m = (OnPlane(s, d.grasp.center_px(), h) -
                       OnPlane(s, d.grasp.center_px() + Eigen::Vector2d(1, 0), h))
                          .norm();
  if (w + px_m < cfg.gripper.min_object_width_m - 1e-3 ||
      w > cfg.gripper.max_object_width_m + 1e-3) {
    return "width " + std::to_string(w);
  }
  if (std::abs(d.width_m - w) > 0.35 * w + px_m) return "reported width inconsistent";
  // Finger footprints (rasterised rectangles) must not cover other objects' pixels.
  cv::Mat others = cv::Mat::zeros(H, W, CV_8UC1);
  for (const ObjectInstance& o : s.objects) {
    if (o.id != t.id) others |= o.mask;
  }
  // The pads come down fully open and close onto the contacts: free from each contact out to
  // the open pad's outer face.
  const double reach =
      (0.5 * cfg.gripper.max_opening_m + cfg.gripper.finger_thickness_m - 0.5 * w) / px_m;
  const double half = 0.5 * cfg.gripper.finger_width_m / px_m;
  const Eigen::Vector2d across(-dir.y(), dir.x());
  for (const auto& [p, out] : {std::pair{d.grasp.p1_px, Eigen::Vector2d(-dir)},
                               std::pair{d.grasp.p2_px, Eigen::Vector2d(dir)}}) {
    std::vector<cv::Point> poly;
    const std::vector<Eigen::Vector2d> corners = {
        p + 1.5 * out - half * across, p + (reach - 0.5) * out - half * across,
        p + (reach - 0.5) * out + half * across, p + 1.5 * out + half * across};
    for (const Eigen::Vector2d& q : corners) {
      poly.emplace_back(static_cast<int>(q.x()), static_cast<int>(q.y()));
    }
    cv::Mat fp = cv::Mat::zeros(H, W, CV_8UC1);
    cv::fillConvexPoly(fp, poly, cv::Scalar(255));
    const int area = std::max(1, cv::countNonZero(fp));
    if (cv::countNonZero(fp & others) > 1) {  // one pixel of rasterisation slack
      return "finger footprint hits a neighbour: " + std::to_string(cv::countNonZero(fp & others)) +
             "/" + std::to_string(area);
    }
  }
  // Workspace.
  const Eigen::Vector3d c0 = OnPlane(s, d.grasp.center_px(), 0.0);
  const double r = std::hypot(c0.x(), c0.y());
  if (r < cfg.workspace.min_radius_m || r > cfg.workspace.max_radius_m) return "out of reach";
  return "";
}

TEST(AnalyticPlanner, EveryDecisionSatisfiesEveryPredicateOnRandomScenes) {
  // One OpenCV thread: the test measures the planner, not the thread pool on a shared machine.
  cv::setNumThreads(1);
  std::mt19937 rng(20261213);
  const ReasonerConfig cfg;
  constexpr int kScenes = 1000;
  int decided = 0, infeasible = 0;
  for (int i = 0; i < kScenes; ++i) {
    const Scene s = RandomScene(rng);
    const int id = 1 + static_cast<int>(rng() % s.objects.size());
    auto view = BuildTargetView(s, id);
    ASSERT_TRUE(view.ok()) << view.status();
    auto d = PlanAnalytic(*view, cfg, {});
    if (!d.ok()) {
      ASSERT_THAT(d,
                  StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("no feasible grasp")));
      ++infeasible;
      continue;
    }
    ++decided;
    ASSERT_TRUE(CheckDecision(*view, *d, cfg).empty())
        << "scene " << i << ": " << DescribeViolations(CheckDecision(*view, *d, cfg));
    ASSERT_EQ(IndependentCheck(s, *d, cfg), "") << "scene " << i << " " << d->rationale;
    for (const ImageGrasp& alt : d->alternatives) {
      GraspDecision a = *d;
      a.grasp = alt;
      a.width_m = MeasuredWidthM(*view, alt);
      ASSERT_TRUE(CheckDecision(*view, a, cfg).empty()) << "alternative in scene " << i;
    }
    EXPECT_EQ(d->source, DecisionSource::kAnalytic);
    EXPECT_GE(d->score, 0.0);
    EXPECT_LE(d->score, 1.0);
    EXPECT_FALSE(d->rationale.empty());
  }
  RecordProperty("decided", decided);
  RecordProperty("infeasible", infeasible);
  std::printf("random scenes: %d decided, %d without a feasible grasp\n", decided, infeasible);
  // The shapes are sized so that nearly all have a graspable part.
  EXPECT_GT(decided, kScenes * 85 / 100);
}

TEST(AnalyticPlanner, WorksAtTheObservationCameraResolution) {
  // The paper's observation camera is 128x128: about 4.5 mm per pixel here.
  cv::setNumThreads(1);
  std::mt19937 rng(128);
  const ReasonerConfig cfg;
  int decided = 0;
  constexpr int kScenes = 300;
  for (int i = 0; i < kScenes; ++i) {
    const Scene s = RandomScene(rng, 128);
    auto view = BuildTargetView(s, 1);
    ASSERT_TRUE(view.ok()) << view.status();
    auto d = PlanAnalytic(*view, cfg, {});
    if (!d.ok()) continue;
    ++decided;
    ASSERT_TRUE(CheckDecision(*view, *d, cfg).empty()) << "scene " << i;
    ASSERT_EQ(IndependentCheck(s, *d, cfg), "") << "scene " << i << " " << d->rationale;
  }
  std::printf("128x128 scenes: %d of %d decided\n", decided, kScenes);
  EXPECT_GT(decided, kScenes * 80 / 100);
}

TEST(AnalyticPlanner, IsDeterministic) {
  std::mt19937 rng(7);
  for (int i = 0; i < 20; ++i) {
    const Scene s = RandomScene(rng);
    auto a = Plan(s, 1);
    auto b = Plan(s, 1);
    ASSERT_EQ(a.ok(), b.ok());
    if (!a.ok()) continue;
    EXPECT_EQ(a->grasp.p1_px, b->grasp.p1_px);
    EXPECT_EQ(a->grasp.p2_px, b->grasp.p2_px);
    EXPECT_EQ(a->energy, b->energy);
    EXPECT_EQ(a->rationale, b->rationale);
  }
}

TEST(AnalyticPlanner, HammerIsGraspedOnTheHandleNearTheHead) {
  for (const double yaw : {0.0, 0.7, -1.2, 2.5}) {
    SceneBuilder b;
    // Handle 0.14 m x 0.022 m along the local +x, head 0.08 m x 0.028 m at its end.
    const Eigen::Vector2d c(0.25, 0.02);
    b.Add(Obj(ObjectClass::kHammer, testing::TFootprint(0.14, 0.022, 0.08, 0.028), c, yaw, 0.03));
    const Scene s = b.Build();
    auto d = Plan(s, 1);
    ASSERT_TRUE(d.ok()) << d.status();
    // The grasp centre in the hammer's local frame (x along the handle from its free end).
    const Eigen::Vector3d p = OnPlane(s, d->grasp.center_px(), 0.03);
    const Eigen::Vector2d rel(p.x() - c.x(), p.y() - c.y());
    const double x = std::cos(yaw) * rel.x() + std::sin(yaw) * rel.y();
    const double y = -std::sin(yaw) * rel.x() + std::cos(yaw) * rel.y();
    EXPECT_LT(x, 0.14) << "on the head, yaw " << yaw << ": " << d->rationale;
    EXPECT_GT(x, 0.14 - 0.06) << "far from the head, yaw " << yaw << ": " << d->rationale;
    EXPECT_LT(std::abs(y), 0.011) << d->rationale;
    // Jaws close across the handle.
    const double handle_dir_img = d->grasp.angle_rad();
    const Eigen::Vector3d q = OnPlane(s, d->grasp.p2_px, 0.03) - OnPlane(s, d->grasp.p1_px, 0.03);
    const double across = std::abs(std::cos(yaw) * q.x() + std::sin(yaw) * q.y()) / q.norm();
    EXPECT_LT(across, std::sin(20 * kPi / 180)) << handle_dir_img;
    EXPECT_THAT(d->rationale, HasSubstr("handle near the head"));
  }
}

TEST(AnalyticPlanner, ElongatedBlocksAreGraspedAcrossTheNarrowSide) {
  for (const double yaw : {0.0, 0.4, 1.1, -0.8, kPi / 2}) {
    SceneBuilder b;
    b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.10, 0.03), {0.3, -0.05}, yaw,
              0.03));
    const Scene s = b.Build();
    auto d = Plan(s, 1);
    ASSERT_TRUE(d.ok()) << d.status();
    const Eigen::Vector3d q = OnPlane(s, d->grasp.p2_px, 0.03) - OnPlane(s, d->grasp.p1_px, 0.03);
    const double along = std::abs(std::cos(yaw) * q.x() + std::sin(yaw) * q.y()) / q.norm();
    EXPECT_LT(along, std::sin(15 * kPi / 180)) << "yaw " << yaw << ": " << d->rationale;
    EXPECT_NEAR(d->width_m, 0.03, 0.006);
    EXPECT_EQ(d->category, Category::kBlocks);
    EXPECT_EQ(d->zone, "blocks");
  }
}

TEST(AnalyticPlanner, BananaIsGraspedInTheMiddle) {
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kBanana, testing::EllipseFootprint(0.16, 0.035), {0.32, 0.05}, 0.3, 0.03));
  const Scene s = b.Build();
  auto d = Plan(s, 1);
  ASSERT_TRUE(d.ok()) << d.status();
  const Eigen::Vector3d p = OnPlane(s, d->grasp.center_px(), 0.03);
  EXPECT_LT(std::hypot(p.x() - 0.32, p.y() - 0.05), 0.015) << d->rationale;
  EXPECT_EQ(d->zone, "toys");
}

TEST(AnalyticPlanner, TooWideObjectHasNoFeasibleGrasp) {
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.09, 0.08), {0.3, 0.0}, 0.2, 0.03));
  EXPECT_THAT(Plan(b.Build(), 1),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("no feasible grasp")));
}

TEST(AnalyticPlanner, NeighbourBlocksTheFingersOnOneSide) {
  // A block with a second block 1 cm beside its long side: a grasp across the narrow side would
  // put a finger on the neighbour, so the reasoner must close along the long axis... which is too
  // wide, or find the clear free end. Either way no finger may touch the neighbour.
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.05, 0.03), {0.3, 0.0}, 0.0, 0.03));
  b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.05, 0.03), {0.3, 0.04}, 0.0, 0.03));
  const Scene s = b.Build();
  const ReasonerConfig cfg;
  auto d = Plan(s, 1, cfg);
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(IndependentCheck(s, *d, cfg), "");
  // The jaws close along base x (the clear direction), not along y toward the neighbour.
  const Eigen::Vector3d q = OnPlane(s, d->grasp.p2_px, 0.03) - OnPlane(s, d->grasp.p1_px, 0.03);
  EXPECT_GT(std::abs(q.x()) / q.norm(), std::cos(20 * kPi / 180)) << d->rationale;
}

TEST(AnalyticPlanner, StreamsEveryScoredCandidateAndCanBeCancelled) {
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.06, 0.03), {0.3, 0.0}, 0.3, 0.03));
  const Scene s = b.Build();
  auto view = BuildTargetView(s, 1);
  ASSERT_TRUE(view.ok());
  int seen = 0;
  double best = 1e9;
  PlanRequest req;
  req.on_candidate = [&](const ScoredCandidate& c) {
    ++seen;
    best = std::min(best, c.terms.total);
    EXPECT_GE(c.terms.geo, 0.0);
    EXPECT_LE(c.terms.geo, 1.0);
    return true;
  };
  auto d = PlanAnalytic(*view, ReasonerConfig{}, req);
  ASSERT_TRUE(d.ok());
  EXPECT_GT(seen, 20);
  EXPECT_DOUBLE_EQ(d->energy, best);
  req.on_candidate = [&](const ScoredCandidate&) { return false; };
  EXPECT_THAT(PlanAnalytic(*view, ReasonerConfig{}, req),
              StatusIs(absl::StatusCode::kCancelled, HasSubstr("cancelled")));
  PlanRequest late;
  late.deadline = absl::Now() - absl::Seconds(1);
  EXPECT_THAT(PlanAnalytic(*view, ReasonerConfig{}, late),
              StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("deadline")));
}

TEST(ConstraintPredicates, FlagEachViolation) {
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.06, 0.03), {0.3, 0.0}, 0.0, 0.03));
  b.AddZone(Category::kBlocks, {0.1, 0.3}, {0.1, 0.1});
  const Scene s = b.Build();
  auto view = BuildTargetView(s, 1);
  ASSERT_TRUE(view.ok());
  const ReasonerConfig cfg;
  auto good = PlanAnalytic(*view, cfg, {});
  ASSERT_TRUE(good.ok()) << good.status();
  EXPECT_TRUE(CheckDecision(*view, *good, cfg).empty());
  const auto has = [&](const GraspDecision& d, Predicate p) {
    for (const Violation& v : CheckDecision(*view, d, cfg)) {
      if (v.predicate == p) return true;
    }
    return false;
  };
  GraspDecision d = *good;
  d.grasp.p1_px = Eigen::Vector2d(-5, 10);
  EXPECT_TRUE(has(d, Predicate::kInImage));
  d = *good;
  d.grasp.p1_px += Eigen::Vector2d(60, 60);
  d.grasp.p2_px += Eigen::Vector2d(60, 60);
  EXPECT_TRUE(has(d, Predicate::kCenterInMask));
  d = *good;
  const Eigen::Vector2d c = d.grasp.center_px();
  d.grasp.p1_px = c + 0.3 * (d.grasp.p1_px - c);
  d.grasp.p2_px = c + 0.3 * (d.grasp.p2_px - c);
  EXPECT_TRUE(has(d, Predicate::kContactsOnBoundary));
  d = *good;
  d.width_m = 0.09;
  EXPECT_TRUE(has(d, Predicate::kWidthFeasible));
  d = *good;
  d.zone = "kitchen";
  EXPECT_TRUE(has(d, Predicate::kZone));
  d = *good;
  d.target_id = 9;
  EXPECT_TRUE(has(d, Predicate::kTarget));
  ReasonerConfig tight = cfg;
  tight.workspace.max_radius_m = 0.2;
  EXPECT_FALSE(CheckDecision(*view, *good, tight).empty());
  EXPECT_THAT(DescribeViolations(CheckDecision(*view, *good, tight)), HasSubstr("in_workspace"));
}

TEST(TargetView, ValidatesTheScene) {
  Scene empty;
  empty.camera = testing::TopDownCamera();
  EXPECT_THAT(BuildTargetView(empty, 1),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scene.objects")));
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.06, 0.03), {0.3, 0.0}, 0.0, 0.03));
  Scene s = b.Build();
  EXPECT_THAT(BuildTargetView(s, 4),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("target_id 4")));
  s.objects[0].mask = cv::Mat::zeros(10, 10, CV_8UC1);
  EXPECT_THAT(BuildTargetView(s, 1),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scene.objects[0].mask")));
}

TEST(HeuristicCorrection, ShiftsTowardTheCentreOfMassAndAvoidsTheFailedGrasp) {
  SceneBuilder b;
  b.Add(Obj(ObjectClass::kBanana, testing::EllipseFootprint(0.16, 0.035), {0.3, 0.0}, 0.0, 0.03));
  const Scene s = b.Build();
  auto view = BuildTargetView(s, 1);
  ASSERT_TRUE(view.ok());
  const ReasonerConfig cfg;
  // A failed grasp 4 cm off the middle along the banana.
  const Eigen::Vector2d com = view->frame.centroid_px;
  const double off_px = 0.04 / view->metres_per_px;
  PlanRequest near;
  PoseBias want;
  want.center_px = com + off_px * view->frame.axis();
  want.angle_rad = FoldAngle(view->frame.axis_rad + kPi / 2);
  near.bias = want;
  auto failed = PlanAnalytic(*view, cfg, near);
  ASSERT_TRUE(failed.ok()) << failed.status();
  const double failed_off = (failed->grasp.center_px() - com).norm() * view->metres_per_px;
  ASSERT_GT(failed_off, 0.03);

  // The judger's correction: 1.5 cm toward the centre of mass.
  Judgement j;
  j.verdict = Verdict::kAdjustmentNeeded;
  const Eigen::Vector2d toward = (com - failed->grasp.center_px()).normalized();
  j.correction.shift_px = toward * 0.015 / view->metres_per_px;
  j.rationale = "slipped: contact off the centre of mass";
  FeedbackMemory memory;
  ASSERT_TRUE(memory.Record(s, *failed, j).ok());
  ASSERT_EQ(memory.AttemptsFor(*view).size(), 1u);
  const PoseBias corrected = CorrectedPose(*memory.AttemptsFor(*view)[0], *view, cfg.heuristic);
  EXPECT_NEAR((corrected.center_px - failed->grasp.center_px()).norm() * view->metres_per_px, 0.015,
              1e-6);
  PlanRequest next;
  next.bias = corrected;
  for (const ImageGrasp& g : FeedbackMemory::MapInto(*memory.AttemptsFor(*view)[0], *view)) {
    next.forbidden.push_back(g);
  }
  auto d = PlanAnalytic(*view, cfg, next);
  ASSERT_TRUE(d.ok()) << d.status();
  const double new_off = (d->grasp.center_px() - com).norm() * view->metres_per_px;
  EXPECT_LT(new_off, failed_off - 0.008) << d->rationale;
  // Moved toward the centre, not past it.
  EXPECT_GT((d->grasp.center_px() - failed->grasp.center_px()).dot(toward), 0.0);
  // Not a repeat of the failed grasp.
  EXPECT_GT((d->grasp.center_px() - failed->grasp.center_px()).norm() * view->metres_per_px,
            cfg.heuristic.memory_radius_m);
  EXPECT_THAT(d->rationale, HasSubstr("correction"));

  // A huge correction is bounded by max_shift_m.
  FailedAttempt big = *memory.AttemptsFor(*view)[0];
  big.judgement.correction.shift_px = toward * 1.0 / view->metres_per_px;
  big.judgement.correction.rotate_rad = 3.0;
  const PoseBias bounded = CorrectedPose(big, *view, cfg.heuristic);
  EXPECT_NEAR((bounded.center_px - failed->grasp.center_px()).norm() * view->metres_per_px,
              cfg.heuristic.max_shift_m, 1e-6);
  EXPECT_NEAR(UndirectedAngleDiff(bounded.angle_rad, failed->grasp.angle_rad()),
              cfg.heuristic.max_rotate_rad, 1e-6);
}

TEST(FeedbackMemory, RecognisesAFailedGraspAfterTheObjectMoved) {
  const auto scene_at = [](Eigen::Vector2d c, double yaw) {
    SceneBuilder b;
    b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.08, 0.03), c, yaw, 0.03));
    return b.Build();
  };
  const Scene before = scene_at({0.3, 0.0}, 0.0);
  auto d = Plan(before, 1);
  ASSERT_TRUE(d.ok());
  FeedbackMemory memory;
  ASSERT_TRUE(memory.Record(before, *d, Judgement{}).ok());
  GraspDecision wrong;
  wrong.target_id = 5;
  EXPECT_THAT(memory.Record(before, wrong, Judgement{}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("decision.target_id")));
  // The block slid 3 cm and turned 30 degrees: the same grasp in its frame is forbidden.
  const Scene after = scene_at({0.33, 0.02}, 0.5);
  auto view = BuildTargetView(after, 1);
  ASSERT_TRUE(view.ok());
  auto again = PlanAnalytic(*view, ReasonerConfig{}, {});
  ASSERT_TRUE(again.ok());
  PlanRequest req;
  for (const ImageGrasp& g : FeedbackMemory::MapInto(memory.attempts()[0], *view)) {
    req.forbidden.push_back(g);
  }
  bool mapped_near = false;
  for (const ImageGrasp& g : req.forbidden) {
    mapped_near |= (g.center_px() - again->grasp.center_px()).norm() * view->metres_per_px < 0.008;
  }
  EXPECT_TRUE(mapped_near) << "the planner's favourite grasp should be the remembered one";
  auto other = PlanAnalytic(*view, ReasonerConfig{}, req);
  ASSERT_TRUE(other.ok()) << other.status();
  for (const ImageGrasp& g : req.forbidden) {
    const bool same =
        (g.center_px() - other->grasp.center_px()).norm() * view->metres_per_px < 0.008 &&
        UndirectedAngleDiff(g.angle_rad(), other->grasp.angle_rad()) < 0.26;
    EXPECT_FALSE(same);
  }
  EXPECT_THAT(other->rationale, HasSubstr("skipped near failed grasps"));
}

}  // namespace
}  // namespace clasp::reasoner

namespace clasp::reasoner {
namespace {

TEST(HeuristicCorrection, FollowsTheObjectWhenItsFoldedAxisFlips) {
  // The banana lies along base x, i.e. along the image's v axis (axis angle near +-90 deg); it
  // turns by -0.09 rad so the folded principal angle jumps from about +88 to about -87 deg.
  const auto scene_at = [](Eigen::Vector2d c, double yaw) {
    SceneBuilder b;
    b.Add(Obj(ObjectClass::kBanana, testing::EllipseFootprint(0.16, 0.035), c, yaw, 0.03));
    return b.Build();
  };
  const Eigen::Vector2d c0(0.30, 0.0), c1(0.31, 0.01);
  const double yaw0 = 0.03, yaw1 = -0.06;
  const Scene before = scene_at(c0, yaw0);
  const Scene after = scene_at(c1, yaw1);
  const auto px = [](const Scene& s, Eigen::Vector2d p_B) {
    return *ProjectToPixel(s.camera.intrinsics,
                           s.camera.X_BC.inverse() * Eigen::Vector3d(p_B.x(), p_B.y(), 0.03));
  };
  const auto local = [](Eigen::Vector2d c, double yaw, double x, double y) {
    return Eigen::Vector2d(c.x() + std::cos(yaw) * x - std::sin(yaw) * y,
                           c.y() + std::sin(yaw) * x + std::cos(yaw) * y);
  };
  auto vb = BuildTargetView(before, 1);
  auto va = BuildTargetView(after, 1);
  ASSERT_TRUE(vb.ok() && va.ok());
  ASSERT_LT(vb->frame.axis().dot(va->frame.axis()), 0.0) << "the folded axis should flip";
  FailedAttempt a;
  a.decision.target_id = 1;
  a.decision.grasp.p1_px = px(before, local(c0, yaw0, 0.04, -0.017));
  a.decision.grasp.p2_px = px(before, local(c0, yaw0, 0.04, 0.017));
  a.frame = vb->frame;
  a.metres_per_px = vb->metres_per_px;
  // 1.5 cm toward the centre of mass.
  a.judgement.correction.shift_px =
      (px(before, local(c0, yaw0, 0.025, 0.0)) - a.decision.grasp.center_px());
  const PoseBias bias = CorrectedPose(a, *va, HeuristicConfig{});
  const Eigen::Vector2d expected = px(after, local(c1, yaw1, 0.025, 0.0));
  EXPECT_LT((bias.center_px - expected).norm(), 2.5)
      << bias.center_px.transpose() << " vs " << expected.transpose();
}

// The palm (wider than the jaws' pads, a pad length above the fingertips) lands on a neighbour
// that stands taller than the palm's underside, not on one as low as the target (issue 11:
// the arm's wrist met a tall neighbour the finger footprints cleared).
TEST(ConstraintPredicates, PalmFootprintSeesOnlyNeighboursThatReachUpToThePalm) {
  for (const double neighbour_height_m : {0.08, 0.02}) {
    SceneBuilder b;
    b.Add(
        Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.03, 0.03), {0.3, 0.0}, 0.0, 0.02));
    // 5 mm beyond the target's +x edge: 2..4 cm from the grasp centre along base x.
    b.Add(Obj(ObjectClass::kCuboid, testing::RectangleFootprint(0.02, 0.02), {0.33, 0.0}, 0.0,
              neighbour_height_m));
    const Scene s = b.Build();
    auto view = BuildTargetView(s, 1);
    ASSERT_TRUE(view.ok()) << view.status();
    const Eigen::Vector3d p_C = s.camera.X_BC.inverse() * Eigen::Vector3d(0.3, 0.0, 0.02);
    const std::optional<Eigen::Vector2d> centre_px = ProjectToPixel(s.camera.intrinsics, p_C);
    ASSERT_TRUE(centre_px.has_value());
    const GripperConfig gripper;
    // Image v is base -x, u is base -y (TopDownCamera).
    const double along_x = PalmBlockedFraction(*view, *centre_px, {0.0, 1.0}, gripper);
    const double along_y = PalmBlockedFraction(*view, *centre_px, {1.0, 0.0}, gripper);
    // Jaws along x: the palm's 9 cm span covers the neighbour's 2 cm; across y its 3 cm
    // thickness stops 5 mm short of it.
    EXPECT_EQ(along_y, 0.0) << neighbour_height_m;
    if (neighbour_height_m > 0.06) {
      EXPECT_GT(along_x, 0.15) << "the 8 cm neighbour reaches the palm";
      EXPECT_LT(along_x, 0.30);
    } else {
      EXPECT_EQ(along_x, 0.0) << "a 2 cm neighbour stays below the palm";
    }
  }
}

}  // namespace
}  // namespace clasp::reasoner
