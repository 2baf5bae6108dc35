#include "services/coordinator/artifacts.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <tuple>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::coordinator {
namespace fs = std::filesystem;
// Insertion order, as in the summary (episode_summary.cc).
using json = nlohmann::ordered_json;

std::string AttemptStem(int object_index, int attempt) {
  return absl::StrCat("o", object_index, "-a", attempt);
}

absl::Status ValidateTaskId(const std::string& task_id) {
  if (task_id.empty()) return absl::InvalidArgumentError("task_id is required");
  if (task_id.size() > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("task_id must be at most 64 characters, got ", task_id.size()));
  }
  for (char c : task_id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '-' || c == '_';
    if (!ok) {
      return absl::InvalidArgumentError(
          absl::StrCat("task_id '", task_id,
                       "' has a character other than letters, digits, "
                       "'-' and '_'"));
    }
  }
  return absl::OkStatus();
}

namespace {

Verdict VerdictFromName(const std::string& name) {
  for (Verdict v : {Verdict::kSuccess, Verdict::kAdjustmentNeeded, Verdict::kObjectRemoved}) {
    if (name == VerdictName(v)) return v;
  }
  return Verdict::kUnspecified;
}

// Writes through a temporary file and a rename, so a reader never sees half a file.
bool WriteFileAtomic(const fs::path& path, const void* data, size_t size) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return false;
    out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
    if (!out) return false;
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  return !ec;
}

bool ReadFile(const fs::path& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  out->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  return true;
}

// PNG bytes of an RGB (3-channel) or grey (1-channel) image; empty on failure.
std::vector<uchar> EncodePng(const cv::Mat& image, int compression) {
  std::vector<uchar> png;
  try {
    cv::Mat out = image;
    if (image.channels() == 3) cv::cvtColor(image, out, cv::COLOR_RGB2BGR);
    cv::imencode(".png", out, png, {cv::IMWRITE_PNG_COMPRESSION, compression});
  } catch (const cv::Exception&) {
    png.clear();
  }
  return png;
}

cv::Mat ReadPng(const fs::path& path, bool colour) {
  try {
    cv::Mat m = cv::imread(path.string(), colour ? cv::IMREAD_COLOR : cv::IMREAD_GRAYSCALE);
    if (colour && !m.empty()) cv::cvtColor(m, m, cv::COLOR_BGR2RGB);
    return m;
  } catch (const cv::Exception&) {
    return {};
  }
}

json Point(const Eigen::Vector2d& p) { return json::array({p.x(), p.y()}); }
Eigen::Vector2d PointFrom(const json& j) {
  if (!j.is_array() || j.size() != 2) return Eigen::Vector2d::Zero();
  return {j[0].get<double>(), j[1].get<double>()};
}

json StoredToJson(const StoredAttempt& a) {
  json j;
  j["object_index"] = a.object_index;
  j["attempt"] = a.attempt;
  j["instruction"] = a.instruction;
  j["before_image_id"] = a.before_image_id;
  j["image_width_px"] = a.image_width_px;
  j["image_height_px"] = a.image_height_px;
  j["target_id"] = a.target_id;
  j["target_class"] = ObjectClassName(a.target_class);
  j["p1_px"] = Point(a.p1_px);
  j["p2_px"] = Point(a.p2_px);
  j["jaw_angle_rad"] = a.jaw_angle_rad;
  j["width_m"] = a.width_m;
  j["decision_score"] = a.decision_score;
  j["decision_rationale"] = a.decision_rationale;
  j["zone"] = a.zone;
  j["reason_only"] = a.reason_only;
  j["memory_size"] = a.memory_size;
  j["has_after"] = a.has_after;
  if (a.has_after) {
    j["after_image_id"] = a.after_image_id;
    j["target_seen"] = a.target_seen;
    j["placement_ok"] = a.placement_ok;
    j["judged"] = a.judged;
    j["verdict"] = VerdictName(a.verdict);
    j["verdict_rationale"] = a.verdict_rationale;
    j["final_finger_opening_m"] = a.final_finger_opening_m;
  }
  return j;
}

