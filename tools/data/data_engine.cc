#include "tools/data/data_engine.h"

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/data_files.h"
#include "services/common/splitmix64.h"
#include "services/common/status_macros.h"
#include "services/judger/vlm_judger.h"
#include "services/perception/training_data.h"
#include "services/reasoner/analytic_planner.h"
#include "services/reasoner/constraint_predicates.h"
#include "services/reasoner/decision_json.h"
#include "services/reasoner/feedback_memory.h"
#include "services/reasoner/reasoner.h"
#include "services/reasoner/target_view.h"
#include "tools/data/coco_rle.h"

namespace clasp::data {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr char kDoneMarker[] = "DONE";
constexpr char kShardFile[] = "shard.json";
constexpr char kSamplesDir[] = "samples";
constexpr char kTmpPrefix[] = ".tmp-";
// Depth PNGs hold millimetres (16 bits: 0..65.535 m, 0 = invalid).
constexpr double kDepthScale_m = 0.001;
// Annotation ids: sample k's object j (id j) is k * kIdsPerSample + j, unique over shards.
constexpr std::int64_t kIdsPerSample = 100;
// The judger's correction bounds (judger::JudgerConfig defaults).
constexpr double kMaxShift_m = 0.02;
constexpr double kMaxRotate_rad = 0.5;
constexpr double kMaxWidthChange_m = 0.01;
constexpr double kWidenStep_m = 0.008;

// The judge's task for the feedback templates: the judger's verdict contract
// (judger::VerdictFromJson) from the BEFORE image and the controller's report.
constexpr char kJudgeSystemPrompt[] =
    "You judge a robot grasp attempt from two top-down images of a table, BEFORE and AFTER "
    "the attempt, the executed grasp and the controller's report. Reply with exactly one JSON "
    "object: {\"verdict\": \"SUCCESS\" | \"ADJUSTMENT_NEEDED\" (still on the table) | "
    "\"OBJECT_REMOVED\" (fell off the table), \"rationale\": string citing the evidence, "
    "\"shift_px\": [du, dv] (move the next grasp centre, pixels of BEFORE), \"rotate_rad\": "
    "number, \"width_change_m\": number}.";

double FoldAngle(double a) {
  while (a > M_PI / 2) a -= M_PI;
  while (a <= -M_PI / 2) a += M_PI;
  return a;
}

const char* SensingName(v1::SensingProfile p) {
  return p == v1::SENSING_PROFILE_REALISTIC ? "realistic" : "ideal";
}

json ConfigJson(const EngineConfig& c) {
  return json{{"samples", c.samples},
              {"seed", c.seed},
              {"grasps_per_sample", c.grasps_per_sample},
              {"camera_px", c.camera_px},
              {"sensing", SensingName(c.sensing)},
              {"min_objects", c.min_objects},
              {"max_objects", c.max_objects},
              {"regions_per_object", c.regions_per_object},
              {"prior", c.geometric_prior ? "geometric" : "oracle"}};
}

absl::Status WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) return absl::InternalError(absl::StrCat("cannot write '", path.string(), "'"));
  return absl::OkStatus();
}

// Writes `text` to a temporary beside `path` and renames it over `path`.
absl::Status WriteTextAtomically(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  RETURN_IF_ERROR(WriteText(tmp, text));
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot rename to '", path.string(), "'"));
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("missing '", path.string(), "'"));
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

absl::StatusOr<json> ReadJson(const fs::path& path) {
  ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) {
    return absl::InvalidArgumentError(absl::StrCat("'", path.string(), "' is not JSON"));
  }
  return j;
}

json Px(const Eigen::Vector2d& p) { return json::array({p.x(), p.y()}); }

// ---- frames --------------------------------------------------------------------------------

// The depth image as frame.depth.png stores it: millimetres, rounded; NaN, <= 0 and beyond
// 16 bits are 0 (invalid). WriteFrame and TrainingFrame share it, so the trainer's in-memory
// frames carry exactly the depth the files do.
cv::Mat DepthFileUnits(const cv::Mat& depth_m) {
  cv::Mat depth16(depth_m.size(), CV_16UC1);
  for (int y = 0; y < depth_m.rows; ++y) {
    for (int x = 0; x < depth_m.cols; ++x) {
      const float d = depth_m.at<float>(y, x);
      const double mm = std::isfinite(d) && d > 0 ? std::round(d / kDepthScale_m) : 0.0;
      depth16.at<std::uint16_t>(y, x) = mm > 65535.0 ? 0 : static_cast<std::uint16_t>(mm);
    }
  }
  return depth16;
}

absl::Status WriteFrame(const Observation& obs, const SampleSpec& spec, const EngineConfig& config,
                        const fs::path& dir) {
  // The perception training format (services/perception/training_data.h) with name "frame".
  json camera = {
      {"width_px", obs.camera.intrinsics.width_px}, {"height_px", obs.camera.intrinsics.height_px},
      {"fx_px", obs.camera.intrinsics.fx_px},       {"fy_px", obs.camera.intrinsics.fy_px},
      {"cx_px", obs.camera.intrinsics.cx_px},       {"cy_px", obs.camera.intrinsics.cy_px}};
  json X = json::array();
  const Eigen::Matrix4d M = obs.camera.X_BC.matrix();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) X.push_back(M(r, c));
  }
  camera["X_BC"] = X;
  json classes = json::array();
  for (ObjectClass c : spec.classes) classes.push_back(ObjectClassName(c));
  json frame = {{"camera", camera},
                {"classes", classes},
                {"depth_scale_m", kDepthScale_m},
                {"sample",
                 {{"index", spec.index},
                  {"scene_seed", spec.scene_seed},
                  {"sensing", SensingName(config.sensing)},
                  {"instruction", spec.instruction}}}};
  RETURN_IF_ERROR(WriteText(dir / "frame.json", frame.dump(1)));

  cv::Mat bgr;
  cv::cvtColor(obs.rgb, bgr, cv::COLOR_RGB2BGR);
  bool ok = cv::imwrite((dir / "frame.rgb.png").string(), bgr);
  ok &= cv::imwrite((dir / "frame.depth.png").string(), DepthFileUnits(obs.depth_m));
  cv::Mat ids16;
  obs.instance_ids.convertTo(ids16, CV_16UC1);
  ok &= cv::imwrite((dir / "frame.ids.png").string(), ids16);
  if (!ok)
    return absl::InternalError(absl::StrCat("cannot write the frame in '", dir.string(), "'"));
  return absl::OkStatus();
}

json CocoCategories() {
  json cats = json::array();
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    const auto cls = static_cast<ObjectClass>(c);
    cats.push_back({{"id", c},
                    {"name", ObjectClassName(cls)},
                    {"supercategory", CategoryName(CategoryOf(cls))}});
  }
  return cats;
}

json CocoInfo(const EngineConfig& config) {
  return {{"description", absl::StrCat("CLASP data engine, seed ", config.seed)},
          {"version", "1"},
          {"year", 2026},
          {"contributor", "clasp-data"},
          {"url", ""},
          {"date_created", ""}};
}

