// Episode artifacts: the closed loop records each attempt's frames into an ArtifactStore; the
// annotated images and summary are rendered from it; CoordinatorService.GetTaskArtifacts
// serves them over a real localhost server. The stages here draw a real image: a red block on
// a grey table that perception segments by colour, so masks, contacts and annotations are
// measured on pixels, not assumed.

#include <algorithm>
#include <filesystem>
#include <mutex>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/grpc/server.h"
#include "services/coordinator/artifacts.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/task_manager.h"
#include "tests/status_matchers.h"
#include "tests/test_server_options.h"

namespace clasp::coordinator {
namespace {

namespace fs = std::filesystem;
using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr int kWidthPx = 160;
constexpr int kHeightPx = 120;
constexpr double kMetresPerPx = 0.005;  // the table image is a top view, 5 mm per pixel
const cv::Vec3b kTable(90, 90, 90);

// A top-view table with one red block (a cuboid). The first grasp misses (the block stays,
// the jaws close on nothing); the second carries it to the blocks zone.
class BlockWorld {
 public:
  BlockWorld() {
    Zone blocks;
    blocks.category = Category::kBlocks;
    blocks.name = "blocks";
    blocks.center_B = Eigen::Vector2d(130, 30) * kMetresPerPx;
    blocks.size_m = Eigen::Vector2d(30, 30) * kMetresPerPx;
    zones_ = {blocks};
  }

  Frame Capture() {
    std::lock_guard<std::mutex> lock(mu_);
    Frame f;
    f.image_id = absl::StrCat("block-frame-", ++captures_);
    f.rgb = cv::Mat(kHeightPx, kWidthPx, CV_8UC3, kTable);
    // A faint gradient so that "unchanged pixel" checks compare real content.
    for (int v = 0; v < kHeightPx; ++v) {
      for (int u = 0; u < kWidthPx; ++u) f.rgb.at<cv::Vec3b>(v, u)[2] = 60 + (u + v) % 50;
    }
    if (present_) {
      cv::rectangle(f.rgb, cv::Rect(block_px_.x - 10, block_px_.y - 6, 20, 12),
                    cv::Scalar(220, 30, 30), cv::FILLED);
    }
    f.camera.intrinsics = IntrinsicsFromFov(kWidthPx, kHeightPx, 1.0);
    f.zones = zones_;
    f.stamp = absl::Now();
    return f;
  }

  // Segments red pixels: the block's mask, box, centroid (pixels and base frame).
  static PerceptionResult Perceive(const Frame& frame) {
    PerceptionResult r;
    r.image_id = frame.image_id;
    r.scene.rgb = frame.rgb;
    r.scene.camera = frame.camera;
    r.scene.zones = frame.zones;
    std::vector<cv::Mat> ch;
    cv::split(frame.rgb, ch);
    cv::Mat mask = (ch[0] > 150) & (ch[1] < 80);
    if (cv::countNonZero(mask) == 0) return r;
    ObjectInstance o;
    o.id = 1;
    o.mask = mask;
    const cv::Rect box = cv::boundingRect(mask);
    o.box = {box.x, box.y, box.width, box.height};
    const cv::Moments m = cv::moments(mask, true);
    o.area_px = m.m00;
    o.centroid_px = Eigen::Vector2d(m.m10 / m.m00, m.m01 / m.m00);
    o.p_BCentroid =
        Eigen::Vector3d(o.centroid_px.x() * kMetresPerPx, o.centroid_px.y() * kMetresPerPx, 0.02);
    o.width_m = box.height * kMetresPerPx;
    o.length_m = box.width * kMetresPerPx;
    o.best_class = ObjectClass::kCuboid;
    o.best_score = 0.9;
    r.scene.objects.push_back(o);
    r.candidate_ids = {1};
    return r;
  }

