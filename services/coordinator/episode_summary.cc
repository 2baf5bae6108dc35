// A task's summary (JSON and Markdown) from its stored attempts and events.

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
// Insertion order: the summary reads top-down (task, attempts, verdicts, timings, events).
using json = nlohmann::ordered_json;

namespace {

json Point(const Eigen::Vector2d& p) { return json::array({p.x(), p.y()}); }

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
    json x = {{"sequence", e.sequence},
              {"stage", EventStageName(e.stage)},
              {"object_index", e.object_index},
              {"attempt", e.attempt},
              {"seconds", s},
              {"decision", e.decision},
              {"speculative", e.speculative},
              {"status_code", static_cast<int>(e.code)}};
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
  for (char c : s)
    out += c == '|' ? std::string("\\|") : c == '\n' ? std::string(" ") : std::string(1, c);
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
          ObjectClassName(a.target_class), a.target_id, a.zone.empty() ? "-" : a.zone, a.p1_px.x(),
          a.p1_px.y(), a.p2_px.x(), a.p2_px.y(), a.jaw_angle_rad * 180 / M_PI, a.width_m * 1e3,
          outcome, Cell(a.judged ? a.verdict_rationale : ""),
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
  md << "\n## Events\n\n| # | stage | object | attempt | s | decision "
        "|\n|---|---|---|---|---|---|\n";
  for (const TaskEvent& e : events) {
    std::string decision = e.decision;
    if (e.verdict != Verdict::kUnspecified)
      absl::StrAppend(&decision, " [", VerdictName(e.verdict), "]");
    if (e.speculative) absl::StrAppend(&decision, " (speculative)");
    md << absl::StrFormat("| %d | %s | %d | %d | %.3f | %s |\n", e.sequence,
                          EventStageName(e.stage), e.object_index, e.attempt, Seconds(e),
                          Cell(decision));
  }
  return md.str();
}

}  // namespace clasp::coordinator