// The sample's COCO file: one image, one annotation per visible object.
json CocoForSample(const Observation& obs, const SampleSpec& spec, const EngineConfig& config) {
  const std::int64_t image_id = spec.index + 1;
  json images = json::array({{{"id", image_id},
                              {"file_name", "frame.rgb.png"},
                              {"depth_file_name", "frame.depth.png"},
                              {"width", obs.rgb.cols},
                              {"height", obs.rgb.rows}}});
  json annotations = json::array();
  for (size_t k = 0; k < spec.classes.size(); ++k) {
    const int id = static_cast<int>(k) + 1;
    const cv::Mat mask = obs.instance_ids == id;
    if (cv::countNonZero(mask) == 0) continue;  // hidden: no annotation
    const CocoRle rle = EncodeRle(mask);
    const std::array<double, 4> box = MaskBox(mask);
    annotations.push_back(
        {{"id", spec.index * kIdsPerSample + id},
         {"image_id", image_id},
         {"category_id", static_cast<int>(spec.classes[k])},
         {"segmentation", {{"size", {rle.height_px, rle.width_px}}, {"counts", rle.counts}}},
         {"area", RleArea(rle)},
         {"bbox", {box[0], box[1], box[2], box[3]}},
         {"iscrowd", 0},
         {"object_id", id}});
  }
  return {{"info", CocoInfo(config)},
          {"licenses", json::array()},
          {"images", images},
          {"annotations", annotations},
          {"categories", CocoCategories()}};
}

// ---- grasps --------------------------------------------------------------------------------

struct Candidate {
  reasoner::ScoredCandidate scored;
  int rank = 0;  // in the sampler's energy order
  GraspDecision decision;
  std::string violations;  // constraint predicates violated ("" = feasible)
};

GraspDecision DecisionFor(const reasoner::TargetView& view, const reasoner::ScoredCandidate& c,
                          const reasoner::ReasonerConfig& config, const std::string& instruction,
                          int rank, size_t considered) {
  GraspDecision d;
  d.target_id = view.target->id;
  d.target_class = view.target->best_class;
  d.grasp = c.grasp;
  d.width_m =
      std::clamp(c.width_m, config.gripper.min_object_width_m, config.gripper.max_object_width_m);
  std::string reason;
  reasoner::ChooseDestination(view, instruction, &d.category, &d.zone, &reason);
  d.energy = c.terms.total;
  d.score = std::clamp(1.0 - c.terms.total, 0.0, 1.0);
  d.source = DecisionSource::kAnalytic;
  d.rationale = absl::StrFormat(
      "antipodal candidate %d of %d by energy E = %.3f (geo %.3f, sem %.3f: %s); %s", rank + 1,
      considered, c.terms.total, c.terms.geo, c.terms.sem, c.affordance, reason);
  return d;
}

// The sampler's candidates on `id`, best first, with their predicate checks.
absl::StatusOr<std::vector<Candidate>> SampleCandidates(const reasoner::TargetView& view,
                                                        const reasoner::ReasonerConfig& config,
                                                        const std::string& instruction) {
  ASSIGN_OR_RETURN(const std::vector<reasoner::ScoredCandidate> scored,
                   reasoner::ScoreCandidates(view, config, reasoner::PlanRequest{}));
  std::vector<Candidate> out;
  out.reserve(scored.size());
  for (size_t i = 0; i < scored.size(); ++i) {
    Candidate c;
    c.scored = scored[i];
    c.rank = static_cast<int>(i);
    c.decision = DecisionFor(view, scored[i], config, instruction, c.rank, scored.size());
    c.violations = reasoner::DescribeViolations(reasoner::CheckDecision(view, c.decision, config));
    out.push_back(std::move(c));
  }
  return out;
}

// Which candidates to execute: feasible ones spread over the energy order from the best, and
// as many the constraint predicates reject (spread the same way), so that the physics labels
// cover failures too; one list fills in when the other runs short.
std::vector<const Candidate*> Spread(const std::vector<const Candidate*>& list, int n) {
  std::vector<const Candidate*> out;
  if (n <= 0 || list.empty()) return out;
  n = std::min<int>(n, list.size());
  for (int j = 0; j < n; ++j) {
    const size_t at = n == 1 ? 0
                             : static_cast<size_t>(std::lround(static_cast<double>(j) *
                                                               (list.size() - 1) / (n - 1)));
    out.push_back(list[at]);
  }
  return out;
}

std::vector<const Candidate*> ChooseAttempts(const std::vector<Candidate>& all, int k) {
  std::vector<const Candidate*> feasible;
  std::vector<const Candidate*> rejected;
  for (const Candidate& c : all) (c.violations.empty() ? feasible : rejected).push_back(&c);
  int n_rejected = std::min<int>(k / 2, rejected.size());
  const int n_feasible = std::min<int>(k - n_rejected, feasible.size());
  n_rejected = std::min<int>(k - n_feasible, rejected.size());
  std::vector<const Candidate*> out = Spread(feasible, n_feasible);
  for (const Candidate* c : Spread(rejected, n_rejected)) out.push_back(c);
  return out;
}

struct AttemptRecord {
  const Candidate* candidate = nullptr;
  AttemptResult result;
  bool executed = false;  // the controller was asked (every chosen candidate is)
};

std::string OutcomeRationale(const AttemptRecord& a, const ObjectInstance& target) {
  const AttemptResult& r = a.result;
  const std::string name =
      target.best_class == ObjectClass::kUnknown ? "target" : ObjectClassName(target.best_class);
  switch (r.outcome) {
    case GraspOutcome::kSuccess:
      return absl::StrFormat("the %s was held by both fingers from the lift to the release", name);
    case GraspOutcome::kMissed:
      return absl::StrFormat("missed: the jaws closed to %.1f mm without touching the %s",
                             1000 * r.final_opening_m, name);
    case GraspOutcome::kSlipped:
      return absl::StrFormat(
          "slipped: the jaws closed at %.1f mm on the %s but %s%s", 1000 * r.final_opening_m, name,
          r.dropped ? "it slipped out while it was carried" : "it never left the table",
          r.target_off_table ? "; it fell off the table" : "");
    case GraspOutcome::kCollided:
      return absl::StrFormat(
          "collided: the motion guard stopped the arm (%s) before the %s "
          "was lifted",
          r.message.empty() ? "unexpected contact" : r.message, name);
    case GraspOutcome::kInfeasible:
      return absl::StrCat("infeasible: the controller refused the grasp (", r.message, ")");
  }
  return "";
}