  // Jaws across the block's short side, 2 px outside it.
  static GraspDecision Reason(const Scene& scene, int target_id, const FeedbackMemory& memory) {
    GraspDecision g;
    const ObjectInstance* o = FindObject(scene, target_id);
    g.target_id = target_id;
    g.target_class = ObjectClass::kCuboid;
    g.category = Category::kBlocks;
    g.zone = "blocks";
    const double cu = o->box.x_px + o->box.width_px / 2.0 + (memory.empty() ? 0.0 : 3.0);
    g.grasp.p1_px = Eigen::Vector2d(cu, o->box.y_px - 2.0);
    g.grasp.p2_px = Eigen::Vector2d(cu, o->box.y_px + o->box.height_px + 1.0);
    g.width_m = (o->box.height_px + 3) * kMetresPerPx;
    g.score = 0.8;
    g.rationale = memory.empty() ? "narrowest span across the block" : "shifted after a miss";
    return g;
  }

  static Judgement Judge(const Scene& before, const Scene& after, double opening_m) {
    Judgement j;
    if (after.objects.empty()) {
      j.verdict = Verdict::kObjectRemoved;
      j.rationale = "the block is no longer seen";
    } else if (opening_m < 1e-3 &&
               (after.objects[0].centroid_px - before.objects[0].centroid_px).norm() < 1.0) {
      j.verdict = Verdict::kAdjustmentNeeded;
      j.rationale =
          "the jaws closed on nothing: final opening 0.0 mm and the block did not move from "
          "its place, so the contacts missed it; shift the grasp along the block's long axis";
    } else {
      j.verdict = Verdict::kSuccess;
      j.rationale = "the block moved with the gripper";
    }
    return j;
  }

  ExecutionResult Execute(const Zone& zone, const ExecutionCallbacks& callbacks) {
    bool holds;
    {
      std::lock_guard<std::mutex> lock(mu_);
      holds = ++executes_ > 1;
    }
    ExecutionResult r;
    const auto phase = [&](MotionPhase p) {
      PhaseReport report{p, absl::Now(), absl::Now(), true};
      r.phases.push_back(report);
      if (callbacks.on_phase) callbacks.on_phase(report);
    };
    for (MotionPhase p :
         {MotionPhase::kApproach, MotionPhase::kDescend, MotionPhase::kClose, MotionPhase::kLift}) {
      phase(p);
    }
    r.final_finger_opening_m = holds ? 0.015 : 0.0;
    if (callbacks.on_transport_started) callbacks.on_transport_started(r.final_finger_opening_m);
    phase(MotionPhase::kTransport);
    if (holds) {
      std::lock_guard<std::mutex> lock(mu_);
      block_px_ = cv::Point(static_cast<int>(zone.center_B.x() / kMetresPerPx),
                            static_cast<int>(zone.center_B.y() / kMetresPerPx));
    }
    for (MotionPhase p : {MotionPhase::kPlace, MotionPhase::kRelease, MotionPhase::kRetreat}) {
      phase(p);
    }
    r.success = true;
    return r;
  }

  RobotStages MakeStages(const std::string& name);