StoredAttempt StoredFromJson(const json& j) {
  StoredAttempt a;
  a.object_index = j.value("object_index", 0);
  a.attempt = j.value("attempt", 0);
  a.instruction = j.value("instruction", "");
  a.before_image_id = j.value("before_image_id", "");
  a.image_width_px = j.value("image_width_px", 0);
  a.image_height_px = j.value("image_height_px", 0);
  a.target_id = j.value("target_id", 0);
  a.target_class = ObjectClassFromName(j.value("target_class", "unknown"));
  if (j.contains("p1_px")) a.p1_px = PointFrom(j["p1_px"]);
  if (j.contains("p2_px")) a.p2_px = PointFrom(j["p2_px"]);
  a.jaw_angle_rad = j.value("jaw_angle_rad", 0.0);
  a.width_m = j.value("width_m", 0.0);
  a.decision_score = j.value("decision_score", 0.0);
  a.decision_rationale = j.value("decision_rationale", "");
  a.zone = j.value("zone", "");
  a.reason_only = j.value("reason_only", false);
  a.memory_size = j.value("memory_size", 0);
  a.has_after = j.value("has_after", false);
  a.after_image_id = j.value("after_image_id", "");
  a.target_seen = j.value("target_seen", false);
  a.placement_ok = j.value("placement_ok", false);
  a.judged = j.value("judged", false);
  a.verdict = VerdictFromName(j.value("verdict", ""));
  a.verdict_rationale = j.value("verdict_rationale", "");
  a.final_finger_opening_m = j.value("final_finger_opening_m", 0.0);
  return a;
}

json FinalTrackToJson(const FinalTrack& t) {
  json j;
  j["track_id"] = t.track_id;
  j["label"] = ObjectClassName(t.label);
  j["state"] = t.state;
  j["outcome"] = t.outcome;
  j["seen"] = t.seen;
  j["merged"] = t.merged;
  j["hidden_by"] = t.hidden_by;
  j["p_B_xy_m"] = Point(t.p_B_xy);
  j["attempts"] = t.attempts;
  return j;
}

FinalTrack FinalTrackFromJson(const json& j) {
  FinalTrack t;
  t.track_id = j.value("track_id", 0);
  t.label = ObjectClassFromName(j.value("label", std::string()));
  t.state = j.value("state", std::string());
  t.outcome = j.value("outcome", std::string());
  t.seen = j.value("seen", false);
  t.merged = j.value("merged", false);
  t.hidden_by = j.value("hidden_by", 0);
  if (j.contains("p_B_xy_m")) t.p_B_xy = PointFrom(j["p_B_xy_m"]);
  t.attempts = j.value("attempts", 0);
  return t;
}

