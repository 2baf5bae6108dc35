#include "tools/eval/eval_report.h"

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::eval {
namespace {

constexpr ObjectClass kClasses[15] = {
    ObjectClass::kBanana,      ObjectClass::kDuck,         ObjectClass::kLego,
    ObjectClass::kPear,        ObjectClass::kTeddy,        ObjectClass::kCuboid,
    ObjectClass::kCylinder,    ObjectClass::kSemiCylinder, ObjectClass::kBall,
    ObjectClass::kTriangular,  ObjectClass::kHammer,       ObjectClass::kScissors,
    ObjectClass::kScrewdriver, ObjectClass::kSpatula,      ObjectClass::kPliers};
const char* const kAblationConfigs[4] = {"R", "R+J", "P+R+J", "P+R+H+J"};
constexpr Category kCategories[3] = {Category::kToys, Category::kBlocks, Category::kTools};

std::string Pct(double f) { return absl::StrFormat("%.1f%%", 100.0 * f); }
std::string PctN(int k, int n) { return n == 0 ? "–" : absl::StrFormat("%.1f%%", 100.0 * k / n); }

using Trials = std::vector<const TrialResult*>;

Trials Select(const std::vector<TrialResult>& all, const std::string& experiment,
              const std::string& config) {
  Trials out;
  for (const TrialResult& t : all) {
    if (t.spec.experiment == experiment && (config.empty() || t.spec.config == config)) {
      out.push_back(&t);
    }
  }
  return out;
}

Trials Where(const Trials& in, const std::function<bool(const TrialResult&)>& keep) {
  Trials out;
  for (const TrialResult* t : in) {
    if (keep(*t)) out.push_back(t);
  }
  return out;
}

ObjectClass TargetOf(const TrialResult& t) { return t.spec.scene_classes.front(); }

// Successes and trials; budget 0 = final, 1..3 = within that many attempts.
std::pair<int, int> Count(const Trials& trials, int budget) {
  int k = 0;
  for (const TrialResult* t : trials) {
    k += budget == 0 ? t->truth_success : t->success_within[budget - 1];
  }
  return {k, static_cast<int>(trials.size())};
}

std::string Rate(const Trials& trials, int budget = 0) {
  const auto [k, n] = Count(trials, budget);
  return PctN(k, n);
}

double Fraction(const Trials& trials, int budget = 0) {
  const auto [k, n] = Count(trials, budget);
  return n == 0 ? 0.0 : static_cast<double>(k) / n;
}

std::string Row(const std::vector<std::string>& cells) {
  return absl::StrCat("| ", absl::StrJoin(cells, " | "), " |\n");
}
std::string Rule(int n) {
  std::vector<std::string> cells(n, "---");
  return Row(cells);
}

std::vector<std::string> ConfigsOf(const std::vector<TrialResult>& all,
                                   const std::string& experiment) {
  std::vector<std::string> out;
  for (const TrialResult& t : all) {
    if (t.spec.experiment == experiment &&
        std::find(out.begin(), out.end(), t.spec.config) == out.end()) {
      out.push_back(t.spec.config);
    }
  }
  return out;
}

// --- charts ---------------------------------------------------------------------------------

const cv::Scalar kPalette[6] = {{180, 119, 31}, {14, 127, 255},  {44, 160, 44},
                                {40, 39, 214},  {189, 103, 148}, {75, 86, 140}};

void Text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.45,
          cv::Scalar colour = {20, 20, 20}) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

// Axes of a chart area; returns the plot rectangle.
cv::Rect Axes(cv::Mat& img, const std::string& title, const std::string& y_label, double y_max,
              int y_ticks) {
  const cv::Rect plot(70, 40, img.cols - 90, img.rows - 130);
  Text(img, absl::StrCat(title, "   [y: ", y_label, "]"), {70, 25}, 0.55);
  for (int i = 0; i <= y_ticks; ++i) {
    const int y = plot.y + plot.height - plot.height * i / y_ticks;
    cv::line(img, {plot.x, y}, {plot.x + plot.width, y}, {225, 225, 225}, 1);
    const double v = y_max * i / y_ticks;
    Text(img, y_max > 10.0 ? absl::StrFormat("%.0f", v) : absl::StrFormat("%.3g", v), {10, y + 4},
         0.4);
  }
  cv::rectangle(img, plot, {60, 60, 60}, 1);
  return plot;
}

void Legend(cv::Mat& img, const std::vector<std::string>& names, int y) {
  int x = 70;
  for (size_t i = 0; i < names.size(); ++i) {
    cv::rectangle(img, cv::Rect(x, y - 10, 12, 12), kPalette[i % 6], cv::FILLED);
    Text(img, names[i], {x + 16, y}, 0.45);
    x += 30 + 9 * static_cast<int>(names[i].size());
  }
}

cv::Mat GroupedBars(const std::string& title, const std::vector<std::string>& groups,
                    const std::vector<std::string>& series,
                    const std::vector<std::vector<double>>& values) {
  cv::Mat img(480, 1200, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Rect plot = Axes(img, title, "success", 1.0, 5);
  const double group_w = static_cast<double>(plot.width) / std::max<size_t>(1, groups.size());
  const double bar_w = 0.8 * group_w / std::max<size_t>(1, series.size());
  for (size_t g = 0; g < groups.size(); ++g) {
    const double x0 = plot.x + g * group_w + 0.1 * group_w;
    for (size_t s = 0; s < series.size(); ++s) {
      const double v = std::clamp(values[s][g], 0.0, 1.0);
      const int h = static_cast<int>(std::lround(v * plot.height));
      const cv::Rect bar(static_cast<int>(x0 + s * bar_w), plot.y + plot.height - h,
                         std::max(1, static_cast<int>(bar_w) - 1), h);
      cv::rectangle(img, bar, kPalette[s % 6], cv::FILLED);
    }
    cv::Point at(static_cast<int>(x0), plot.y + plot.height + 16);
    Text(img, groups[g].substr(0, 10), at, 0.38);
  }
  Legend(img, series, img.rows - 25);
  return img;
}

// Lines through (x, y) per series; x on a log axis when `log_x`.
cv::Mat Lines(const std::string& title, const std::string& y_label, const std::vector<double>& xs,
              const std::vector<std::string>& x_labels, bool log_x,
              const std::vector<std::string>& series, const std::vector<std::vector<double>>& ys,
              double y_max) {
  cv::Mat img(480, 900, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Rect plot = Axes(img, title, y_label, y_max, 5);
  const auto fx = [&](double x) {
    const double lo = log_x ? std::log(xs.front()) : xs.front();
    const double hi = log_x ? std::log(xs.back()) : xs.back();
    const double v = log_x ? std::log(x) : x;
    const double t = hi > lo ? (v - lo) / (hi - lo) : 0.5;
    return plot.x + static_cast<int>(std::lround((0.05 + 0.9 * t) * plot.width));
  };
  const auto fy = [&](double y) {
    return plot.y + plot.height - static_cast<int>(std::lround(y / y_max * plot.height));
  };
  for (size_t i = 0; i < xs.size(); ++i) {
    Text(img, x_labels[i], {fx(xs[i]) - 10, plot.y + plot.height + 18}, 0.4);
  }
  for (size_t s = 0; s < series.size(); ++s) {
    for (size_t i = 0; i < xs.size(); ++i) {
      const cv::Point p(fx(xs[i]), fy(ys[s][i]));
      cv::circle(img, p, 4, kPalette[s % 6], cv::FILLED, cv::LINE_AA);
      if (i > 0) {
        cv::line(img, {fx(xs[i - 1]), fy(ys[s][i - 1])}, p, kPalette[s % 6], 2, cv::LINE_AA);
      }
    }
  }
  Legend(img, series, img.rows - 25);
  return img;
}

// One episode: the first before-frame with the first decision's contacts, beside the final
// frame, captioned with what the loop said and what the ground truth says.
cv::Mat Episode(const TrialResult& t) {
  cv::Mat before, after;
  cv::cvtColor(t.before_rgb, before, cv::COLOR_RGB2BGR);
  cv::cvtColor(t.after_rgb.empty() ? t.before_rgb : t.after_rgb, after, cv::COLOR_RGB2BGR);
  const ImageGrasp& g = t.first_decision.grasp;
  const cv::Point p1(static_cast<int>(g.p1_px.x()), static_cast<int>(g.p1_px.y()));
  const cv::Point p2(static_cast<int>(g.p2_px.x()), static_cast<int>(g.p2_px.y()));
  if (t.attempts_used > 0) {  // no decision, no contacts to draw
    cv::line(before, p1, p2, {0, 255, 255}, 2, cv::LINE_AA);
    cv::circle(before, p1, 5, {0, 0, 255}, 2, cv::LINE_AA);
    cv::circle(before, p2, 5, {255, 0, 0}, 2, cv::LINE_AA);
  }
  cv::Mat canvas(before.rows + 70, before.cols + after.cols + 10, CV_8UC3,
                 cv::Scalar(255, 255, 255));
  before.copyTo(canvas(cv::Rect(0, 0, before.cols, before.rows)));
  after.copyTo(canvas(cv::Rect(before.cols + 10, 0, after.cols, after.rows)));
  Text(canvas,
       absl::StrFormat("%s %s | %s | seed %d | attempts %d", t.spec.experiment, t.spec.config,
                       TrialInstruction(t.spec), static_cast<int>(t.spec.seed), t.attempts_used),
       {5, before.rows + 22}, 0.5);
  Text(canvas,
       absl::StrFormat("loop: %s   ground truth: %s (IoU %.2f)%s",
                       t.claimed_success ? "SUCCEEDED" : "failed",
                       t.truth_success ? "in its zone" : "NOT in its zone", t.iou,
                       t.error.empty() ? "" : absl::StrCat("  error: ", t.error.substr(0, 60))),
       {5, before.rows + 50}, 0.5,
       t.claimed_success != t.truth_success ? cv::Scalar(0, 0, 200) : cv::Scalar(20, 20, 20));
  return canvas;
}

absl::Status WriteFile(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (!f) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string SceneText(const TrialSpec& s) {
  std::vector<std::string> names;
  for (ObjectClass c : s.scene_classes) names.push_back(ObjectClassName(c));
  return absl::StrJoin(names, "+");
}

}  // namespace

const char* const kConfusionRows[3] = {"placed in its zone", "on the table, not placed",
                                       "off the table"};
const char* const kConfusionCols[5] = {"loop: placed (PlacementOK)", "judger: SUCCESS",
                                       "judger: ADJUSTMENT_NEEDED", "judger: OBJECT_REMOVED",
                                       "target not seen"};

double ClaimTally::FalseSuccessRate() const {
  return claimed_success == 0 ? 0.0 : static_cast<double>(claimed_not_true) / claimed_success;
}

ClaimTally TallyClaims(const std::vector<TrialResult>& trials) {
  ClaimTally c;
  for (const TrialResult& t : trials) {
    ++c.trials;
    c.errors += !t.error.empty();
    c.truth_success += t.truth_success;
    c.claimed_success += t.claimed_success;
    c.claimed_not_true += t.claimed_success && !t.truth_success;
    c.true_not_claimed += t.truth_success && !t.claimed_success;
  }
  return c;
}

int Confusion::Total() const {
  int n = 0;
  for (const auto& row : counts) {
    for (int v : row) n += v;
  }
  return n;
}

Confusion JudgerConfusion(const std::vector<TrialResult>& trials) {
  Confusion c;
  for (const TrialResult& t : trials) {
    for (const AttemptRow& a : t.attempts) {
      if (!a.truth_known) continue;
      const int row = a.truth.removed ? 2 : (a.truth.in_correct_zone ? 0 : 1);
      int col = 4;
      if (a.claimed_placed) {
        col = 0;
      } else if (a.judged) {
        col = a.verdict == Verdict::kSuccess            ? 1
              : a.verdict == Verdict::kAdjustmentNeeded ? 2
              : a.verdict == Verdict::kObjectRemoved    ? 3
                                                        : 4;
      }
      ++c.counts[row][col];
    }
  }
  return c;
}

double SuccessRate(const std::vector<TrialResult>& trials, int budget) {
  Trials all;
  for (const TrialResult& t : trials) all.push_back(&t);
  return Fraction(all, budget);
}

const std::map<std::string, std::array<double, 16>>& PaperFigures::TableIII() {
  static const auto* table = new std::map<std::string, std::array<double, 16>>{
      {"R", {.10, 1, 1, .40, 1, .20, .90, .90, 1, 1, .10, .20, .50, 0, .60, .593}},
      {"R+J", {.10, 1, 1, .40, .80, .30, .80, .90, 1, 1, .40, .30, .60, 0, .60, .613}},
      {"P+R+J", {.20, 1, 1, .40, .90, .80, 1, 1, 1, 1, .10, 0, .20, .20, .80, .640}},
      {"P+R+H+J", {.60, 1, 1, .80, .90, 1, 1, 1, 1, 1, .20, .50, .70, .30, 1, .800}}};
  return *table;
}

const std::map<std::string, std::array<double, 4>>& PaperFigures::TableII() {
  static const auto* table = new std::map<std::string, std::array<double, 4>>{
      {"Qwen3-VL", {.92, .784, .464, .7227}},         {"Doubao-Seed", {.88, .66, .52, .6867}},
      {"AffordanceNet", {1.0, .72, .54, .7533}},      {"AnyGrasp", {.632, .624, .44, .5653}},
      {"CLASP (w/o pretrain)", {.86, 1.0, .54, .80}}, {"CLASP (ours)", {1.0, .84, .77, .87}}};
  return *table;
}

const std::map<std::string, std::array<double, 4>>& PaperFigures::TableV() {
  static const auto* table =
      new std::map<std::string, std::array<double, 4>>{{"Qwen3-VL", {.75, .50, .60, .6333}},
                                                       {"Doubao-Seed", {.4833, .5833, .30, .4667}},
                                                       {"CLASP (ours)", {.85, .70, .8667, .8333}}};
  return *table;
}

std::string RenderMarkdown(const ReportInput& in) {
  std::ostringstream md;
  md << "# clasp-eval results\n\n";
  md << "Command: `" << in.command << "`\n\n";
  md << "Sensing profile: **" << in.profile << "**; started " << in.started_utc << "; wall time "
     << absl::StrFormat("%.0f s", in.wall_s) << " with -j" << in.jobs
     << "; load average at the end: " << in.load_average << ".\n\n";
  md << "Every success figure below is the simulator's ground truth after the loop "
        "(ScorePlacement: the object's footprint centre in its category's zone, resting), "
        "never the loop's own verdict; the loop's verdicts are compared with it in the last "
        "section. Trials are seeded: the same command gives the same scenes and decisions. "
        "The paper's figures (ManiSkill, fine-tuned VLM reasoner and judger) are printed beside "
        "ours (ODE simulator, analytic reasoner, geometric perception) for layout, not as a "
        "like-for-like comparison.\n\n";

  // Table III.
  const Trials ablation = Select(in.trials, "ablation", "");
  if (!ablation.empty()) {
    md << "## Component ablation (paper Table III)\n\n";
    md << "Pick-and-place of the named object in a cluttered scene (target + 2–4 other "
          "classes), maximum 3 attempts; success = ground truth in the correct zone. "
       << in.trials_per_object << " trial(s) per object and configuration.\n\n";
    std::vector<std::string> header = {"Config"};
    for (ObjectClass c : kClasses) header.push_back(ObjectClassName(c));
    header.push_back("Total");
    md << Row(header) << Rule(static_cast<int>(header.size()));
    for (const char* config : kAblationConfigs) {
      const Trials rows = Select(in.trials, "ablation", config);
      if (rows.empty()) continue;
      std::vector<std::string> ours = {absl::StrCat("**", config, "** (ours)")};
      for (ObjectClass c : kClasses) {
        ours.push_back(Rate(Where(rows, [c](const TrialResult& t) { return TargetOf(t) == c; })));
      }
      ours.push_back(absl::StrCat("**", Rate(rows), "**"));
      md << Row(ours);
      const auto& paper = PaperFigures::TableIII().at(config);
      std::vector<std::string> theirs = {absl::StrCat(config, " (paper)")};
      for (double v : paper) theirs.push_back(Pct(v));
      md << Row(theirs);
    }
    md << "\nSwitches (what each letter turns on here; R is always on):\n\n"
          "- **R** — the analytic reasoner: antipodal candidates in the friction cone, energy "
          "E = 0.6·E_geo + 0.4·E_sem with the class's functional affordance, constraint "
          "predicates. Without J the judger stage answers SUCCESS without looking, so no "
          "diagnosis reaches the reasoner; the loop still retries from the after-frame.\n"
          "- **J** — the judger's verdict and rationale enter the feedback memory F: the "
          "reasoner rejects grasps within 8 mm / 15° of a failed one (mapped through the "
          "object frame) and an OBJECT_REMOVED verdict ends the object.\n"
          "- **H** — the judger's bounded correction (Failure → Shift → Execute → Check: shift "
          "≤ 2 cm, rotate ≤ 0.5 rad, width ≤ 1 cm) steers the next grasp; without H the "
          "correction is zeroed and only the failed-grasp memory remains.\n"
          "- **P** — the perception prior from depth: the reasoner sees the depth image (top "
          "surface, face tilt for the 3D friction cone, closing height). Without P it gets the "
          "masks, classes and 3D centroids only (the controller still gets depth for "
          "Pix2Base).\n\n";

    md << "### Success vs attempt budget (paper Fig. \"Pick success rates of different "
          "attempts\")\n\n";
    md << "Budget k's figure is the ground truth after the last attempt executed within the "
          "first k of the 3-attempt run: exact, because the loop's decisions up to attempt k do "
          "not depend on the budget (M is only the loop bound).\n\n";
    md << Row({"Config", "M = 1", "M = 2", "M = 3"}) << Rule(4);
    for (const char* config : kAblationConfigs) {
      const Trials rows = Select(in.trials, "ablation", config);
      if (rows.empty()) continue;
      md << Row({config, Rate(rows, 1), Rate(rows, 2), Rate(rows, 3)});
    }
    const Trials full = Select(in.trials, "ablation", "P+R+H+J");
    md << "\nBy category, P+R+H+J (paper: Toy 66.0/70.5/73.0 %, Block 85.5/87.5/89.0 %, Tool "
          "27.5/29.5/33.0 %):\n\n";
    md << Row({"Category", "M = 1", "M = 2", "M = 3"}) << Rule(4);
    for (Category cat : kCategories) {
      const Trials rows =
          Where(full, [cat](const TrialResult& t) { return CategoryOf(TargetOf(t)) == cat; });
      md << Row({CategoryName(cat), Rate(rows, 1), Rate(rows, 2), Rate(rows, 3)});
    }
    md << "\n";
  }

  // Table II.
  const std::vector<std::string> methods = ConfigsOf(in.trials, "methods");
  if (!methods.empty()) {
    md << "## Method comparison (paper's method table)\n\n";
    md << "Same scenes and seeds for every method; maximum 3 attempts; ground-truth "
          "success.\n\n";
    md << Row({"Method", "Toys", "Blocks", "Tools", "Overall", "trials"}) << Rule(6);
    for (const std::string& m : methods) {
      const Trials rows = Select(in.trials, "methods", m);
      std::vector<std::string> cells = {m};
      for (Category cat : kCategories) {
        cells.push_back(Rate(
            Where(rows, [cat](const TrialResult& t) { return CategoryOf(TargetOf(t)) == cat; })));
      }
      cells.push_back(absl::StrCat("**", Rate(rows), "**"));
      cells.push_back(absl::StrCat(rows.size()));
      md << Row(cells);
    }
    for (const auto& [name, v] : PaperFigures::TableII()) {
      md << Row({absl::StrCat(name, " (paper)"), Pct(v[0]), Pct(v[1]), Pct(v[2]), Pct(v[3]), ""});
    }
    md << "\n- **clasp**: P+R+H+J with the default (geometric RGB-D) perception.\n"
          "- **clasp + oracle perception**: the same with the simulator's instance masks and "
          "labels instead of perception.\n"
          "- **centroid + principal axis**: the jaws centred on the mask centroid, closing "
          "across the principal axis (what an end-to-end VLM point typically gives); zone and "
          "loop as clasp.\n"
          "- **geometry-only antipodal**: the same antipodal search with λ_sem = 0 (no "
          "functional affordance; AnyGrasp-like, no semantics in the grasp).\n\n";
  }

  // Table V.
  Trials cat_source = Select(in.trials, "methods", "clasp");
  std::string cat_from = "the method comparison's clasp trials";
  if (cat_source.empty()) {
    cat_source = Select(in.trials, "ablation", "P+R+H+J");
    cat_from = "the ablation's P+R+H+J trials";
  }
  const Trials sorts = Select(in.trials, "sort", "");
  if (!cat_source.empty() || !sorts.empty()) {
    md << "## Categorisation (paper Table V)\n\n";
    if (!cat_source.empty()) {
      md << "Pick-and-place into the category's zone, from " << cat_from
         << ". Zone chosen = the first decision's zone is the target's category's; placement "
            "IoU = |A_obj ∩ A_zone| / |A_obj ∪ A_zone| of the object's footprint with its "
            "zone (simulator ground truth), mean over trials.\n\n";
      md << Row({"", "Toys", "Tools", "Blocks", "Total"}) << Rule(5);
      const Category order[3] = {Category::kToys, Category::kTools, Category::kBlocks};
      std::vector<std::string> success = {"success (ours)"}, zone = {"zone chosen correctly"},
                               iou = {"mean placement IoU"};
      for (int i = 0; i <= 3; ++i) {
        const Trials rows = i == 3 ? cat_source : Where(cat_source, [&](const TrialResult& t) {
          return CategoryOf(TargetOf(t)) == order[i];
        });
        success.push_back(Rate(rows));
        int zk = 0;
        double iou_sum = 0.0;
        for (const TrialResult* t : rows) {
          zk += t->chosen_zone == t->correct_zone;
          iou_sum += t->iou;
        }
        zone.push_back(PctN(zk, static_cast<int>(rows.size())));
        iou.push_back(rows.empty() ? "–" : absl::StrFormat("%.3f", iou_sum / rows.size()));
      }
      md << Row(success) << Row(zone) << Row(iou);
      for (const auto& [name, v] : PaperFigures::TableV()) {
        md << Row({absl::StrCat(name, " (paper)"), Pct(v[0]), Pct(v[1]), Pct(v[2]), Pct(v[3])});
      }
      md << "\n";
    }
    if (!sorts.empty()) {
      int all_placed = 0, objects = 0, placed = 0;
      double iou_sum = 0.0;
      for (const TrialResult* t : sorts) {
        all_placed += t->truth_success;
        objects += t->objects_total;
        placed += t->objects_placed;
        iou_sum += t->iou;
      }
      md << "Whole sort-the-table tasks (\"put every object in its zone\"):\n\n";
      md << Row({"tasks", "every object in its zone", "objects placed", "mean IoU"}) << Rule(4);
      md << Row({absl::StrCat(sorts.size()), PctN(all_placed, static_cast<int>(sorts.size())),
                 absl::StrCat(placed, " / ", objects, " (", PctN(placed, objects), ")"),
                 absl::StrFormat("%.3f", iou_sum / sorts.size())});
      md << "\n";
    }
  }

  // Table IV.
  if (!in.latency.empty()) {
    md << "## Latency (paper Table IV) vs modelled VLM delay\n\n";
    md << "The coordinator benchmark's model (bench/coordinator/latency_bench.cc): "
          "sort-the-table over 15 objects on fake stages, capture 0.2 s, perception U(1, 3) s, "
          "arm 16 s a pick + 3 s sleep, every third object missing once and every fifth twice; "
          "the reasoner and the judger wait the modelled VLM delay per call. Model seconds.\n\n";
    md << Row({"VLM delay (s/call)", "streaming total", "async total", "change",
               "streaming "
               "mean/object",
               "async mean/object", "streaming var", "async var",
               "same "
               "decisions"})
       << Rule(9);
    for (const LatencyPoint& p : in.latency) {
      md << Row(
          {absl::StrFormat("%.2f", p.vlm_delay_s), absl::StrFormat("%.1f", p.streaming_total_s),
           absl::StrFormat("%.1f", p.async_total_s),
           absl::StrFormat("%+.1f%%", 100.0 * (p.async_total_s - p.streaming_total_s) /
                                          std::max(1e-9, p.streaming_total_s)),
           absl::StrFormat("%.1f", p.streaming_mean_s), absl::StrFormat("%.1f", p.async_mean_s),
           absl::StrFormat("%.1f", p.streaming_var_s2), absl::StrFormat("%.1f", p.async_var_s2),
           p.same_decisions ? "yes" : "NO"});
    }
    md << Row({"paper", "1613.3", "970.9", "−39.8%", "107.6", "64.7", "1353.3", "547.8", ""});
    md << "\n";
  }

  // Verdicts vs truth.
  md << "## The system's own verdicts beside ground truth\n\n";
  md << Row({"experiment", "config", "trials", "ground-truth success", "loop said SUCCEEDED",
             "said SUCCEEDED, was not", "false-success rate", "placed, loop said failed",
             "ended with an error"})
     << Rule(9);
  std::vector<std::pair<std::string, std::string>> groups;
  for (const TrialResult& t : in.trials) {
    const auto key = std::make_pair(t.spec.experiment, t.spec.config);
    if (std::find(groups.begin(), groups.end(), key) == groups.end()) groups.push_back(key);
  }
  for (const auto& [experiment, config] : groups) {
    std::vector<TrialResult> rows;
    for (const TrialResult* t : Select(in.trials, experiment, config)) rows.push_back(*t);
    const ClaimTally c = TallyClaims(rows);
    md << Row({experiment, config, absl::StrCat(c.trials), PctN(c.truth_success, c.trials),
               absl::StrCat(c.claimed_success), absl::StrCat(c.claimed_not_true),
               c.claimed_success == 0 ? "–" : Pct(c.FalseSuccessRate()),
               absl::StrCat(c.true_not_claimed), absl::StrCat(c.errors)});
  }
  std::vector<TrialResult> judged;
  for (const TrialResult& t : in.trials) {
    if (t.spec.judger && t.spec.faults.empty() && !t.spec.sort) judged.push_back(t);
  }
  const Confusion conf = JudgerConfusion(judged);
  md << "\n\"Ended with an error\": the loop stopped the task with an error status (e.g. "
        "the reasoner's FAILED_PRECONDITION \"no feasible grasp\", a controller refusal); "
        "counted as a failure in every rate above.\n";
  md << "\nPer attempt, configurations with the real judger (J on, no planted fault): the "
        "ground truth after the attempt (rows) against what the system concluded "
        "(columns). The judger is asked only when the loop's PlacementOK did not hold.\n\n";
  std::vector<std::string> header = {"ground truth \\ system"};
  for (const char* col : kConfusionCols) header.push_back(col);
  md << Row(header) << Rule(6);
  for (int r = 0; r < 3; ++r) {
    std::vector<std::string> cells = {kConfusionRows[r]};
    for (int c = 0; c < 5; ++c) cells.push_back(absl::StrCat(conf.counts[r][c]));
    md << Row(cells);
  }
  md << "\n";
  if (!in.notes.empty()) {
    md << "## Notes\n\n";
    for (const std::string& n : in.notes) md << "- " << n << "\n";
    md << "\n";
  }
  md << "Files: `trials.csv` and `trials.json` (one record per trial, with every attempt), "
        "`latency.csv`, `success_by_object.png`, `success_vs_attempts.png`, "
        "`latency_vs_vlm_delay.png`, `episodes/*.jpg`.\n";
  return md.str();
}

absl::Status WriteResults(const std::string& dir, const ReportInput& in, int episode_images) {
  ::mkdir(dir.c_str(), 0755);
  const std::string episodes = dir + "/episodes";
  ::mkdir(episodes.c_str(), 0755);
  struct stat st {};
  if (::stat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) {
    return absl::InvalidArgumentError(absl::StrCat("--out: cannot create directory ", dir));
  }
  // Markdown.
  if (auto s = WriteFile(dir + "/README.md", RenderMarkdown(in)); !s.ok()) return s;

  // CSV and JSON, one record per trial.
  std::ostringstream csv;
  csv << "experiment,config,method,oracle_perception,perception_prior,judger,heuristic,faults,"
         "profile,task,target,scene,seed,max_attempts,truth_success,claimed_success,"
         "success_m1,success_m2,success_m3,iou,removed,attempts_used,chosen_zone,correct_zone,"
         "objects_total,objects_placed,elapsed_s,error,summary\n";
  nlohmann::json json = nlohmann::json::array();
  for (const TrialResult& t : in.trials) {
    const TrialSpec& s = t.spec;
    std::vector<std::string> faults;
    for (Fault f : s.faults) faults.push_back(absl::StrCat(static_cast<int>(f)));
    csv << absl::StrJoin(std::vector<std::string>{s.experiment,
                                                  CsvField(s.config),
                                                  MethodName(s.method),
                                                  absl::StrCat(s.oracle_perception),
                                                  absl::StrCat(s.perception_prior),
                                                  absl::StrCat(s.judger),
                                                  absl::StrCat(s.heuristic),
                                                  absl::StrJoin(faults, ";"),
                                                  SensingProfileName(s.profile),
                                                  s.sort ? "sort" : "pick",
                                                  ObjectClassName(s.scene_classes.front()),
                                                  SceneText(s),
                                                  absl::StrCat(s.seed),
                                                  absl::StrCat(s.max_attempts),
                                                  absl::StrCat(t.truth_success),
                                                  absl::StrCat(t.claimed_success),
                                                  absl::StrCat(t.success_within[0]),
                                                  absl::StrCat(t.success_within[1]),
                                                  absl::StrCat(t.success_within[2]),
                                                  absl::StrFormat("%.4f", t.iou),
                                                  absl::StrCat(t.removed),
                                                  absl::StrCat(t.attempts_used),
                                                  t.chosen_zone,
                                                  t.correct_zone,
                                                  absl::StrCat(t.objects_total),
                                                  absl::StrCat(t.objects_placed),
                                                  absl::StrFormat("%.2f", t.elapsed_s),
                                                  CsvField(t.error),
                                                  CsvField(t.summary)},
                         ",")
        << "\n";
    nlohmann::json attempts = nlohmann::json::array();
    for (const AttemptRow& a : t.attempts) {
      nlohmann::json j = {{"attempt", a.attempt},
                          {"executed", a.executed},
                          {"execution_success", a.execution_success},
                          {"claimed_placed", a.claimed_placed},
                          {"judged", a.judged},
                          {"verdict", VerdictName(a.verdict)},
                          {"zone", a.zone}};
      if (a.truth_known) {
        j["truth"] = {{"in_correct_zone", a.truth.in_correct_zone},
                      {"removed", a.truth.removed},
                      {"iou", a.truth.iou}};
      }
      attempts.push_back(j);
    }
    json.push_back(
        {{"experiment", s.experiment},
         {"config", s.config},
         {"method", MethodName(s.method)},
         {"oracle_perception", s.oracle_perception},
         {"components",
          {{"P", s.perception_prior}, {"R", true}, {"H", s.heuristic}, {"J", s.judger}}},
         {"faults", faults},
         {"profile", SensingProfileName(s.profile)},
         {"task", s.sort ? "sort" : "pick"},
         {"instruction", TrialInstruction(s)},
         {"scene", SceneText(s)},
         {"seed", s.seed},
         {"max_attempts", s.max_attempts},
         {"truth_success", t.truth_success},
         {"claimed_success", t.claimed_success},
         {"success_within", {t.success_within[0], t.success_within[1], t.success_within[2]}},
         {"iou", t.iou},
         {"removed", t.removed},
         {"chosen_zone", t.chosen_zone},
         {"correct_zone", t.correct_zone},
         {"objects_total", t.objects_total},
         {"objects_placed", t.objects_placed},
         {"elapsed_s", t.elapsed_s},
         {"error", t.error},
         {"summary", t.summary},
         {"attempts", attempts}});
  }
  if (auto s = WriteFile(dir + "/trials.csv", csv.str()); !s.ok()) return s;
  if (auto s = WriteFile(dir + "/trials.json", json.dump(1) + "\n"); !s.ok()) return s;

  std::ostringstream lat;
  lat << "vlm_delay_s,streaming_total_s,streaming_mean_s,streaming_var_s2,async_total_s,"
         "async_mean_s,async_var_s2,same_decisions\n";
  for (const LatencyPoint& p : in.latency) {
    lat << absl::StrFormat("%.3f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%d\n", p.vlm_delay_s,
                           p.streaming_total_s, p.streaming_mean_s, p.streaming_var_s2,
                           p.async_total_s, p.async_mean_s, p.async_var_s2, p.same_decisions);
  }
  if (auto s = WriteFile(dir + "/latency.csv", lat.str()); !s.ok()) return s;

  // Charts.
  std::vector<std::string> configs;
  for (const char* c : kAblationConfigs) {
    if (!Select(in.trials, "ablation", c).empty()) configs.push_back(c);
  }
  if (!configs.empty()) {
    std::vector<std::string> groups;
    for (ObjectClass c : kClasses) groups.push_back(ObjectClassName(c));
    std::vector<std::vector<double>> values;
    std::vector<std::vector<double>> by_budget;
    for (const std::string& config : configs) {
      const Trials rows = Select(in.trials, "ablation", config);
      std::vector<double> v;
      for (ObjectClass c : kClasses) {
        v.push_back(Fraction(Where(rows, [c](const TrialResult& t) { return TargetOf(t) == c; })));
      }
      values.push_back(v);
      by_budget.push_back({Fraction(rows, 1), Fraction(rows, 2), Fraction(rows, 3)});
    }
    cv::imwrite(dir + "/success_by_object.png",
                GroupedBars(absl::StrCat("Success by object and configuration (ground truth, ",
                                         in.profile, ")"),
                            groups, configs, values));
    cv::imwrite(dir + "/success_vs_attempts.png",
                Lines("Success vs maximum attempts (ground truth)", "success", {1, 2, 3},
                      {"1", "2", "3"}, false, configs, by_budget, 1.0));
  }
  if (!in.latency.empty()) {
    std::vector<double> xs;
    std::vector<std::string> labels;
    std::vector<std::vector<double>> ys(2);
    double y_max = 1.0;
    for (const LatencyPoint& p : in.latency) {
      xs.push_back(p.vlm_delay_s);
      labels.push_back(absl::StrFormat("%.3g", p.vlm_delay_s));
      ys[0].push_back(p.streaming_total_s);
      ys[1].push_back(p.async_total_s);
      y_max = std::max(y_max, 1.1 * p.streaming_total_s);
    }
    cv::imwrite(dir + "/latency_vs_vlm_delay.png",
                Lines("Sort-the-table (15 objects) total time vs modelled VLM delay per call",
                      "total (model s)", xs, labels, true, {"streaming", "async"}, ys, y_max));
  }
  // Episodes worth looking at first: the loop's verdict disagreeing with the truth, then
  // failures, then successes; within each, one configuration after another.
  std::vector<const TrialResult*> with_images;
  for (const TrialResult& t : in.trials) {
    if (!t.before_rgb.empty()) with_images.push_back(&t);
  }
  const auto rank = [](const TrialResult* t) {
    return t->claimed_success != t->truth_success ? 0 : (t->truth_success ? 2 : 1);
  };
  std::vector<const TrialResult*> picked;
  const auto take = [&](const TrialResult* t) {
    if (static_cast<int>(picked.size()) >= episode_images) return;
    if (std::find(picked.begin(), picked.end(), t) == picked.end()) picked.push_back(t);
  };
  // One per configuration and rank first, then whatever is left, rank by rank.
  for (int r = 0; r <= 2; ++r) {
    std::set<std::string> configs_seen;
    std::set<ObjectClass> targets_seen;
    for (const TrialResult* t : with_images) {
      if (rank(t) != r || configs_seen.count(t->spec.experiment + t->spec.config) ||
          targets_seen.count(TargetOf(*t))) {
        continue;
      }
      configs_seen.insert(t->spec.experiment + t->spec.config);
      targets_seen.insert(TargetOf(*t));
      take(t);
    }
  }
  for (int r = 0; r <= 2; ++r) {
    for (const TrialResult* t : with_images) {
      if (rank(t) == r) take(t);
    }
  }
  int written = 0;
  for (const TrialResult* tp : picked) {
    const TrialResult& t = *tp;
    // JPEG: a realistic frame's sensor noise makes a PNG of it ~0.9 MB.
    cv::imwrite(absl::StrFormat("%s/%02d_%s_%s_%s.jpg", episodes, written, t.spec.experiment,
                                t.spec.config, ObjectClassName(t.spec.scene_classes.front())),
                Episode(t), {cv::IMWRITE_JPEG_QUALITY, 90});
    ++written;
  }
  return absl::OkStatus();
}

}  // namespace clasp::eval