 private:
  std::mutex mu_;
  std::vector<Zone> zones_;
  cv::Point block_px_{50, 70};
  bool present_ = true;
  int captures_ = 0;
  int executes_ = 0;
};

class BlockCamera final : public Camera {
 public:
  explicit BlockCamera(BlockWorld* w) : w_(w) {}
  absl::StatusOr<Frame> Capture(absl::Time, const CancelToken&) override { return w_->Capture(); }
  BlockWorld* w_;
};
class BlockPerception final : public Perception {
 public:
  absl::StatusOr<PerceptionResult> Perceive(const Frame& frame, const std::string&, absl::Time,
                                            const CancelToken&) override {
    return BlockWorld::Perceive(frame);
  }
};
class BlockReasoner final : public Reasoner {
 public:
  absl::StatusOr<GraspDecision> Reason(const Scene& scene, int target_id, const std::string&,
                                       const FeedbackMemory& memory, absl::Time,
                                       const CancelToken&) override {
    return BlockWorld::Reason(scene, target_id, memory);
  }
};
class BlockJudger final : public Judger {
 public:
  absl::StatusOr<Judgement> Judge(const Scene& before, const Scene& after, const GraspDecision&,
                                  double opening_m, const std::vector<Zone>&, absl::Time,
                                  const CancelToken&) override {
    return BlockWorld::Judge(before, after, opening_m);
  }
};
class BlockController final : public Controller {
 public:
  explicit BlockController(BlockWorld* w) : w_(w) {}
  absl::StatusOr<ExecutionResult> ExecuteGrasp(const GraspDecision&, const CameraModel&,
                                               const cv::Mat&, const Zone& zone, const PlaceHints&,
                                               const ExecutionCallbacks& callbacks, absl::Time,
                                               const CancelToken&) override {
    return w_->Execute(zone, callbacks);
  }
  absl::Status Sleep(absl::Time, const CancelToken&) override { return absl::OkStatus(); }
  absl::Status Stop() override { return absl::OkStatus(); }
  BlockWorld* w_;
};

RobotStages BlockWorld::MakeStages(const std::string& name) {
  RobotStages s;
  s.robot_name = name;
  s.camera = std::make_shared<BlockCamera>(this);
  s.perception = std::make_shared<BlockPerception>();
  s.reasoner = std::make_shared<BlockReasoner>();
  s.judger = std::make_shared<BlockJudger>();
  s.controller = std::make_shared<BlockController>(this);
  return s;
}

// Collects the loop's events (for the summary's stage timings).
class EventList final : public EventSink {
 public:
  void Emit(TaskEvent e) override {
    std::lock_guard<std::mutex> lock(mu_);
    e.sequence = static_cast<int64_t>(events.size()) + 1;
    events.push_back(std::move(e));
  }
  std::mutex mu_;
  std::vector<TaskEvent> events;
};

std::string TempDir(const std::string& name) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / absl::StrCat("clasp-artifacts-", name, "-", getpid());
  fs::remove_all(dir);
  return dir.string();
}

// RGB image from PNG bytes (empty if they do not decode).
cv::Mat DecodeRgb(const std::string& png) {
  cv::Mat bgr =
      cv::imdecode(cv::Mat(1, static_cast<int>(png.size()), CV_8UC1, const_cast<char*>(png.data())),
                   cv::IMREAD_UNCHANGED);
  if (bgr.empty() || bgr.channels() != 3) return {};
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

cv::Vec3b At(const cv::Mat& rgb, const Eigen::Vector2d& p) {
  return rgb.at<cv::Vec3b>(static_cast<int>(std::lround(p.y())),
                           static_cast<int>(std::lround(p.x())));
}

const Artifact* Find(const std::vector<Artifact>& all, const std::string& name) {
  for (const Artifact& a : all) {
    if (a.name == name) return &a;
  }
  return nullptr;
}

absl::StatusOr<LoopResult> RunBlockTask(BlockWorld& world, Policy policy,
                                        const std::string& task_id, AttemptRecorder* recorder,
                                        EventList* events) {
  const RobotStages stages = world.MakeStages("block-0");
  LoopOptions options;
  options.policy = policy;
  options.max_attempts = 3;
  options.task_id = task_id;
  options.artifacts = recorder;
  return RunClosedLoop(stages, "put the cuboid in the blocks zone", options, events, nullptr,
                       CancelToken());
}

class ArtifactsPolicyTest : public ::testing::TestWithParam<Policy> {};

TEST_P(ArtifactsPolicyTest, LoopRecordsBothAttemptsAndAnnotationsMarkTheContacts) {
  const std::string root = TempDir(PolicyName(GetParam()));
  absl::StatusOr<std::unique_ptr<ArtifactStore>> store = ArtifactStore::Open(root);
  ASSERT_THAT(store, IsOk());
  BlockWorld world;
  EventList events;
  const std::string task_id = "task-00000000000000a1";
  absl::StatusOr<LoopResult> result =
      RunBlockTask(world, GetParam(), task_id, store->get(), &events);
  ASSERT_THAT(result, IsOk());
  ASSERT_TRUE(result->succeeded) << result->summary;
  ASSERT_EQ(result->attempts.size(), 2u);
  ASSERT_TRUE((*store)->Flush());
  EXPECT_EQ((*store)->dropped(), 0);

  // Stored: two attempts, the first judged ADJUSTMENT_NEEDED, the second placed.
  absl::StatusOr<std::vector<StoredAttempt>> stored = (*store)->Load(task_id);
  ASSERT_THAT(stored, IsOk());
  ASSERT_EQ(stored->size(), 2u);
  const StoredAttempt& a1 = (*stored)[0];
  const StoredAttempt& a2 = (*stored)[1];
  EXPECT_EQ(a1.attempt, 1);
  EXPECT_TRUE(a1.has_after && a1.judged && a1.target_seen);
  EXPECT_EQ(a1.verdict, Verdict::kAdjustmentNeeded);
  EXPECT_THAT(a1.verdict_rationale, HasSubstr("closed on nothing"));
  EXPECT_EQ(a1.before_rgb.size(), cv::Size(kWidthPx, kHeightPx));
  EXPECT_EQ(cv::countNonZero(a1.before_mask), 20 * 12);  // the block's full mask
  EXPECT_EQ(a1.p1_px, result->attempts[0].decision.grasp.p1_px);
  EXPECT_EQ(a2.attempt, 2);
  EXPECT_TRUE(a2.reason_only);
  EXPECT_EQ(a2.memory_size, 1);
  EXPECT_TRUE(a2.placement_ok);
  EXPECT_FALSE(a2.judged);
  EXPECT_EQ(a2.zone, "blocks");
  // The block moved: in the second attempt's after frame the mask is inside the zone.
  const cv::Rect after_box = cv::boundingRect(a2.after_mask);
  EXPECT_NEAR(after_box.x + after_box.width / 2.0, 130, 1.0);

  // Rendered: four annotated PNGs of the frame's size and the two summaries.
  EpisodeInfo info{task_id,
                   "put the cuboid in the blocks zone",
                   "SUCCEEDED",
                   result->summary,
                   PolicyName(GetParam()),
                   "block-0",
                   3};
  absl::StatusOr<std::vector<Artifact>> artifacts =
      RenderTaskArtifacts(info, *stored, events.events);
  ASSERT_THAT(artifacts, IsOk());
  std::vector<std::string> names;
  for (const Artifact& a : *artifacts) names.push_back(a.name);
  EXPECT_THAT(names, ElementsAre("o1-a1-before.png", "o1-a1-after.png", "o1-a2-before.png",
                                 "o1-a2-after.png", "summary.json", "summary.md"));
  for (const Artifact& a : *artifacts) {
    if (a.media_type != "image/png") continue;
    const cv::Mat rgb = DecodeRgb(a.content);
    ASSERT_FALSE(rgb.empty()) << a.name;
    EXPECT_EQ(rgb.size(), cv::Size(kWidthPx, kHeightPx)) << a.name;
  }

  // The before annotation changed the pixels at p1, p2 and inside the mask (tint), and left
  // a corner far from the target, the jaw and the caption as it was.
  const cv::Mat before = DecodeRgb(Find(*artifacts, "o1-a1-before.png")->content);
  EXPECT_NE(At(before, a1.p1_px), At(a1.before_rgb, a1.p1_px));
  EXPECT_NE(At(before, a1.p2_px), At(a1.before_rgb, a1.p2_px));
  const Eigen::Vector2d inside_mask(a1.p1_px.x() - 7, a1.p1_px.y() + 5);
  ASSERT_GT(a1.before_mask.at<uchar>(static_cast<int>(inside_mask.y()),
                                     static_cast<int>(inside_mask.x())),
            0);
  EXPECT_NE(At(before, inside_mask), At(a1.before_rgb, inside_mask));
  const Eigen::Vector2d far(kWidthPx - 5, kHeightPx - 5);
  EXPECT_EQ(At(before, far), At(a1.before_rgb, far));
  // p1 and p2 are drawn in different colours.
  EXPECT_NE(At(before, a1.p1_px), At(before, a1.p2_px));

  // The after annotation darkened a band at the bottom for the verdict and rationale; the top
  // left corner is untouched.
  const cv::Mat after = DecodeRgb(Find(*artifacts, "o1-a1-after.png")->content);
  int changed_bottom_rows = 0;
  for (int v = kHeightPx - 10; v < kHeightPx; ++v) {
    changed_bottom_rows +=
        after.at<cv::Vec3b>(v, kWidthPx / 2) != a1.after_rgb.at<cv::Vec3b>(v, kWidthPx / 2);
  }
  EXPECT_EQ(changed_bottom_rows, 10);
  EXPECT_EQ(after.at<cv::Vec3b>(2, 2), a1.after_rgb.at<cv::Vec3b>(2, 2));

  // The summary names the instruction, both outcomes, the verdict and the stage timings.
  const nlohmann::json summary = nlohmann::json::parse(Find(*artifacts, "summary.json")->content);
  EXPECT_EQ(summary["instruction"], "put the cuboid in the blocks zone");
  EXPECT_EQ(summary["verdicts"], nlohmann::json::array({"ADJUSTMENT_NEEDED"}));
  ASSERT_EQ(summary["attempts"].size(), 2u);
  EXPECT_EQ(summary["attempts"][0]["verdict"], "ADJUSTMENT_NEEDED");
  EXPECT_EQ(summary["attempts"][1]["placement_ok"], true);
  EXPECT_EQ(summary["attempts"][0]["decision"]["p1_px"][0].get<double>(), a1.p1_px.x());
  EXPECT_EQ(summary["stage_timings"]["execute"]["count"], 2);
  EXPECT_EQ(summary["stage_timings"]["reason"]["count"], 2);
  EXPECT_EQ(summary["events"].size(), events.events.size());
  // From the events alone (no frames kept) the adopted verdicts are the same: under ASYNC the
  // second attempt's judgement made ahead is discarded once PlacementOK holds.
  EXPECT_EQ(nlohmann::json::parse(EpisodeSummaryJson(info, {}, events.events))["verdicts"],
            nlohmann::json::array({"ADJUSTMENT_NEEDED"}));
  const std::string md = Find(*artifacts, "summary.md")->content;
  EXPECT_THAT(md, HasSubstr("ADJUSTMENT_NEEDED"));
  EXPECT_THAT(md, HasSubstr("| placed |"));
  EXPECT_THAT(md, HasSubstr("![before](o1-a1-before.png)"));

  // On disk: raw frames and masks for both attempts, and nothing half-written.
  for (const char* f :
       {"o1-a1-before.png", "o1-a1-before-mask.png", "o1-a1-after.png", "o1-a1-after-mask.png",
        "o1-a1.json", "o1-a2-before.png", "o1-a2-after.png", "o1-a2.json"}) {
    EXPECT_TRUE(fs::exists(fs::path(root) / task_id / f)) << f;
  }
  for (const auto& f : fs::directory_iterator(fs::path(root) / task_id)) {
    EXPECT_NE(f.path().extension(), ".tmp") << f.path();
  }
  fs::remove_all(root);
}

INSTANTIATE_TEST_SUITE_P(Policies, ArtifactsPolicyTest,
                         ::testing::Values(Policy::kStreaming, Policy::kAsync),
                         [](const ::testing::TestParamInfo<Policy>& p) {
                           return std::string(PolicyName(p.param));
                         });

AttemptBefore SmallBefore(const std::string& task_id, int attempt) {
  AttemptBefore b;
  b.task_id = task_id;
  b.object_index = 1;
  b.attempt = attempt;
  b.rgb = cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 2, 3));
  return b;
}