// The final frame with every track's footprint outlined (green: placed, orange: elsewhere on
// the table, red: removed; dashed-looking thin outline for a merged track) and numbered.
cv::Mat AnnotateFinal(const FinalObservation& f) {
  cv::Mat out = f.rgb.clone();
  for (const FinalTrack& t : f.tracks) {
    if (t.mask.empty() || t.mask.size() != out.size() || t.mask.type() != CV_8UC1) continue;
    const cv::Scalar colour = t.outcome == "placed"       ? cv::Scalar(40, 200, 60)
                              : t.outcome == "not_placed" ? cv::Scalar(240, 160, 30)
                                                          : cv::Scalar(220, 40, 40);
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(t.mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    cv::drawContours(out, contours, -1, colour, t.merged ? 1 : 2);
    const cv::Rect box = cv::boundingRect(t.mask);
    cv::putText(out, absl::StrCat("#", t.track_id, " ", ObjectClassName(t.label)),
                cv::Point(box.x, std::max(10, box.y - 3)), cv::FONT_HERSHEY_SIMPLEX, 0.35, colour,
                1, cv::LINE_AA);
  }
  return out;
}

// Writes `image` as a PNG at `path`: the files written, 1 or 0 (an empty image, or a failed
// encode or write, writes none).
int PutPng(const fs::path& path, const cv::Mat& image, int compression) {
  if (image.empty()) return 0;
  const std::vector<uchar> png = EncodePng(image, compression);
  return !png.empty() && WriteFileAtomic(path, png.data(), png.size()) ? 1 : 0;
}

// Writes `j` (indented) at `path`: the files written, 1 or 0.
int PutJson(const fs::path& path, const json& j) {
  const std::string text = j.dump(2);
  return WriteFileAtomic(path, text.data(), text.size()) ? 1 : 0;
}

// An attempt's record as its "before" knows it.
StoredAttempt StoredFromBefore(const AttemptBefore& b) {
  StoredAttempt a;
  a.object_index = b.object_index;
  a.attempt = b.attempt;
  a.instruction = b.instruction;
  a.before_image_id = b.image_id;
  a.image_width_px = b.rgb.cols;
  a.image_height_px = b.rgb.rows;
  a.target_id = b.target_id;
  a.target_class = b.target_class;
  a.p1_px = b.decision.grasp.p1_px;
  a.p2_px = b.decision.grasp.p2_px;
  a.jaw_angle_rad = b.decision.grasp.angle_rad();
  a.width_m = b.decision.width_m;
  a.decision_score = b.decision.score;
  a.decision_rationale = b.decision.rationale;
  a.zone = b.zone;
  a.reason_only = b.reason_only;
  a.memory_size = b.memory_size;
  return a;
}

// Adds what Q showed to an attempt's record.
void AddAfter(const AttemptAfter& q, StoredAttempt* a) {
  a->has_after = true;
  a->after_image_id = q.image_id;
  a->target_seen = q.target_seen;
  a->placement_ok = q.placement_ok;
  a->judged = q.judged;
  a->verdict = q.verdict;
  a->verdict_rationale = q.rationale;
  a->final_finger_opening_m = q.final_finger_opening_m;
}

// final.json: the frame's id and size, the summary and every track.
json FinalToJson(const FinalObservation& f) {
  json j;
  j["image_id"] = f.image_id;
  j["image_width_px"] = f.rgb.cols;
  j["image_height_px"] = f.rgb.rows;
  j["summary"] = f.summary;
  j["tracks"] = json::array();
  for (const FinalTrack& t : f.tracks) j["tracks"].push_back(FinalTrackToJson(t));
  return j;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// ArtifactStore

absl::StatusOr<std::unique_ptr<ArtifactStore>> ArtifactStore::Open(const std::string& root,
                                                                   ArtifactStoreOptions options) {
  if (root.empty()) return absl::InvalidArgumentError("artifact root directory is empty");
  if (options.max_tasks < 1 || options.max_attempts_per_task < 1 || options.max_pending < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("artifact limits must be >= 1, got max_tasks=", options.max_tasks,
                     " max_attempts_per_task=", options.max_attempts_per_task,
                     " max_pending=", options.max_pending));
  }
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec) {
    return absl::InternalError(
        absl::StrCat("cannot create artifact directory ", root, ": ", ec.message()));
  }
  // Earlier tasks' directories, oldest first, count toward the retention bound.
  std::vector<std::pair<fs::file_time_type, std::string>> found;
  for (const fs::directory_entry& d : fs::directory_iterator(root, ec)) {
    const std::string name = d.path().filename().string();
    if (d.is_directory() && ValidateTaskId(name).ok()) {
      found.emplace_back(d.last_write_time(ec), name);
    }
  }
  std::sort(found.begin(), found.end());
  std::deque<std::string> existing;
  for (auto& [time, name] : found) existing.push_back(name);
  return std::unique_ptr<ArtifactStore>(new ArtifactStore(root, options, std::move(existing)));
}

ArtifactStore::ArtifactStore(std::string root, ArtifactStoreOptions options,
                             std::deque<std::string> existing_tasks)
    : root_(std::move(root)), options_(options), tasks_(std::move(existing_tasks)) {
  // Over the bound already (a smaller max_tasks than last time): trim now.
  std::error_code ec;
  while (static_cast<int>(tasks_.size()) > options_.max_tasks) {
    fs::remove_all(fs::path(root_) / tasks_.front(), ec);
    tasks_.pop_front();
  }
  writer_ = std::thread([this] { WriterLoop(); });
}

ArtifactStore::~ArtifactStore() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  work_cv_.notify_all();
  writer_.join();
}

void ArtifactStore::AdmitTaskLocked(const std::string& task_id) {
  if (std::find(tasks_.begin(), tasks_.end(), task_id) != tasks_.end()) return;
  tasks_.push_back(task_id);
  // The oldest tasks go; the writer deletes their directories.
  while (static_cast<int>(tasks_.size()) > options_.max_tasks) {
    Job remove;
    remove.remove_task = tasks_.front();
    attempts_per_task_.erase(tasks_.front());
    tasks_.pop_front();
    queue_.push_back(std::move(remove));
  }
}

void ArtifactStore::Enqueue(Job job, const std::string& task_id, int object_index, int attempt) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    const std::pair<int, int> key{object_index, attempt};
    const bool valid = !stopping_ && ValidateTaskId(task_id).ok() &&
                       ((object_index > 0 && attempt > 0) || job.final.has_value()) &&
                       static_cast<int>(queue_.size()) < options_.max_pending;
    bool admitted = false;
    if (valid && job.before) {
      AdmitTaskLocked(task_id);
      std::set<std::pair<int, int>>& kept = attempts_per_task_[task_id];
      if (kept.count(key) || static_cast<int>(kept.size()) < options_.max_attempts_per_task) {
        kept.insert(key);
        admitted = true;
      }
    } else if (valid && job.final) {
      AdmitTaskLocked(task_id);
      admitted = true;
    } else if (valid && job.after) {
      // An "after" is kept only with its "before".
      auto it = attempts_per_task_.find(task_id);
      admitted = it != attempts_per_task_.end() && it->second.count(key) > 0;
    }
    if (!admitted) {
      ++dropped_;
      return;
    }
    queue_.push_back(std::move(job));
  }
  work_cv_.notify_one();
}