// The judge-style verdict for a failed attempt: the physics outcome as rationale and, as the
// correction, the step to a candidate that succeeded in the same scene (clamped to the
// judger's bounds), else toward the mask centroid (missed, slipped) or a wider opening.
Judgement PhysicsJudgement(const AttemptRecord& failed, const AttemptRecord* success,
                           const reasoner::TargetView& view, const CameraModel& camera) {
  Judgement j;
  j.verdict = failed.result.target_off_table ? Verdict::kObjectRemoved : Verdict::kAdjustmentNeeded;
  j.rationale = OutcomeRationale(failed, *view.target);
  const GraspDecision& f = failed.candidate->decision;
  Eigen::Vector2d shift_px = Eigen::Vector2d::Zero();
  if (success != nullptr) {
    const GraspDecision& s = success->candidate->decision;
    shift_px = s.grasp.center_px() - f.grasp.center_px();
    j.correction.rotate_rad = std::clamp(FoldAngle(s.grasp.angle_rad() - f.grasp.angle_rad()),
                                         -kMaxRotate_rad, kMaxRotate_rad);
    j.correction.width_change_m =
        std::clamp(s.width_m - f.width_m, -kMaxWidthChange_m, kMaxWidthChange_m);
  } else if (failed.result.outcome == GraspOutcome::kCollided) {
    j.correction.width_change_m = kWidenStep_m;
  } else {
    shift_px = view.target->centroid_px - f.grasp.center_px();
  }
  const double max_shift_px = view.metres_per_px > 0 ? kMaxShift_m / view.metres_per_px : 0.0;
  if (shift_px.norm() > max_shift_px && shift_px.norm() > 0) {
    shift_px *= max_shift_px / shift_px.norm();
  }
  j.correction.shift_px = shift_px;
  // The same shift on the plane of the object's top, base frame.
  const auto a = PixelRayToBasePlane(camera, f.grasp.center_px(), view.height_m);
  const auto b = PixelRayToBasePlane(camera, f.grasp.center_px() + shift_px, view.height_m);
  if (a && b) j.correction.shift_m = (*b - *a).head<2>();
  return j;
}

std::string VerdictJson(const Judgement& j) {
  json v = {{"verdict", VerdictName(j.verdict)},
            {"rationale", j.rationale},
            {"shift_px", Px(j.correction.shift_px)},
            {"rotate_rad", j.correction.rotate_rad},
            {"width_change_m", j.correction.width_change_m}};
  return v.dump();
}

// Replaces the data URL of every image in `messages` with `ref` (a path relative to the
// sample directory; merge makes it relative to the dataset root).
void ReferenceImage(json& messages, const std::string& ref) {
  for (json& m : messages) {
    if (!m.contains("content") || !m["content"].is_array()) continue;
    for (json& part : m["content"]) {
      if (part.value("type", "") == "image_url") part["image_url"]["url"] = ref;
    }
  }
}

// ---- templates -----------------------------------------------------------------------------

// "attempt-2.after.png": the AFTER frame of attempt i.
std::string AfterFileName(size_t i) { return absl::StrCat("attempt-", i, ".after.png"); }

// A user message's content: `text`, then the images, the second one labelled AFTER.
json UserContentWithImages(const std::string& text, const std::vector<std::string>& images) {
  json content = json::array({{{"type", "text"}, {"text", text}}});
  for (size_t k = 0; k < images.size(); ++k) {
    if (k == 1) content.push_back({{"type", "text"}, {"text", "AFTER image:"}});
    content.push_back({{"type", "image_url"}, {"image_url", {{"url", images[k]}}}});
  }
  return content;
}

struct TemplateLine {
  json messages;
  json meta;
};

absl::StatusOr<std::vector<TemplateLine>> BuildTemplates(const reasoner::Reasoner& reasoner,
                                                         const Scene& scene, const SampleSpec& spec,
                                                         const std::vector<AttemptRecord>& attempts,
                                                         const reasoner::TargetView& view,
                                                         const CameraModel& camera) {
  std::vector<TemplateLine> out;
  const AttemptRecord* success = nullptr;
  for (const AttemptRecord& a : attempts) {
    if (a.result.outcome == GraspOutcome::kSuccess) {
      success = &a;
      break;
    }
  }
  // (tau, g, +1): the reasoner's first prompt answered by the best-ranked grasp that lifted the
  // target (one answer per prompt: several would contradict each other).
  for (size_t i = 0; i < attempts.size(); ++i) {
    const AttemptRecord& a = attempts[i];
    if (&a != success) continue;
    ASSIGN_OR_RETURN(json messages, reasoner.BuildVlmMessages(scene, 1, spec.instruction,
                                                              reasoner::FeedbackMemory{}));
    ReferenceImage(messages, "frame.rgb.png");
    messages.push_back(
        {{"role", "assistant"}, {"content", reasoner::DecisionToJson(a.candidate->decision)}});
    out.push_back({messages, {{"kind", "decision"}, {"y", 1}, {"attempt", i}}});
  }
  for (size_t i = 0; i < attempts.size(); ++i) {
    const AttemptRecord& a = attempts[i];
    const GraspOutcome o = a.result.outcome;
    if (!a.executed || o == GraspOutcome::kSuccess || o == GraspOutcome::kInfeasible) continue;
    const Judgement judgement = PhysicsJudgement(a, success, view, camera);
    // Judge-style feedback on a real failed attempt (y = -1 for its grasp).
    {
      const std::string text = absl::StrFormat(
          "Instruction: %s\nTarget: object %d (%s).\nExecuted grasp: %s\nController report: "
          "CLOSE ended with object_grasped=%s at a jaw opening of %.1f mm; motion guard stop: "
          "%s; the lift %s.\nBEFORE image:",
          spec.instruction, view.target->id, ObjectClassName(view.target->best_class),
          reasoner::DecisionToJson(a.candidate->decision),
          a.result.object_grasped ? "true" : "false", 1000 * a.result.final_opening_m,
          a.result.guard_stopped ? "yes" : "no",
          a.result.lift_reached ? "was reached" : "was not reached");
      json messages = json::array(
          {{{"role", "system"}, {"content", kJudgeSystemPrompt}},
           {{"role", "user"},
            {"content",
             UserContentWithImages(
                 text, a.result.after_rgb.empty()
                           ? std::vector<std::string>{"frame.rgb.png"}
                           : std::vector<std::string>{"frame.rgb.png", AfterFileName(i)})}},
           {{"role", "assistant"}, {"content", VerdictJson(judgement)}}});
      out.push_back({messages, {{"kind", "judge"}, {"y", -1}, {"attempt", i}}});
    }
    // The reasoner after that failure (feedback memory F) answered by the grasp that lifted.
    if (success != nullptr) {
      reasoner::FeedbackMemory memory;
      RETURN_IF_ERROR(memory.Record(scene, a.candidate->decision, judgement));
      ASSIGN_OR_RETURN(json messages,
                       reasoner.BuildVlmMessages(scene, view.target->id, spec.instruction, memory));
      ReferenceImage(messages, "frame.rgb.png");
      messages.push_back({{"role", "assistant"},
                          {"content", reasoner::DecisionToJson(success->candidate->decision)}});
      out.push_back({messages, {{"kind", "retry"}, {"y", 1}, {"attempt", i}}});
    }
  }
  return out;
}

json DecisionJsonObject(const GraspDecision& d) {
  return json::parse(reasoner::DecisionToJson(d), nullptr, false);
}

}  // namespace

// ---- public --------------------------------------------------------------------------------