TEST(ArtifactStoreTest, RetentionKeepsTheNewestTasksAndBoundsAttemptsPerTask) {
  const std::string root = TempDir("retention");
  ArtifactStoreOptions options;
  options.max_tasks = 2;
  options.max_attempts_per_task = 2;
  absl::StatusOr<std::unique_ptr<ArtifactStore>> store = ArtifactStore::Open(root, options);
  ASSERT_THAT(store, IsOk());
  for (const char* id : {"task-1", "task-2", "task-3"}) {
    for (int attempt = 1; attempt <= 3; ++attempt) (*store)->RecordBefore(SmallBefore(id, attempt));
  }
  // Not an id: dropped, never a path outside the root.
  (*store)->RecordBefore(SmallBefore("../escape", 1));
  // An "after" without its "before" is dropped too.
  AttemptAfter orphan;
  orphan.task_id = "task-3";
  orphan.object_index = 1;
  orphan.attempt = 3;
  orphan.rgb = cv::Mat(8, 8, CV_8UC3, cv::Scalar(0));
  (*store)->RecordAfter(orphan);
  ASSERT_TRUE((*store)->Flush());
  EXPECT_FALSE(fs::exists(fs::path(root) / "task-1"));
  EXPECT_FALSE(fs::exists(fs::path(root).parent_path() / "escape"));
  for (const char* id : {"task-2", "task-3"}) {
    absl::StatusOr<std::vector<StoredAttempt>> a = (*store)->Load(id);
    ASSERT_THAT(a, IsOk());
    ASSERT_EQ(a->size(), 2u) << id;
    EXPECT_EQ((*a)[1].attempt, 2);
    EXPECT_FALSE((*a)[1].has_after);
  }
  // 3 tasks x 1 dropped attempt + the bad id + the orphan.
  EXPECT_EQ((*store)->dropped(), 5);
  EXPECT_THAT((*store)->Load("bad/id"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("task_id")));
  ASSERT_THAT((*store)->Remove("task-2"), IsOk());
  EXPECT_FALSE(fs::exists(fs::path(root) / "task-2"));

  // A reopened store counts the directories already there.
  store->reset();
  options.max_tasks = 1;
  store = ArtifactStore::Open(root, options);
  ASSERT_THAT(store, IsOk());
  (*store)->RecordBefore(SmallBefore("task-4", 1));
  ASSERT_TRUE((*store)->Flush());
  EXPECT_FALSE(fs::exists(fs::path(root) / "task-3"));
  EXPECT_TRUE(fs::exists(fs::path(root) / "task-4" / "o1-a1-before.png"));
  fs::remove_all(root);
}