void ArtifactStore::RecordBefore(AttemptBefore before) {
  const std::string task_id = before.task_id;
  const int obj = before.object_index, attempt = before.attempt;
  Job job;
  job.before = std::move(before);
  Enqueue(std::move(job), task_id, obj, attempt);
}

void ArtifactStore::RecordAfter(AttemptAfter after) {
  const std::string task_id = after.task_id;
  const int obj = after.object_index, attempt = after.attempt;
  Job job;
  job.after = std::move(after);
  Enqueue(std::move(job), task_id, obj, attempt);
}

void ArtifactStore::RecordFinal(FinalObservation final) {
  const std::string task_id = final.task_id;
  Job job;
  job.final = std::move(final);
  Enqueue(std::move(job), task_id, 0, 0);
}

void ArtifactStore::WriterLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    work_cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping with nothing left to write
    Job job = std::move(queue_.front());
    queue_.pop_front();
    writing_ = true;
    lock.unlock();
    Write(job);
    lock.lock();
    writing_ = false;
    if (queue_.empty()) idle_cv_.notify_all();
  }
}

void ArtifactStore::Write(const Job& job) {
  if (job.remove_task) {
    std::error_code ec;
    fs::remove_all(fs::path(root_) / *job.remove_task, ec);
    return;
  }
  int files = 0;
  if (job.before) files += WriteBefore(*job.before);
  if (job.after) {
    const std::optional<int> after_files = WriteAfter(*job.after);
    if (!after_files) return;  // its "before" was deleted: nothing written
    files += *after_files;
  }
  if (job.final) files += WriteFinal(*job.final);
  std::lock_guard<std::mutex> lock(mu_);
  written_files_ += files;
}

int ArtifactStore::WriteBefore(const AttemptBefore& b) const {
  const fs::path dir = fs::path(root_) / b.task_id;
  std::error_code ec;
  fs::create_directories(dir, ec);
  const std::string stem = AttemptStem(b.object_index, b.attempt);
  int files = PutPng(dir / (stem + "-before.png"), b.rgb, options_.png_compression);
  files += PutPng(dir / (stem + "-before-mask.png"), b.target_mask, options_.png_compression);
  files += PutJson(dir / (stem + ".json"), StoredToJson(StoredFromBefore(b)));
  return files;
}

std::optional<int> ArtifactStore::WriteAfter(const AttemptAfter& q) const {
  const fs::path dir = fs::path(root_) / q.task_id;
  const std::string stem = AttemptStem(q.object_index, q.attempt);
  std::string text;
  if (!ReadFile(dir / (stem + ".json"), &text)) return std::nullopt;  // its "before" was deleted
  const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return std::nullopt;
  StoredAttempt a = StoredFromJson(j);
  int files = PutPng(dir / (stem + "-after.png"), q.rgb, options_.png_compression);
  files += PutPng(dir / (stem + "-after-mask.png"), q.target_mask, options_.png_compression);
  AddAfter(q, &a);
  files += PutJson(dir / (stem + ".json"), StoredToJson(a));
  return files;
}

int ArtifactStore::WriteFinal(const FinalObservation& f) const {
  const fs::path dir = fs::path(root_) / f.task_id;
  std::error_code ec;
  fs::create_directories(dir, ec);
  int files = PutPng(dir / "final.png", f.rgb, options_.png_compression);
  if (!f.rgb.empty()) {
    files += PutPng(dir / "final-tracks.png", AnnotateFinal(f), options_.png_compression);
  }
  files += PutJson(dir / "final.json", FinalToJson(f));
  return files;
}

bool ArtifactStore::Flush(absl::Duration timeout) {
  std::unique_lock<std::mutex> lock(mu_);
  return idle_cv_.wait_for(lock, absl::ToChronoMilliseconds(timeout),
                           [&] { return queue_.empty() && !writing_; });
}