absl::Status ValidateConfig(const EngineConfig& c) {
  if (c.samples < 1)
    return absl::InvalidArgumentError(absl::StrCat("--samples ", c.samples, " < 1"));
  if (c.grasps_per_sample < 1 || c.grasps_per_sample > 16) {
    return absl::InvalidArgumentError(
        absl::StrCat("--grasps_per_sample ", c.grasps_per_sample, " is not in 1..16"));
  }
  if (c.camera_px < 64 || c.camera_px > 1024) {
    return absl::InvalidArgumentError(
        absl::StrCat("--camera_px ", c.camera_px, " is not in 64..1024"));
  }
  if (c.min_objects < 1 || c.max_objects > 10 || c.min_objects > c.max_objects) {
    return absl::InvalidArgumentError(absl::StrCat("--min_objects ", c.min_objects,
                                                   " / --max_objects ", c.max_objects,
                                                   " must satisfy 1 <= min <= max <= 10"));
  }
  if (c.regions_per_object < 1 || c.regions_per_object > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("--regions_per_object ", c.regions_per_object, " is not in 1..64"));
  }
  if (c.sensing != v1::SENSING_PROFILE_IDEAL && c.sensing != v1::SENSING_PROFILE_REALISTIC) {
    return absl::InvalidArgumentError("--sensing must be ideal or realistic");
  }
  return absl::OkStatus();
}

SampleSpec SampleSpecFor(const EngineConfig& config, std::int64_t index) {
  SampleSpec s;
  s.index = index;
  s.scene_seed = SplitMix64(SplitMix64(config.seed) ^ static_cast<std::uint64_t>(index));
  std::mt19937_64 rng(s.scene_seed);
  // Targets cycle through the classes (balanced over any run of 15 samples).
  const auto target = static_cast<ObjectClass>(
      1 + static_cast<int>((static_cast<std::uint64_t>(index) + config.seed) % kNumObjectClasses));
  const int n = config.min_objects +
                static_cast<int>(rng() % static_cast<std::uint64_t>(config.max_objects -
                                                                    config.min_objects + 1));
  std::vector<ObjectClass> others;
  for (int c = 1; c <= kNumObjectClasses; ++c) {
    if (static_cast<ObjectClass>(c) != target) others.push_back(static_cast<ObjectClass>(c));
  }
  std::shuffle(others.begin(), others.end(), rng);
  s.classes.push_back(target);
  for (int i = 0; i + 1 < n; ++i) s.classes.push_back(others[i]);
  // "<before> <object> <between> <zone> zone" (a runtime-chosen phrasing: StrCat, not a
  // StrFormat of a non-constant format).
  struct Phrasing {
    const char* before;
    const char* between;
  };
  static constexpr Phrasing kPhrasings[] = {{"put the ", " in the "},
                                            {"pick up the ", " and place it in the "},
                                            {"move the ", " to the "},
                                            {"place the ", " into the "}};
  const Phrasing& phrasing = kPhrasings[rng() % 4];
  s.instruction = absl::StrCat(phrasing.before, ObjectClassName(target), phrasing.between,
                               CategoryName(CategoryOf(target)), " zone");
  return s;
}

std::vector<std::int64_t> ShardIndices(std::int64_t samples, int shard, int num_shards) {
  std::vector<std::int64_t> out;
  if (num_shards < 1 || shard < 0 || shard >= num_shards) return out;
  for (std::int64_t k = shard; k < samples; k += num_shards) out.push_back(k);
  return out;
}

std::string ShardDirName(int shard, int num_shards) {
  return absl::StrFormat("shard-%05d-of-%05d", shard, num_shards);
}

std::string SampleDirName(std::int64_t index) { return absl::StrFormat("%08d", index); }

std::string FormatLabelBalance(const LabelCounts& counts) {
  std::int64_t total = 0;
  for (std::int64_t c : counts) total += c;
  std::vector<std::string> parts;
  for (int i = 0; i < kNumGraspOutcomes; ++i) {
    parts.push_back(absl::StrFormat("%s %d (%.1f%%)",
                                    GraspOutcomeName(static_cast<GraspOutcome>(i)), counts[i],
                                    total > 0 ? 100.0 * counts[i] / total : 0.0));
  }
  return absl::StrCat(absl::StrJoin(parts, ", "), "; ", total, " labels");
}

perception::LabelledFrame TrainingFrame(const Observation& obs, const SampleSpec& spec) {
  perception::LabelledFrame f;
  f.rgb = obs.rgb.clone();
  f.camera = obs.camera;
  f.classes = spec.classes;
  // Through the file's 16-bit units and back, as ReadLabelledFrame decodes them.
  cv::Mat ids16;
  obs.instance_ids.convertTo(ids16, CV_16UC1);
  ids16.convertTo(f.instance_ids, CV_32SC1);
  const cv::Mat d16 = DepthFileUnits(obs.depth_m);
  d16.convertTo(f.depth, CV_32FC1, kDepthScale_m);
  f.depth.setTo(std::numeric_limits<float>::quiet_NaN(), d16 == 0);
  return f;
}