// Sort-the-table keeps its final observation with the artifacts (issue 11): the frame, and
// every track of the table model with what the task counted it as; the task's counts are
// those tracks'.
TEST(ArtifactStoreTest, ASortKeepsItsFinalObservationWithItsTracks) {
  const std::string root = TempDir("final");
  absl::StatusOr<std::unique_ptr<ArtifactStore>> store = ArtifactStore::Open(root);
  ASSERT_THAT(store, IsOk());
  BlockWorld world;
  const RobotStages stages = world.MakeStages("block-0");
  LoopOptions options;
  options.max_attempts = 3;
  options.task_id = "task-00000000000000f1";
  options.artifacts = store->get();
  absl::StatusOr<LoopResult> result = RunClosedLoop(stages, "put every object in its zone", options,
                                                    nullptr, nullptr, CancelToken());
  ASSERT_THAT(result, IsOk());
  ASSERT_TRUE((*store)->Flush());
  ASSERT_EQ(result->objects.size(), 1u);
  EXPECT_EQ(result->objects[0].outcome, ObjectOutcome::kPlaced);
  EXPECT_TRUE(result->succeeded);

  absl::StatusOr<std::optional<StoredFinal>> final = (*store)->LoadFinal(options.task_id);
  ASSERT_THAT(final, IsOk());
  ASSERT_TRUE(final->has_value());
  const StoredFinal& f = **final;
  EXPECT_EQ(f.image_width_px, kWidthPx);
  EXPECT_EQ(f.image_height_px, kHeightPx);
  ASSERT_EQ(f.rgb.size(), cv::Size(kWidthPx, kHeightPx));
  EXPECT_EQ(f.summary, "1 tracked: 1 in zone");
  ASSERT_EQ(f.tracks.size(), 1u);
  EXPECT_EQ(f.tracks[0].track_id, 1);
  EXPECT_EQ(f.tracks[0].label, ObjectClass::kCuboid);
  EXPECT_EQ(f.tracks[0].state, "in_zone");
  EXPECT_EQ(f.tracks[0].outcome, "placed");
  EXPECT_TRUE(f.tracks[0].seen);
  EXPECT_FALSE(f.tracks[0].merged);
  EXPECT_EQ(f.tracks[0].attempts, 2);  // the miss, then the carry
  // The block sits in the blocks zone in the kept frame (red pixels at the zone's centre).
  const cv::Vec3b centre = f.rgb.at<cv::Vec3b>(30, 130);
  EXPECT_GT(centre[0], 150);
  EXPECT_LT(centre[1], 80);
  // The annotated copy outlines the track (green: placed) and changes nothing elsewhere.
  const cv::Mat annotated =
      cv::imread((fs::path(root) / options.task_id / "final-tracks.png").string());
  ASSERT_FALSE(annotated.empty());
  int outlined = 0;
  for (int v = 0; v < annotated.rows; ++v) {
    for (int u = 0; u < annotated.cols; ++u) {
      const cv::Vec3b bgr = annotated.at<cv::Vec3b>(v, u);
      outlined += bgr[1] == 200 && bgr[2] == 40 && bgr[0] == 60;
    }
  }
  EXPECT_GT(outlined, 20);
  // Not an attempt: the stored attempts are the two of the block, nothing more.
  absl::StatusOr<std::vector<StoredAttempt>> attempts = (*store)->Load(options.task_id);
  ASSERT_THAT(attempts, IsOk());
  EXPECT_EQ(attempts->size(), 2u);

  // A task without one; a bad id.
  absl::StatusOr<std::optional<StoredFinal>> none = (*store)->LoadFinal("task-none");
  ASSERT_THAT(none, IsOk());
  EXPECT_FALSE(none->has_value());
  EXPECT_THAT((*store)->LoadFinal("../x"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("task_id")));
  FinalObservation bad;
  bad.task_id = "bad/id";
  bad.rgb = cv::Mat(8, 8, CV_8UC3, cv::Scalar(0));
  const int64_t dropped = (*store)->dropped();
  (*store)->RecordFinal(bad);
  EXPECT_EQ((*store)->dropped(), dropped + 1);
  fs::remove_all(root);
}