absl::StatusOr<std::vector<StoredAttempt>> ArtifactStore::Load(const std::string& task_id) const {
  if (absl::Status s = ValidateTaskId(task_id); !s.ok()) return s;
  std::vector<StoredAttempt> out;
  const fs::path dir = fs::path(root_) / task_id;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (const fs::directory_entry& f : fs::directory_iterator(dir, ec)) {
    const std::string name = f.path().filename().string();
    if (f.path().extension() != ".json" || !absl::StartsWith(name, "o")) continue;
    std::string text;
    if (!ReadFile(f.path(), &text)) continue;
    const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (!j.is_object()) continue;
    StoredAttempt a = StoredFromJson(j);
    const std::string stem = AttemptStem(a.object_index, a.attempt);
    a.before_rgb = ReadPng(dir / (stem + "-before.png"), true);
    a.before_mask = ReadPng(dir / (stem + "-before-mask.png"), false);
    if (a.has_after) {
      a.after_rgb = ReadPng(dir / (stem + "-after.png"), true);
      a.after_mask = ReadPng(dir / (stem + "-after-mask.png"), false);
    }
    out.push_back(std::move(a));
  }
  std::sort(out.begin(), out.end(), [](const StoredAttempt& x, const StoredAttempt& y) {
    return std::make_pair(x.object_index, x.attempt) < std::make_pair(y.object_index, y.attempt);
  });
  return out;
}

absl::StatusOr<std::optional<StoredFinal>> ArtifactStore::LoadFinal(
    const std::string& task_id) const {
  if (absl::Status s = ValidateTaskId(task_id); !s.ok()) return s;
  const fs::path dir = fs::path(root_) / task_id;
  std::string text;
  if (!ReadFile(dir / "final.json", &text)) return std::optional<StoredFinal>();
  const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return std::optional<StoredFinal>();
  StoredFinal f;
  f.image_id = j.value("image_id", std::string());
  f.image_width_px = j.value("image_width_px", 0);
  f.image_height_px = j.value("image_height_px", 0);
  f.summary = j.value("summary", std::string());
  if (j.contains("tracks") && j["tracks"].is_array()) {
    for (const json& t : j["tracks"]) f.tracks.push_back(FinalTrackFromJson(t));
  }
  f.rgb = ReadPng(dir / "final.png", true);
  return std::optional<StoredFinal>(std::move(f));
}

absl::Status ArtifactStore::Remove(const std::string& task_id) {
  if (absl::Status s = ValidateTaskId(task_id); !s.ok()) return s;
  Flush();
  std::lock_guard<std::mutex> lock(mu_);
  std::error_code ec;
  fs::remove_all(fs::path(root_) / task_id, ec);
  if (ec) {
    return absl::InternalError(
        absl::StrCat("cannot delete artifacts of ", task_id, ": ", ec.message()));
  }
  tasks_.erase(std::remove(tasks_.begin(), tasks_.end(), task_id), tasks_.end());
  attempts_per_task_.erase(task_id);
  return absl::OkStatus();
}

int64_t ArtifactStore::written_files() const {
  std::lock_guard<std::mutex> lock(mu_);
  return written_files_;
}

int64_t ArtifactStore::dropped() const {
  std::lock_guard<std::mutex> lock(mu_);
  return dropped_;
}

absl::StatusOr<std::vector<Artifact>> RenderTaskArtifacts(
    const EpisodeInfo& info, const std::vector<StoredAttempt>& attempts,
    const std::vector<TaskEvent>& events) {
  std::vector<Artifact> out;
  const auto add_png = [&](const StoredAttempt& a, const std::string& name,
                           const cv::Mat& image) -> absl::Status {
    if (image.empty()) return absl::OkStatus();
    const std::vector<uchar> png = EncodePng(image, 3);
    if (png.empty()) return absl::InternalError(absl::StrCat("cannot encode ", name, " as PNG"));
    out.push_back(
        {name, "image/png", std::string(png.begin(), png.end()), a.object_index, a.attempt});
    return absl::OkStatus();
  };
  for (const StoredAttempt& a : attempts) {
    const std::string stem = AttemptStem(a.object_index, a.attempt);
    if (absl::Status s = add_png(a, stem + "-before.png", AnnotateBefore(a)); !s.ok()) return s;
    if (absl::Status s = add_png(a, stem + "-after.png", AnnotateAfter(a)); !s.ok()) return s;
  }
  out.push_back({"summary.json", "application/json", EpisodeSummaryJson(info, attempts, events)});
  out.push_back({"summary.md", "text/markdown", EpisodeSummaryMarkdown(info, attempts, events)});
  return out;
}

}  // namespace clasp::coordinator
