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

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::coordinator {
namespace fs = std::filesystem;
// Insertion order: the summary reads top-down (task, attempts, verdicts, timings, events).
using json = nlohmann::ordered_json;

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
          absl::StrCat("task_id '", task_id, "' has a character other than letters, digits, "
                       "'-' and '_'"));
    }
  }
  return absl::OkStatus();
}

namespace {

std::string AttemptStem(int object_index, int attempt) {
  return absl::StrCat("o", object_index, "-a", attempt);
}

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

}  // namespace

// ---------------------------------------------------------------------------------------------
// ArtifactStore

absl::StatusOr<std::unique_ptr<ArtifactStore>> ArtifactStore::Open(const std::string& root,
                                                                   ArtifactStoreOptions options) {
  if (root.empty()) return absl::InvalidArgumentError("artifact root directory is empty");
  if (options.max_tasks < 1 || options.max_attempts_per_task < 1 || options.max_pending < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "artifact limits must be >= 1, got max_tasks=", options.max_tasks,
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
  return std::unique_ptr<ArtifactStore>(
      new ArtifactStore(root, options, std::move(existing)));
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
    const bool valid = !stopping_ && ValidateTaskId(task_id).ok() && object_index > 0 &&
                       attempt > 0 && static_cast<int>(queue_.size()) < options_.max_pending;
    bool admitted = false;
    if (valid && job.before) {
      AdmitTaskLocked(task_id);
      std::set<std::pair<int, int>>& kept = attempts_per_task_[task_id];
      if (kept.count(key) || static_cast<int>(kept.size()) < options_.max_attempts_per_task) {
        kept.insert(key);
        admitted = true;
      }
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
  std::error_code ec;
  if (job.remove_task) {
    fs::remove_all(fs::path(root_) / *job.remove_task, ec);
    return;
  }
  int files = 0;
  const auto put_png = [&](const fs::path& path, const cv::Mat& image) {
    if (image.empty()) return;
    const std::vector<uchar> png = EncodePng(image, options_.png_compression);
    if (!png.empty() && WriteFileAtomic(path, png.data(), png.size())) ++files;
  };
  const auto put_json = [&](const fs::path& path, const StoredAttempt& a) {
    const std::string text = StoredToJson(a).dump(2);
    if (WriteFileAtomic(path, text.data(), text.size())) ++files;
  };
  if (job.before) {
    const AttemptBefore& b = *job.before;
    const fs::path dir = fs::path(root_) / b.task_id;
    fs::create_directories(dir, ec);
    const std::string stem = AttemptStem(b.object_index, b.attempt);
    put_png(dir / (stem + "-before.png"), b.rgb);
    put_png(dir / (stem + "-before-mask.png"), b.target_mask);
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
    put_json(dir / (stem + ".json"), a);
  }
  if (job.after) {
    const AttemptAfter& q = *job.after;
    const fs::path dir = fs::path(root_) / q.task_id;
    const std::string stem = AttemptStem(q.object_index, q.attempt);
    std::string text;
    if (!ReadFile(dir / (stem + ".json"), &text)) return;  // its "before" was deleted
    const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (!j.is_object()) return;
    StoredAttempt a = StoredFromJson(j);
    put_png(dir / (stem + "-after.png"), q.rgb);
    put_png(dir / (stem + "-after-mask.png"), q.target_mask);
    a.has_after = true;
    a.after_image_id = q.image_id;
    a.target_seen = q.target_seen;
    a.placement_ok = q.placement_ok;
    a.judged = q.judged;
    a.verdict = q.verdict;
    a.verdict_rationale = q.rationale;
    a.final_finger_opening_m = q.final_finger_opening_m;
    put_json(dir / (stem + ".json"), a);
  }
  std::lock_guard<std::mutex> lock(mu_);
  written_files_ += files;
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
    if (f.path().extension() != ".json" || name.rfind('o', 0) != 0) continue;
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

absl::Status ArtifactStore::Remove(const std::string& task_id) {
  if (absl::Status s = ValidateTaskId(task_id); !s.ok()) return s;
  Flush();
  std::lock_guard<std::mutex> lock(mu_);
  std::error_code ec;
  fs::remove_all(fs::path(root_) / task_id, ec);
  if (ec) {
    return absl::InternalError(absl::StrCat("cannot delete artifacts of ", task_id, ": ",
                                            ec.message()));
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

// ---------------------------------------------------------------------------------------------
// Annotation

namespace {

// Colours, RGB order.
const cv::Scalar kMaskBefore(40, 220, 60);
const cv::Scalar kMaskAfter(40, 200, 230);
const cv::Scalar kJaw(255, 220, 0);
const cv::Scalar kPad(255, 255, 255);
const cv::Scalar kP1(255, 40, 40);
const cv::Scalar kP2(40, 90, 255);
const cv::Scalar kText(255, 255, 255);
const cv::Scalar kGood(60, 220, 60);
const cv::Scalar kWarn(255, 170, 0);
const cv::Scalar kBad(255, 60, 60);

// Sizes grow with the image so that 128 px and 1024 px frames both stay legible.
struct Scale {
  explicit Scale(const cv::Mat& image)
      : unit(std::max(1.0, std::min(image.cols, image.rows) / 256.0)),
        font(std::clamp(0.23 * unit, 0.33, 0.9)),
        thickness(std::max(1, static_cast<int>(std::lround(unit)))),
        text_thickness(font >= 0.8 ? 2 : 1),
        line_px(static_cast<int>(std::lround(44 * font))) {}
  double unit;
  double font;
  int thickness;  // lines and contours
  int text_thickness;
  int line_px;
};

// Hershey fonts draw ASCII only.
std::string Printable(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (unsigned char c : s) out.push_back(c >= 32 && c < 127 ? static_cast<char>(c) : '?');
  return out;
}

void TintMask(cv::Mat& image, const cv::Mat& mask, const cv::Scalar& colour, int thickness) {
  if (mask.empty() || mask.size() != image.size()) return;
  cv::Mat binary = mask > 127;
  cv::Mat tinted(image.size(), image.type(), colour);
  cv::Mat blended;
  cv::addWeighted(image, 0.55, tinted, 0.45, 0.0, blended);
  blended.copyTo(image, binary);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(binary, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  cv::drawContours(image, contours, -1, colour, thickness, cv::LINE_AA);
}

// A dark translucent band across the image from row y0 to y1.
void Band(cv::Mat& image, int y0, int y1) {
  y0 = std::clamp(y0, 0, image.rows);
  y1 = std::clamp(y1, 0, image.rows);
  if (y1 <= y0) return;
  cv::Mat roi = image.rowRange(y0, y1);
  cv::Mat dark(roi.size(), roi.type(), cv::Scalar(0, 0, 0));
  cv::addWeighted(roi, 0.35, dark, 0.65, 0.0, roi);
}

// Greedy word wrap to `width_px`; at most `max_lines`, the last one ending in "..." if cut.
std::vector<std::string> Wrap(const std::string& text, int width_px, double font, int thickness,
                              int max_lines) {
  std::vector<std::string> lines;
  std::string line;
  const auto fits = [&](const std::string& s) {
    int base = 0;
    return cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, font, thickness, &base).width <= width_px;
  };
  bool cut = false;
  for (absl::string_view word : absl::StrSplit(text, ' ', absl::SkipEmpty())) {
    std::string candidate = line.empty() ? std::string(word) : absl::StrCat(line, " ", word);
    if (fits(candidate) || line.empty()) {
      line = std::move(candidate);
      continue;
    }
    lines.push_back(line);
    line = std::string(word);
    if (static_cast<int>(lines.size()) == max_lines) {
      cut = true;
      break;
    }
  }
  if (!cut && !line.empty()) lines.push_back(line);
  if (static_cast<int>(lines.size()) > max_lines) {
    lines.resize(max_lines);
    cut = true;
  }
  if (cut && !lines.empty()) {
    std::string& last = lines.back();
    while (!last.empty() && !fits(last + "...")) last.pop_back();
    last += "...";
  }
  return lines;
}

void Text(cv::Mat& image, const std::string& s, cv::Point origin, const Scale& sc,
          const cv::Scalar& colour) {
  cv::putText(image, Printable(s), origin, cv::FONT_HERSHEY_SIMPLEX, sc.font, colour,
              sc.text_thickness, cv::LINE_AA);
}

cv::Point Px(const Eigen::Vector2d& p) {
  return {static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y()))};
}

}  // namespace

cv::Mat AnnotateBefore(const StoredAttempt& a) {
  if (a.before_rgb.empty()) return {};
  cv::Mat image = a.before_rgb.clone();
  const Scale sc(image);
  TintMask(image, a.before_mask, kMaskBefore, sc.thickness);

  // The jaw line through both contacts, and each jaw pad across it.
  const Eigen::Vector2d d = a.p2_px - a.p1_px;
  const Eigen::Vector2d along = d.norm() > 1e-9 ? Eigen::Vector2d(d / d.norm())
                                                : Eigen::Vector2d(std::cos(a.jaw_angle_rad),
                                                                  std::sin(a.jaw_angle_rad));
  const Eigen::Vector2d across(-along.y(), along.x());
  const double pad_half_px = 6.0 * sc.unit;
  const double overshoot_px = 8.0 * sc.unit;  // the open jaws reach past the contacts
  cv::line(image, Px(a.p1_px - overshoot_px * along), Px(a.p2_px + overshoot_px * along), kJaw,
           sc.thickness, cv::LINE_AA);
  for (const Eigen::Vector2d& p : {a.p1_px, a.p2_px}) {
    cv::line(image, Px(p - pad_half_px * across), Px(p + pad_half_px * across), kPad,
             sc.thickness + 1, cv::LINE_AA);
  }
  const int r = static_cast<int>(std::lround(3.0 * sc.unit));
  cv::circle(image, Px(a.p1_px), r, kP1, cv::FILLED, cv::LINE_AA);
  cv::circle(image, Px(a.p2_px), r, kP2, cv::FILLED, cv::LINE_AA);
  // Labels beside the pads, centred on the line across the jaw, clear of the pad and the dot.
  int base = 0;
  const cv::Size label = cv::getTextSize("p1", cv::FONT_HERSHEY_SIMPLEX, sc.font,
                                         sc.text_thickness, &base);
  const double reach = pad_half_px + 3.0 * sc.unit +
                       0.5 * std::hypot(label.width * across.x(), label.height * across.y());
  for (const auto& [p, name, colour] : {std::tuple{a.p1_px, "p1", kP1}, std::tuple{a.p2_px, "p2", kP2}}) {
    const Eigen::Vector2d c = p + reach * across;
    Text(image, name, {static_cast<int>(c.x() - label.width / 2.0),
                       static_cast<int>(c.y() + label.height / 2.0)},
         sc, colour);
  }

  // Caption: which attempt, and the decision.
  const std::string line1 =
      absl::StrFormat("object %d attempt %d: %s -> %s%s", a.object_index, a.attempt,
                      ObjectClassName(a.target_class), a.zone.empty() ? "no zone" : a.zone,
                      a.reason_only ? absl::StrFormat(" (re-reasoned, memory %d)", a.memory_size)
                                    : "");
  const std::string line2 = absl::StrFormat(
      "jaw %.1f deg, width %.1f mm, p1 (%.0f,%.0f) p2 (%.0f,%.0f)", a.jaw_angle_rad * 180 / M_PI,
      a.width_m * 1e3, a.p1_px.x(), a.p1_px.y(), a.p2_px.x(), a.p2_px.y());
  std::vector<std::pair<std::string, cv::Scalar>> caption;
  for (const std::string& l : Wrap(line1, image.cols - 8, sc.font, sc.text_thickness, 2)) {
    caption.emplace_back(l, kText);
  }
  for (const std::string& l : Wrap(line2, image.cols - 8, sc.font, sc.text_thickness, 2)) {
    caption.emplace_back(l, kJaw);
  }
  Band(image, 0, static_cast<int>(caption.size()) * sc.line_px + sc.line_px / 2);
  for (size_t i = 0; i < caption.size(); ++i) {
    Text(image, caption[i].first, {4, static_cast<int>(i + 1) * sc.line_px}, sc,
         caption[i].second);
  }
  return image;
}

cv::Mat AnnotateAfter(const StoredAttempt& a) {
  if (a.after_rgb.empty()) return {};
  cv::Mat image = a.after_rgb.clone();
  const Scale sc(image);
  if (a.target_seen) TintMask(image, a.after_mask, kMaskAfter, sc.thickness);

  // The outcome: PlacementOK first (then no judgement is needed), else the verdict.
  std::string outcome;
  cv::Scalar colour = kWarn;
  if (a.placement_ok) {
    outcome = absl::StrCat("PLACED in ", a.zone.empty() ? "the zone" : a.zone);
    colour = kGood;
  } else if (!a.target_seen) {
    outcome = "TARGET NOT SEEN after the attempt";
    colour = kBad;
  } else if (a.judged) {
    outcome = absl::StrCat("verdict ", VerdictName(a.verdict));
    colour = a.verdict == Verdict::kSuccess          ? kGood
             : a.verdict == Verdict::kObjectRemoved ? kBad
                                                    : kWarn;
  } else {
    outcome = "not placed, not judged";
  }
  outcome = absl::StrFormat("object %d attempt %d: %s (finger opening %.1f mm)", a.object_index,
                            a.attempt, outcome, a.final_finger_opening_m * 1e3);
  const std::vector<std::string> heading =
      Wrap(outcome, image.cols - 8, sc.font, sc.text_thickness, 2);
  const std::vector<std::string> lines =
      a.judged && !a.verdict_rationale.empty()
          ? Wrap(Printable(a.verdict_rationale), image.cols - 8, sc.font, sc.text_thickness,
                 std::clamp(image.rows / 3 / sc.line_px - 1, 2, 8))
          : std::vector<std::string>{};
  const int band_h =
      static_cast<int>(heading.size() + lines.size()) * sc.line_px + sc.line_px / 2;
  const int y0 = image.rows - band_h;
  Band(image, y0, image.rows);
  int row = 1;
  for (const std::string& l : heading) Text(image, l, {4, y0 + row++ * sc.line_px}, sc, colour);
  for (const std::string& l : lines) Text(image, l, {4, y0 + row++ * sc.line_px}, sc, kText);
  return image;
}

// ---------------------------------------------------------------------------------------------
// Summary

namespace {

double Seconds(const TaskEvent& e) {
  if (e.start == absl::InfinitePast() || e.end == absl::InfinitePast()) return 0.0;
  return absl::ToDoubleSeconds(e.end - e.start);
}

json SummaryJson(const EpisodeInfo& info, const std::vector<StoredAttempt>& attempts,
                 const std::vector<TaskEvent>& events) {
  json j;
  j["task_id"] = info.task_id;
  j["instruction"] = info.instruction;
  j["state"] = info.state;
  j["result"] = info.reason;
  j["policy"] = info.policy;
  j["robot"] = info.robot;
  j["max_attempts"] = info.max_attempts;
  json list = json::array();
  json verdicts = json::array();
  for (const StoredAttempt& a : attempts) {
    json x;
    const std::string stem = AttemptStem(a.object_index, a.attempt);
    x["object_index"] = a.object_index;
    x["attempt"] = a.attempt;
    x["target_id"] = a.target_id;
    x["target_class"] = ObjectClassName(a.target_class);
    x["zone"] = a.zone;
    x["reason_only"] = a.reason_only;
    x["memory_size"] = a.memory_size;
    x["decision"] = {{"p1_px", Point(a.p1_px)},
                     {"p2_px", Point(a.p2_px)},
                     {"center_px", Point(0.5 * (a.p1_px + a.p2_px))},
                     {"jaw_angle_rad", a.jaw_angle_rad},
                     {"width_m", a.width_m},
                     {"score", a.decision_score},
                     {"rationale", a.decision_rationale}};
    x["before_image_id"] = a.before_image_id;
    x["images"] = json::array({stem + "-before.png"});
    if (a.has_after) {
      x["after_image_id"] = a.after_image_id;
      x["images"].push_back(stem + "-after.png");
      x["target_seen_after"] = a.target_seen;
      x["placement_ok"] = a.placement_ok;
      x["judged"] = a.judged;
      x["final_finger_opening_m"] = a.final_finger_opening_m;
      if (a.judged) {
        x["verdict"] = VerdictName(a.verdict);
        x["verdict_rationale"] = a.verdict_rationale;
        verdicts.push_back(VerdictName(a.verdict));
      }
    }
    list.push_back(std::move(x));
  }
  j["attempts"] = std::move(list);
  // Without kept frames the verdicts come from the events: each attempt's last judgement,
  // unless the loop discarded it (ASYNC judged ahead and PlacementOK made it stale).
  if (attempts.empty()) {
    std::map<std::pair<int, int>, Verdict> judged;
    std::set<std::pair<int, int>> discarded;
    for (const TaskEvent& e : events) {
      const std::pair<int, int> key{e.object_index, e.attempt};
      if (e.stage == EventStage::kJudge && e.code == absl::StatusCode::kOk &&
          e.verdict != Verdict::kUnspecified) {
        judged[key] = e.verdict;
      } else if (e.stage == EventStage::kSpeculationDiscarded &&
                 e.decision.rfind("judgement discarded", 0) == 0) {
        discarded.insert(key);
      }
    }
    for (const auto& [key, verdict] : judged) {
      if (!discarded.count(key)) verdicts.push_back(VerdictName(verdict));
    }
  }
  j["verdicts"] = std::move(verdicts);
  j["attempts_kept"] = attempts.size();

  // Stage timings: totals per stage (motion phases per phase name), then every event.
  json stages = json::object();
  json ev = json::array();
  absl::Time first = absl::InfiniteFuture(), last = absl::InfinitePast();
  for (const TaskEvent& e : events) {
    const double s = Seconds(e);
    std::string key = EventStageName(e.stage);
    if (e.stage == EventStage::kMotionPhase) key = absl::StrCat("motion_phase:", e.decision);
    json& st = stages[key];
    if (st.is_null()) st = {{"count", 0}, {"total_s", 0.0}, {"max_s", 0.0}};
    st["count"] = st.value("count", 0) + 1;
    st["total_s"] = st.value("total_s", 0.0) + s;
    st["max_s"] = std::max(st.value("max_s", 0.0), s);
    if (e.start != absl::InfinitePast()) first = std::min(first, e.start);
    if (e.end != absl::InfinitePast()) last = std::max(last, e.end);
    json x = {{"sequence", e.sequence},       {"stage", EventStageName(e.stage)},
              {"object_index", e.object_index}, {"attempt", e.attempt},
              {"seconds", s},                   {"decision", e.decision},
              {"speculative", e.speculative},   {"status_code", static_cast<int>(e.code)}};
    if (e.verdict != Verdict::kUnspecified) x["verdict"] = VerdictName(e.verdict);
    if (!e.rationale.empty()) x["rationale"] = e.rationale;
    if (!e.message.empty()) x["message"] = e.message;
    ev.push_back(std::move(x));
  }
  j["stage_timings"] = std::move(stages);
  j["task_seconds"] = last > first ? absl::ToDoubleSeconds(last - first) : 0.0;
  j["events"] = std::move(ev);
  return j;
}

// Markdown table cells hold no newlines or pipes.
std::string Cell(const std::string& s) {
  std::string out;
  for (char c : s) out += c == '|' ? std::string("\\|") : c == '\n' ? std::string(" ") : std::string(1, c);
  return out;
}

}  // namespace

std::string EpisodeSummaryJson(const EpisodeInfo& info, const std::vector<StoredAttempt>& attempts,
                               const std::vector<TaskEvent>& events) {
  return SummaryJson(info, attempts, events).dump(2);
}

std::string EpisodeSummaryMarkdown(const EpisodeInfo& info,
                                   const std::vector<StoredAttempt>& attempts,
                                   const std::vector<TaskEvent>& events) {
  const json j = SummaryJson(info, attempts, events);
  std::ostringstream md;
  md << "# Task " << info.task_id << "\n\n";
  md << "- Instruction: \"" << info.instruction << "\"\n";
  md << "- State: " << info.state << (info.reason.empty() ? "" : " — " + info.reason) << "\n";
  md << "- Policy: " << info.policy << ", robot " << info.robot << ", max attempts "
     << info.max_attempts << "\n";
  md << absl::StrFormat("- Task time: %.2f s\n\n", j["task_seconds"].get<double>());
  md << "## Attempts\n\n";
  if (attempts.empty()) {
    md << "No frames were kept for this task.\n\n";
  } else {
    md << "| object | attempt | target | zone | p1 (px) | p2 (px) | jaw (deg) | width (mm) | "
          "outcome | rationale | images |\n";
    md << "|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const StoredAttempt& a : attempts) {
      const std::string stem = AttemptStem(a.object_index, a.attempt);
      std::string outcome = "no observation after";
      if (a.has_after) {
        outcome = a.placement_ok   ? "placed"
                  : !a.target_seen ? "target not seen"
                  : a.judged       ? VerdictName(a.verdict)
                                   : "not judged";
      }
      md << absl::StrFormat(
          "| %d | %d%s | %s #%d | %s | (%.1f, %.1f) | (%.1f, %.1f) | %.1f | %.1f | %s | %s | "
          "%s |\n",
          a.object_index, a.attempt, a.reason_only ? " (memory)" : "",
          ObjectClassName(a.target_class), a.target_id, a.zone.empty() ? "-" : a.zone,
          a.p1_px.x(), a.p1_px.y(), a.p2_px.x(), a.p2_px.y(), a.jaw_angle_rad * 180 / M_PI,
          a.width_m * 1e3, outcome, Cell(a.judged ? a.verdict_rationale : ""),
          absl::StrCat("![before](", stem, "-before.png)",
                       a.has_after ? absl::StrCat(" ![after](", stem, "-after.png)") : ""));
    }
    md << "\n";
  }
  md << "## Stage timings\n\n| stage | count | total (s) | max (s) |\n|---|---|---|---|\n";
  for (const auto& [stage, t] : j["stage_timings"].items()) {
    md << absl::StrFormat("| %s | %d | %.3f | %.3f |\n", stage, t["count"].get<int>(),
                          t["total_s"].get<double>(), t["max_s"].get<double>());
  }
  md << "\n## Events\n\n| # | stage | object | attempt | s | decision |\n|---|---|---|---|---|---|\n";
  for (const TaskEvent& e : events) {
    std::string decision = e.decision;
    if (e.verdict != Verdict::kUnspecified) absl::StrAppend(&decision, " [", VerdictName(e.verdict), "]");
    if (e.speculative) absl::StrAppend(&decision, " (speculative)");
    md << absl::StrFormat("| %d | %s | %d | %d | %.3f | %s |\n", e.sequence,
                          EventStageName(e.stage), e.object_index, e.attempt, Seconds(e),
                          Cell(decision));
  }
  return md.str();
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
    out.push_back({name, "image/png", std::string(png.begin(), png.end()), a.object_index,
                   a.attempt});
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