TEST(ArtifactStoreTest, RecordingCostsTheLoopMicroseconds) {
  const std::string root = TempDir("cost");
  absl::StatusOr<std::unique_ptr<ArtifactStore>> store = ArtifactStore::Open(root);
  ASSERT_THAT(store, IsOk());
  // 20 frames of 512 x 512, like the simulator's: recording only queues them. The median
  // time on the caller's thread is what the loop pays (the machine is shared, so not the max).
  cv::Mat rgb(512, 512, CV_8UC3);
  cv::randu(rgb, 0, 255);
  std::vector<double> queued_ms;
  const absl::Time start = absl::Now();
  for (int attempt = 1; attempt <= 20; ++attempt) {
    AttemptBefore b = SmallBefore("task-cost", attempt);
    b.rgb = rgb;
    b.target_mask = cv::Mat(512, 512, CV_8UC1, cv::Scalar(0));
    const absl::Time t0 = absl::Now();
    (*store)->RecordBefore(std::move(b));
    queued_ms.push_back(absl::ToDoubleMilliseconds(absl::Now() - t0));
  }
  ASSERT_TRUE((*store)->Flush(absl::Seconds(30)));
  const double written_ms = absl::ToDoubleMilliseconds(absl::Now() - start);
  std::sort(queued_ms.begin(), queued_ms.end());
  std::printf(
      "record 512x512 (20 frames): median %.3f ms, max %.3f ms on the caller; all "
      "written in %.0f ms\n",
      queued_ms[10], queued_ms.back(), written_ms);
  EXPECT_LT(queued_ms[10], 2.0);  // generous: it copies a header and a few strings
  EXPECT_EQ((*store)->dropped(), 0);
  EXPECT_TRUE(fs::exists(fs::path(root) / "task-cost" / "o1-a20-before.png"));
  fs::remove_all(root);
}