absl::Status GenerateSample(GraspLab& lab, const EngineConfig& config, const SampleSpec& spec,
                            const std::string& dir_name, LabelCounts* labels) {
  const fs::path dir(dir_name);
  std::error_code ec;
  if (!fs::create_directories(dir, ec) || ec) {
    return absl::InternalError(absl::StrCat("cannot create '", dir_name, "' (exists?)"));
  }
  SceneRequest scene;
  scene.seed = spec.scene_seed;
  scene.classes = spec.classes;
  scene.sensing = config.sensing;
  scene.camera_px = config.camera_px;
  ASSIGN_OR_RETURN(Observation obs, lab.Observe(scene));
  obs.scene.rgb = obs.rgb;
  RETURN_IF_ERROR(WriteFrame(obs, spec, config, dir));
  RETURN_IF_ERROR(WriteText(dir / "coco.json", CocoForSample(obs, spec, config).dump()));

  const reasoner::ReasonerConfig rconfig;
  ASSIGN_OR_RETURN(std::unique_ptr<reasoner::Reasoner> reasoner,
                   reasoner::Reasoner::Create(rconfig));

  // Graspable regions R_i: the sampler's feasible candidates on every visible object.
  json regions = json::array();
  for (const ObjectInstance& o : obs.scene.objects) {
    json region = {{"object_id", o.id},
                   {"annotation_id", spec.index * kIdsPerSample + o.id},
                   {"class", ObjectClassName(o.best_class)}};
    json cands = json::array();
    absl::StatusOr<reasoner::TargetView> view = reasoner::BuildTargetView(obs.scene, o.id);
    int feasible = 0;
    double u_min = 1e9, v_min = 1e9, u_max = -1e9, v_max = -1e9;
    if (view.ok()) {
      absl::StatusOr<std::vector<Candidate>> all =
          SampleCandidates(*view, rconfig, spec.instruction);
      if (all.ok()) {
        for (const Candidate& c : *all) {
          if (!c.violations.empty()) continue;
          ++feasible;
          if (static_cast<int>(cands.size()) >= config.regions_per_object) continue;
          const Eigen::Vector2d m = c.scored.grasp.center_px();
          u_min = std::min(u_min, m.x());
          v_min = std::min(v_min, m.y());
          u_max = std::max(u_max, m.x());
          v_max = std::max(v_max, m.y());
          cands.push_back({{"p1_px", Px(c.scored.grasp.p1_px)},
                           {"p2_px", Px(c.scored.grasp.p2_px)},
                           {"width_m", c.decision.width_m},
                           {"energy", c.scored.terms.total}});
        }
      } else {
        region["note"] = std::string(all.status().message());
      }
    } else {
      region["note"] = std::string(view.status().message());
    }
    region["feasible_candidates"] = feasible;
    region["candidates"] = cands;
    region["centre_box_px"] = cands.empty()
                                  ? json::array({0, 0, 0, 0})
                                  : json::array({u_min, v_min, u_max - u_min, v_max - v_min});
    regions.push_back(region);
  }

  // Grasp labels: candidates on the target (object 1) executed in fresh sessions of the scene.
  json attempts_json = json::array();
  json templates_meta = json::array();
  std::string templates_text;
  LabelCounts counts{};
  // The prior the reasoner would see, and the target (simulator object 1) in it. When the
  // geometric pathway did not segment the target (merged with a neighbour, lost to noise), the
  // candidates come from the oracle masks so that the sample still gets physics labels, and it
  // gets no templates (they would teach a prior the deployed reasoner never sees).
  bool use_geometric = config.geometric_prior;
  int prior_target = 0;
  if (use_geometric) {
    for (size_t i = 0; i < obs.prior_truth_ids.size(); ++i) {
      if (obs.prior_truth_ids[i] == 1) prior_target = obs.prior_scene.objects[i].id;
    }
    if (prior_target == 0) use_geometric = false;
  }
  if (!use_geometric) prior_target = 1;
  Scene& prior = use_geometric ? obs.prior_scene : obs.scene;
  prior.rgb = obs.rgb;
  const bool make_templates = use_geometric == config.geometric_prior;
  absl::StatusOr<reasoner::TargetView> target_view = reasoner::BuildTargetView(prior, prior_target);
  std::string note;
  if (target_view.ok()) {
    ASSIGN_OR_RETURN(const std::vector<Candidate> all,
                     SampleCandidates(*target_view, rconfig, spec.instruction));
    std::vector<AttemptRecord> attempts;
    for (const Candidate* c : ChooseAttempts(all, config.grasps_per_sample)) {
      AttemptRecord a;
      a.candidate = c;
      // Every candidate runs, the predicates' rejects included: physics has the last word.
      ASSIGN_OR_RETURN(a.result, lab.Attempt(scene, obs, c->decision, /*truth_id=*/1,
                                             /*render_after_failure=*/make_templates));
      a.executed = true;
      attempts.push_back(a);
    }
    for (size_t i = 0; i < attempts.size(); ++i) {
      const AttemptRecord& a = attempts[i];
      if (!a.result.after_rgb.empty()) {
        cv::Mat bgr;
        cv::cvtColor(a.result.after_rgb, bgr, cv::COLOR_RGB2BGR);
        if (!cv::imwrite((dir / AfterFileName(i)).string(), bgr)) {
          return absl::InternalError(absl::StrCat("cannot write ", AfterFileName(i)));
        }
      }
      const GraspOutcome o = a.result.outcome;
      ++counts[static_cast<int>(o)];
      const GraspDecision& d = a.candidate->decision;
      // The paper's (g_k, y_k): contacts for an executed grasp, NaN (null) for an infeasible one.
      const bool infeasible = o == GraspOutcome::kInfeasible;
      const double nan = std::nan("");
      attempts_json.push_back(
          {{"candidate_rank", a.candidate->rank},
           {"executed", a.executed},
           {"outcome", GraspOutcomeName(o)},
           {"y", o == GraspOutcome::kSuccess ? 1 : -1},
           {"g_px", infeasible ? json::array({json::array({nan, nan}), json::array({nan, nan})})
                               : json::array({Px(d.grasp.p1_px), Px(d.grasp.p2_px)})},
           {"decision", DecisionJsonObject(d)},
           {"violations", a.candidate->violations},
           {"after_file_name", a.result.after_rgb.empty() ? "" : AfterFileName(i)},
           {"rationale", OutcomeRationale(a, *target_view->target)},
           {"evidence",
            {{"object_grasped", a.result.object_grasped},
             {"final_opening_m", a.result.final_opening_m},
             {"guard_stopped", a.result.guard_stopped},
             {"lift_reached", a.result.lift_reached},
             {"released", a.result.released},
             {"dropped", a.result.dropped},
             {"held_at_end", a.result.held_at_end},
             {"target_off_table", a.result.target_off_table},
             {"message", a.result.message}}}});
    }
    std::vector<TemplateLine> lines;
    if (make_templates) {
      ASSIGN_OR_RETURN(lines,
                       BuildTemplates(*reasoner, prior, spec, attempts, *target_view, obs.camera));
    }
    for (const TemplateLine& t : lines) {
      absl::StrAppend(&templates_text, json{{"messages", t.messages}}.dump(), "\n");
      templates_meta.push_back(t.meta);
    }
  } else {
    note = std::string(target_view.status().message());
  }
  json label_counts = json::object();
  for (int i = 0; i < kNumGraspOutcomes; ++i) {
    label_counts[GraspOutcomeName(static_cast<GraspOutcome>(i))] = counts[i];
  }
  json grasps = {{"sample", spec.index},
                 {"image_id", spec.index + 1},
                 {"target_id", 1},
                 {"prior", use_geometric ? "geometric" : "oracle"},
                 {"prior_target_id", prior_target},
                 {"target_class", ObjectClassName(spec.classes[0])},
                 {"instruction", spec.instruction},
                 {"attempts", attempts_json},
                 {"label_counts", label_counts},
                 {"regions", regions},
                 {"templates", templates_meta}};
  if (config.geometric_prior && !use_geometric) {
    note =
        "the geometric pathway did not segment the target: candidates from the oracle masks, "
        "no templates";
  }
  if (!note.empty()) grasps["note"] = note;
  RETURN_IF_ERROR(WriteText(dir / "grasps.json", grasps.dump(1)));
  RETURN_IF_ERROR(WriteText(dir / "templates.jsonl", templates_text));
  // Last: the marker that makes the sample complete.
  RETURN_IF_ERROR(WriteText(dir / kDoneMarker, "done\n"));
  if (labels != nullptr) {
    for (int i = 0; i < kNumGraspOutcomes; ++i) (*labels)[i] += counts[i];
  }
  return absl::OkStatus();
}

namespace {

double CpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

absl::StatusOr<EngineConfig> ConfigFromJson(const json& j) {
  EngineConfig c;
  try {
    c.samples = j.at("samples").get<std::int64_t>();
    c.seed = j.at("seed").get<std::uint64_t>();
    c.grasps_per_sample = j.at("grasps_per_sample").get<int>();
    c.camera_px = j.at("camera_px").get<int>();
    c.sensing = j.at("sensing").get<std::string>() == "realistic" ? v1::SENSING_PROFILE_REALISTIC
                                                                  : v1::SENSING_PROFILE_IDEAL;
    c.min_objects = j.at("min_objects").get<int>();
    c.max_objects = j.at("max_objects").get<int>();
    c.regions_per_object = j.at("regions_per_object").get<int>();
    c.geometric_prior = j.at("prior").get<std::string>() == "geometric";
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("config: ", e.what()));
  }
  return c;
}

}  // namespace