// GetTaskArtifacts over a real localhost server, on tasks of a TaskManager.
TEST(CoordinatorArtifactsRpcTest, ServesImagesAndSummaryAndRejectsBadIds) {
  const std::string data_dir = TempDir("rpc");
  absl::StatusOr<std::unique_ptr<ArtifactStore>> store =
      ArtifactStore::Open((fs::path(data_dir) / "artifacts").string());
  ASSERT_THAT(store, IsOk());
  BlockWorld manager_world;
  TaskManagerOptions options;
  options.data_dir = data_dir;
  std::vector<RobotStages> robots;
  robots.push_back(manager_world.MakeStages("sim-0"));
  absl::StatusOr<std::unique_ptr<TaskManager>> manager =
      TaskManager::Create(options, std::move(robots));
  ASSERT_THAT(manager, IsOk());

  CoordinatorServiceImpl service(absl::Minutes(1));
  service.SetManager(manager->get());
  service.SetArtifacts(store->get());
  GrpcServer server(clasp::testing::TestServerOptions());
  server.AddService(&service, "clasp.v1.CoordinatorService");
  ASSERT_THAT(server.Start(), IsOk());
  auto stub = v1::CoordinatorService::NewStub(MakeChannel(server.address()));

  const auto get = [&](const std::string& id, v1::TaskArtifacts* out) {
    grpc::ClientContext ctx;
    v1::GetTaskArtifactsRequest req;
    req.set_task_id(id);
    return stub->GetTaskArtifacts(&ctx, req, out);
  };
  v1::TaskArtifacts resp;
  grpc::Status s = get("", &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("task_id"));
  s = get("../../etc", &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("task_id"));
  s = get("task-00000000deadbeef", &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(s.error_message(), HasSubstr("task-00000000deadbeef"));

  // A task run by the manager.
  TaskSpec spec;
  spec.instruction = "put the cuboid in the blocks zone";
  spec.robot = "sim-0";
  spec.policy = Policy::kStreaming;
  absl::StatusOr<std::string> id = (*manager)->Submit(spec);
  ASSERT_THAT(id, IsOk());
  absl::StatusOr<TaskRecord> done = (*manager)->WaitUntilDone(*id, absl::Seconds(30));
  ASSERT_THAT(done, IsOk());
  ASSERT_EQ(done->state, TaskState::kSucceeded) << done->reason;

  // Without kept frames: the summaries only, the verdicts taken from the manager's events.
  resp.Clear();
  s = get(*id, &resp);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(resp.attempts_kept(), 0);
  ASSERT_EQ(resp.artifacts_size(), 2);
  EXPECT_EQ(resp.artifacts(0).name(), "summary.json");
  EXPECT_EQ(resp.artifacts(1).name(), "summary.md");
  EXPECT_EQ(nlohmann::json::parse(resp.artifacts(0).content())["verdicts"],
            nlohmann::json::array({"ADJUSTMENT_NEEDED"}));
  EXPECT_THAT(resp.artifacts(1).content(), HasSubstr("No frames were kept"));

  // Frames for that task id, recorded by the loop. (The task manager does not yet hand its
  // loops an AttemptRecorder — LoopOptions::artifacts — so the test records the same task on
  // a fresh world itself.)
  BlockWorld recorded_world;
  ASSERT_THAT(RunBlockTask(recorded_world, Policy::kStreaming, *id, store->get(), nullptr), IsOk());

  resp.Clear();
  s = get(*id, &resp);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(resp.task_id(), *id);
  EXPECT_EQ(resp.attempts_kept(), 2);
  std::vector<std::string> names;
  for (const v1::Artifact& a : resp.artifacts()) {
    names.push_back(a.name());
    if (a.media_type() == "image/png") {
      EXPECT_EQ(DecodeRgb(a.content()).size(), cv::Size(kWidthPx, kHeightPx)) << a.name();
      EXPECT_GT(a.attempt(), 0);
    }
  }
  EXPECT_THAT(names, ElementsAre("o1-a1-before.png", "o1-a1-after.png", "o1-a2-before.png",
                                 "o1-a2-after.png", "summary.json", "summary.md"));
  const nlohmann::json summary = nlohmann::json::parse(resp.artifacts(4).content());
  EXPECT_EQ(resp.artifacts(4).media_type(), "application/json");
  EXPECT_EQ(summary["state"], "SUCCEEDED");
  EXPECT_EQ(summary["verdicts"], nlohmann::json::array({"ADJUSTMENT_NEEDED"}));
  // The stage timings come from the manager's stored events of the task.
  EXPECT_EQ(summary["events"].size(), static_cast<size_t>(done->last_sequence));
  EXPECT_EQ(summary["stage_timings"]["judge"]["count"], 1);

  server.Shutdown();
  (*manager)->Shutdown();
  fs::remove_all(data_dir);
}

}  // namespace
}  // namespace clasp::coordinator