absl::StatusOr<ShardReport> GenerateShard(const GenerateOptions& options) {
  RETURN_IF_ERROR(ValidateConfig(options.config));
  if (options.num_shards < 1) {
    return absl::InvalidArgumentError(absl::StrCat("--num-shards ", options.num_shards, " < 1"));
  }
  if (options.shard < 0 || options.shard >= options.num_shards) {
    return absl::InvalidArgumentError(
        absl::StrCat("--shard ", options.shard, " is not in 0..", options.num_shards - 1));
  }
  if (options.out_dir.empty()) return absl::InvalidArgumentError("--out is empty");
  if (options.threads < 1) return absl::InvalidArgumentError("--threads must be >= 1");
  const fs::path shard_dir =
      fs::path(options.out_dir) / ShardDirName(options.shard, options.num_shards);
  const fs::path samples_dir = shard_dir / kSamplesDir;
  std::error_code ec;
  fs::create_directories(samples_dir, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create '", samples_dir.string(), "'"));

  // The shard's config: written once, then every resume must match it.
  const json shard_json = {{"config", ConfigJson(options.config)},
                           {"shard", options.shard},
                           {"num_shards", options.num_shards}};
  if (fs::exists(shard_dir / kShardFile)) {
    ASSIGN_OR_RETURN(const json existing, ReadJson(shard_dir / kShardFile));
    if (existing != shard_json) {
      return absl::FailedPreconditionError(
          absl::StrCat("'", shard_dir.string(), "' was made with another config: ", existing.dump(),
                       " (this run: ", shard_json.dump(), ")"));
    }
  } else {
    RETURN_IF_ERROR(WriteTextAtomically(shard_dir / kShardFile, shard_json.dump(1)));
  }

  // Resume: complete samples stay, temporaries of an interrupted run go.
  std::vector<std::int64_t> todo;
  ShardReport report;
  const std::vector<std::int64_t> indices =
      ShardIndices(options.config.samples, options.shard, options.num_shards);
  for (const fs::directory_entry& e : fs::directory_iterator(samples_dir)) {
    if (absl::StartsWith(e.path().filename().string(), kTmpPrefix)) fs::remove_all(e.path(), ec);
  }
  for (std::int64_t k : indices) {
    const fs::path dir = samples_dir / SampleDirName(k);
    if (fs::exists(dir / kDoneMarker)) {
      ++report.progress.resumed;
    } else {
      if (fs::exists(dir)) fs::remove_all(dir, ec);
      todo.push_back(k);
    }
  }
  report.progress.total = static_cast<std::int64_t>(indices.size());
  report.progress.done = report.progress.resumed;

  std::optional<perception::Perceiver> prior_perceiver;
  if (options.config.geometric_prior) {
    std::string model = options.perception_model;
    if (model.empty()) {
      ASSIGN_OR_RETURN(model, FindDataFile(CLASP_PERCEPTION_MODEL_NAME));
    }
    ASSIGN_OR_RETURN(perception::Perceiver p, perception::Perceiver::FromModelFile(model));
    prior_perceiver = std::move(p);
  }
  ASSIGN_OR_RETURN(std::unique_ptr<GraspLab> lab, GraspLab::Start(std::move(prior_perceiver)));
  const absl::Time start = absl::Now();
  const double cpu_start = CpuSeconds();
  std::mutex mu;
  absl::Status first_error;
  std::atomic<size_t> next{0};
  auto worker = [&] {
    for (size_t i; (i = next++) < todo.size();) {
      {
        std::lock_guard<std::mutex> lock(mu);
        if (!first_error.ok()) return;
      }
      const std::int64_t k = todo[i];
      const fs::path tmp = samples_dir / absl::StrCat(kTmpPrefix, SampleDirName(k));
      const fs::path final_dir = samples_dir / SampleDirName(k);
      LabelCounts labels{};
      absl::Status s = GenerateSample(*lab, options.config, SampleSpecFor(options.config, k),
                                      tmp.string(), &labels);
      if (s.ok()) {
        std::error_code rec;
        fs::rename(tmp, final_dir, rec);
        if (rec)
          s = absl::InternalError(absl::StrCat("cannot rename to '", final_dir.string(), "'"));
      }
      std::lock_guard<std::mutex> lock(mu);
      if (!s.ok()) {
        if (first_error.ok()) {
          first_error = absl::Status(s.code(), absl::StrCat("sample ", k, ": ", s.message()));
        }
        return;
      }
      ++report.generated;
      for (int j = 0; j < kNumGraspOutcomes; ++j) report.labels[j] += labels[j];
      Progress& p = report.progress;
      ++p.done;
      p.elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);
      const double cpu = CpuSeconds() - cpu_start;
      p.samples_per_s = p.elapsed_s > 0 ? report.generated / p.elapsed_s : 0.0;
      p.samples_per_cpu_s = cpu > 0 ? report.generated / cpu : 0.0;
      p.eta_s = p.samples_per_s > 0 ? (p.total - p.done) / p.samples_per_s : 0.0;
      if (options.on_progress) options.on_progress(p);
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < options.threads; ++t) pool.emplace_back(worker);
  for (std::thread& t : pool) t.join();
  RETURN_IF_ERROR(first_error);
  report.progress.elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);
  return report;
}

// ---- validate and merge --------------------------------------------------------------------

namespace {

struct ShardInfo {
  int shard = 0;
  int num_shards = 0;
  fs::path dir;
  json config;
};

// Problems of one sample directory (appended, each prefixed with the sample).
void ValidateSample(const fs::path& dir, std::int64_t index, const EngineConfig& config,
                    std::set<std::int64_t>* annotation_ids, DatasetSummary* summary) {
  const std::string where = absl::StrCat("sample ", index, ": ");
  auto problem = [&](const std::string& p) { summary->problems.push_back(where + p); };
  if (!fs::exists(dir / kDoneMarker)) return problem("no DONE marker (incomplete)");
  // The perception training reader must read the frame.
  absl::StatusOr<perception::LabelledFrame> frame =
      perception::ReadLabelledFrame(dir.string(), "frame");
  if (!frame.ok()) return problem(absl::StrCat("frame: ", frame.status().message()));
  if (frame->rgb.cols != config.camera_px || frame->rgb.rows != config.camera_px) {
    problem(absl::StrCat("rgb is ", frame->rgb.cols, "x", frame->rgb.rows, ", not camera_px ",
                         config.camera_px));
  }
  const cv::Mat depth16 = cv::imread((dir / "frame.depth.png").string(), cv::IMREAD_UNCHANGED);
  if (depth16.type() != CV_16UC1) problem("frame.depth.png is not 16-bit single channel");
  absl::StatusOr<json> frame_json = ReadJson(dir / "frame.json");
  if (!frame_json.ok() || frame_json->value("depth_scale_m", 0.0) != kDepthScale_m) {
    problem("frame.json depth_scale_m is not 0.001 (millimetres)");
  }

  // COCO structure.
  absl::StatusOr<json> coco = ReadJson(dir / "coco.json");
  if (!coco.ok()) return problem(std::string(coco.status().message()));
  for (const char* key : {"info", "images", "annotations", "categories"}) {
    if (!coco->contains(key)) problem(absl::StrCat("coco.json has no '", key, "'"));
  }
  if (!coco->contains("images") || !coco->contains("annotations")) return;
  const json& images = (*coco)["images"];
  if (!images.is_array() || images.size() != 1 || images[0].value("id", -1) != index + 1) {
    return problem("coco.json images is not [the sample's image with id index + 1]");
  }
  const int w = images[0].value("width", 0);
  const int h = images[0].value("height", 0);
  if (w != config.camera_px || h != config.camera_px) problem("coco image size is not camera_px");
  if (!fs::exists(dir / images[0].value("file_name", ""))) problem("coco image file missing");
  for (const json& a : (*coco)["annotations"]) {
    const std::int64_t id = a.value("id", std::int64_t{-1});
    if (!annotation_ids->insert(id).second) problem(absl::StrCat("duplicate annotation id ", id));
    if (a.value("image_id", std::int64_t{-1}) != index + 1) problem("annotation of another image");
    const int cat = a.value("category_id", 0);
    if (cat < 1 || cat > kNumObjectClasses) problem(absl::StrCat("category_id ", cat, " unknown"));
    CocoRle rle;
    try {
      const json& seg = a.at("segmentation");
      rle.height_px = seg.at("size").at(0).get<int>();
      rle.width_px = seg.at("size").at(1).get<int>();
      rle.counts = seg.at("counts").get<std::vector<std::int64_t>>();
    } catch (const json::exception& e) {
      problem(absl::StrCat("annotation ", id, " segmentation: ", e.what()));
      continue;
    }
    if (rle.height_px != h || rle.width_px != w)
      problem(absl::StrCat("annotation ", id, " RLE size"));
    absl::StatusOr<cv::Mat> mask = DecodeRle(rle);
    if (!mask.ok()) {
      problem(absl::StrCat("annotation ", id, " RLE: ", mask.status().message()));
      continue;
    }
    if (a.value("area", std::int64_t{-1}) != RleArea(rle))
      problem(absl::StrCat("annotation ", id, " area"));
    const std::array<double, 4> box = MaskBox(*mask);
    const json expect = {box[0], box[1], box[2], box[3]};
    if (a.value("bbox", json()) != expect) problem(absl::StrCat("annotation ", id, " bbox"));
    ++summary->annotations;
  }

  // Grasp labels and templates.
  absl::StatusOr<json> grasps = ReadJson(dir / "grasps.json");
  if (!grasps.ok()) return problem(std::string(grasps.status().message()));
  for (const char* key : {"attempts", "label_counts", "regions", "templates", "instruction"}) {
    if (!grasps->contains(key)) problem(absl::StrCat("grasps.json has no '", key, "'"));
  }
  if (!grasps->contains("attempts") || !grasps->contains("templates")) return;
  for (const json& a : (*grasps)["attempts"]) {
    absl::StatusOr<GraspOutcome> o = GraspOutcomeFromName(a.value("outcome", ""), "outcome");
    if (!o.ok()) {
      problem(std::string(o.status().message()));
      continue;
    }
    ++summary->labels[static_cast<int>(*o)];
    ++summary->grasp_labels;
    if (a.value("y", 0) != (*o == GraspOutcome::kSuccess ? 1 : -1))
      problem("attempt y disagrees with outcome");
    const json& g = a.value("g_px", json());
    const bool g_null =
        g.is_array() && g.size() == 2 && g[0].is_array() && g[0].size() == 2 && g[0][0].is_null();
    if (g_null != (*o == GraspOutcome::kInfeasible)) problem("g_px is NaN iff infeasible broken");
    if (!reasoner::DecisionFromJson(a.value("decision", json()).dump()).ok()) {
      problem("attempt decision does not parse under the reasoner's JSON contract");
    }
  }
  absl::StatusOr<std::string> lines = ReadText(dir / "templates.jsonl");
  if (!lines.ok()) return problem(std::string(lines.status().message()));
  std::istringstream in(*lines);
  std::string line;
  size_t n = 0;
  const json& meta = (*grasps)["templates"];
  while (std::getline(in, line)) {
    const json t = json::parse(line, nullptr, false);
    const std::string kind = n < meta.size() ? meta[n].value("kind", "") : "";
    ++n;
    if (t.is_discarded() || !t.contains("messages") || !t["messages"].is_array() ||
        t["messages"].empty() || t["messages"].back().value("role", "") != "assistant") {
      problem(
          absl::StrCat("templates line ", n, " is not a chat example ending with the assistant"));
      continue;
    }
    for (const json& m : t["messages"]) {
      if (!m.contains("content") || !m["content"].is_array()) continue;
      for (const json& part : m["content"]) {
        if (part.value("type", "") != "image_url") continue;
        const std::string url = part.at("image_url").value("url", "");
        if (!fs::exists(dir / url)) problem(absl::StrCat("templates line ", n, ": no image ", url));
      }
    }
    const std::string answer = t["messages"].back().value("content", "");
    if (kind == "judge") {
      if (!judger::VerdictFromJson(answer).ok())
        problem(absl::StrCat("templates line ", n, " verdict"));
    } else if (!reasoner::DecisionFromJson(answer).ok()) {
      problem(absl::StrCat("templates line ", n, " decision does not parse"));
    }
    ++summary->templates;
  }
  if (n != meta.size()) problem("templates.jsonl lines and grasps.json templates differ in number");
}

// The shards under root, sorted by index.
absl::StatusOr<std::vector<ShardInfo>> ListShards(const std::string& root,
                                                  DatasetSummary* summary) {
  std::error_code ec;
  if (!fs::is_directory(root, ec))
    return absl::NotFoundError(absl::StrCat("'", root, "' is not a directory"));
  std::vector<ShardInfo> shards;
  for (const fs::directory_entry& e : fs::directory_iterator(root)) {
    const std::string name = e.path().filename().string();
    if (!e.is_directory() || !absl::StartsWith(name, "shard-")) continue;
    ShardInfo s;
    s.dir = e.path();
    absl::StatusOr<json> j = ReadJson(e.path() / kShardFile);
    if (!j.ok()) {
      summary->problems.push_back(absl::StrCat(name, ": ", j.status().message()));
      continue;
    }
    try {
      s.shard = j->value("shard", -1);
      s.num_shards = j->value("num_shards", 0);
      s.config = j->value("config", json());
    } catch (const json::exception& e) {
      summary->problems.push_back(absl::StrCat(name, ": shard.json: ", e.what()));
      continue;
    }
    if (name != ShardDirName(s.shard, s.num_shards)) {
      summary->problems.push_back(
          absl::StrCat(name, ": shard.json says shard ", s.shard, " of ", s.num_shards));
    }
    shards.push_back(std::move(s));
  }
  std::sort(shards.begin(), shards.end(),
            [](const ShardInfo& a, const ShardInfo& b) { return a.shard < b.shard; });
  return shards;
}

}  // namespace

absl::StatusOr<DatasetSummary> Validate(const std::string& root) {
  DatasetSummary summary;
  ASSIGN_OR_RETURN(const std::vector<ShardInfo> shards, ListShards(root, &summary));
  if (shards.empty()) {
    summary.problems.push_back("no shard-* directories");
    return summary;
  }
  const json& config_json = shards[0].config;
  ASSIGN_OR_RETURN(const EngineConfig config, ConfigFromJson(config_json));
  const int n = shards[0].num_shards;
  summary.num_shards = n;
  std::set<int> present;
  for (const ShardInfo& s : shards) {
    if (s.config != config_json || s.num_shards != n) {
      summary.problems.push_back(
          absl::StrCat(s.dir.filename().string(), ": another config or shard count"));
    }
    if (!present.insert(s.shard).second)
      summary.problems.push_back(absl::StrCat("shard ", s.shard, " twice"));
  }
  for (int i = 0; i < n; ++i) {
    if (!present.count(i))
      summary.problems.push_back(absl::StrCat("shard ", i, " of ", n, " is missing"));
  }
  // Every sample once, in its own shard.
  std::map<std::int64_t, std::string> owner;
  std::set<std::int64_t> annotation_ids;
  for (const ShardInfo& s : shards) {
    const fs::path samples = s.dir / kSamplesDir;
    if (!fs::is_directory(samples)) continue;
    std::vector<fs::path> dirs;
    for (const fs::directory_entry& e : fs::directory_iterator(samples)) dirs.push_back(e.path());
    std::sort(dirs.begin(), dirs.end());
    for (const fs::path& d : dirs) {
      const std::string name = d.filename().string();
      std::int64_t k = 0;
      if (absl::StartsWith(name, kTmpPrefix) || !absl::SimpleAtoi(name, &k) ||
          name != SampleDirName(k)) {
        summary.problems.push_back(absl::StrCat(s.dir.filename().string(), ": stray entry '", name,
                                                "' (an interrupted sample?)"));
        continue;
      }
      if (k < 0 || k >= config.samples || k % n != s.shard) {
        summary.problems.push_back(
            absl::StrCat("sample ", k, " is in shard ", s.shard, " but belongs to shard ", k % n));
      }
      const auto [it, fresh] = owner.emplace(k, s.dir.filename().string());
      if (!fresh) {
        summary.problems.push_back(absl::StrCat("sample ", k, " is in both ", it->second, " and ",
                                                s.dir.filename().string()));
        continue;
      }
      // A file of the wrong shape is a finding, not a crash.
      try {
        ValidateSample(d, k, config, &annotation_ids, &summary);
      } catch (const json::exception& e) {
        summary.problems.push_back(
            absl::StrCat("sample ", k, ": malformed JSON field: ", e.what()));
      }
    }
  }
  summary.samples = static_cast<std::int64_t>(owner.size());
  if (summary.samples != config.samples) {
    summary.problems.push_back(
        absl::StrCat(summary.samples, " samples present of ", config.samples));
  }
  // The merged files, when present, must match the shards.
  if (fs::exists(fs::path(root) / "coco.json")) {
    absl::StatusOr<json> coco = ReadJson(fs::path(root) / "coco.json");
    if (!coco.ok()) {
      summary.problems.push_back(std::string(coco.status().message()));
    } else {
      try {
        std::set<std::int64_t> image_ids;
        for (const json& im : (*coco)["images"]) {
          if (!image_ids.insert(im.value("id", std::int64_t{-1})).second) {
            summary.problems.push_back("merged coco.json: duplicate image id");
          }
          if (!fs::exists(fs::path(root) / im.value("file_name", ""))) {
            summary.problems.push_back(
                absl::StrCat("merged coco.json: missing ", im.value("file_name", "")));
          }
        }
        if (static_cast<std::int64_t>(image_ids.size()) != summary.samples ||
            static_cast<std::int64_t>((*coco)["annotations"].size()) != summary.annotations) {
          summary.problems.push_back(
              "merged coco.json counts differ from the shards (re-run merge)");
        }
      } catch (const json::exception& e) {
        summary.problems.push_back(absl::StrCat("merged coco.json: ", e.what()));
      }
    }
  }
  return summary;
}

absl::StatusOr<DatasetSummary> Merge(const std::string& root) {
  // Validate the shards only: stale merged files are replaced below.
  for (const char* f : {"coco.json", "grasps.jsonl", "templates.jsonl", "dataset.json"}) {
    std::error_code ec;
    fs::remove(fs::path(root) / f, ec);
  }
  ASSIGN_OR_RETURN(DatasetSummary summary, Validate(root));
  if (!summary.problems.empty()) {
    std::vector<std::string> first(
        summary.problems.begin(),
        summary.problems.begin() + std::min<size_t>(5, summary.problems.size()));
    return absl::FailedPreconditionError(
        absl::StrCat(summary.problems.size(), " problems: ", absl::StrJoin(first, "; ")));
  }
  ASSIGN_OR_RETURN(const std::vector<ShardInfo> shards, ListShards(root, &summary));
  ASSIGN_OR_RETURN(const EngineConfig config, ConfigFromJson(shards[0].config));
  const int n = shards[0].num_shards;
  json images = json::array();
  json annotations = json::array();
  std::string grasps_text;
  std::string templates_text;
  for (std::int64_t k = 0; k < config.samples; ++k) {
    const std::string rel = absl::StrCat(ShardDirName(static_cast<int>(k % n), n), "/", kSamplesDir,
                                         "/", SampleDirName(k), "/");
    const fs::path dir = fs::path(root) / rel;
    ASSIGN_OR_RETURN(json coco, ReadJson(dir / "coco.json"));
    for (json im : coco["images"]) {
      im["file_name"] = rel + im["file_name"].get<std::string>();
      im["depth_file_name"] = rel + im["depth_file_name"].get<std::string>();
      images.push_back(im);
    }
    for (const json& a : coco["annotations"]) annotations.push_back(a);
    ASSIGN_OR_RETURN(json grasps, ReadJson(dir / "grasps.json"));
    grasps["sample_dir"] = rel;
    absl::StrAppend(&grasps_text, grasps.dump(), "\n");
    ASSIGN_OR_RETURN(const std::string lines, ReadText(dir / "templates.jsonl"));
    std::istringstream in(lines);
    std::string line;
    while (std::getline(in, line)) {
      json t = json::parse(line);
      for (json& m : t["messages"]) {
        if (!m["content"].is_array()) continue;
        for (json& part : m["content"]) {
          if (part.value("type", "") == "image_url") {
            part["image_url"]["url"] = rel + part["image_url"]["url"].get<std::string>();
          }
        }
      }
      absl::StrAppend(&templates_text, t.dump(), "\n");
    }
  }
  const json coco = {{"info", CocoInfo(config)},
                     {"licenses", json::array()},
                     {"images", images},
                     {"annotations", annotations},
                     {"categories", CocoCategories()}};
  json balance = json::object();
  for (int i = 0; i < kNumGraspOutcomes; ++i) {
    balance[GraspOutcomeName(static_cast<GraspOutcome>(i))] = summary.labels[i];
  }
  const json dataset = {{"config", ConfigJson(config)},
                        {"num_shards", n},
                        {"samples", summary.samples},
                        {"annotations", summary.annotations},
                        {"grasp_labels", summary.grasp_labels},
                        {"templates", summary.templates},
                        {"label_balance", balance}};
  const fs::path r(root);
  RETURN_IF_ERROR(WriteTextAtomically(r / "grasps.jsonl", grasps_text));
  RETURN_IF_ERROR(WriteTextAtomically(r / "templates.jsonl", templates_text));
  RETURN_IF_ERROR(WriteTextAtomically(r / "coco.json", coco.dump()));
  RETURN_IF_ERROR(WriteTextAtomically(r / "dataset.json", dataset.dump(1)));
  return summary;
}

}  // namespace clasp::data
