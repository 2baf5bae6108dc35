#pragma once
// clasp-eval's tallies and outputs: success rates from ground truth, the system's own
// verdicts beside them (claimed-vs-truth, the judger's confusion matrix), and the results
// folder (Markdown tables beside the paper's figures, CSV and JSON per trial, PNG charts
// drawn with OpenCV). Pure functions of the trial results; no simulator.

#include <array>
#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "tools/eval/eval_harness.h"

namespace clasp::eval {

// The loop's verdict on whole tasks against ground truth.
struct ClaimTally {
  int trials = 0;
  int errors = 0;            // the stack broke (never a success)
  int truth_success = 0;     // ground truth: placed in the correct zone
  int claimed_success = 0;   // the loop said SUCCEEDED
  int claimed_not_true = 0;  // said SUCCEEDED, ground truth says not
  int true_not_claimed = 0;  // placed, the loop said it failed
  // claimed_not_true / claimed_success (0 when nothing was claimed).
  double FalseSuccessRate() const;
};
ClaimTally TallyClaims(const std::vector<TrialResult>& trials);

// Per executed attempt with a ground-truth reading: the truth (rows: 0 placed in its zone,
// 1 on the table not placed, 2 off the table) against what the system concluded (columns:
// 0 the loop's PlacementOK "placed", 1 judger SUCCESS, 2 ADJUSTMENT_NEEDED, 3 OBJECT_REMOVED,
// 4 neither (target not seen after the attempt)).
struct Confusion {
  std::array<std::array<int, 5>, 3> counts{};
  int Total() const;
};
Confusion JudgerConfusion(const std::vector<TrialResult>& trials);
extern const char* const kConfusionRows[3];
extern const char* const kConfusionCols[5];

// Success fraction (ground truth) of `trials`; budget 0 = the final result, 1..3 = within
// that many attempts (pick-and-place).
double SuccessRate(const std::vector<TrialResult>& trials, int budget = 0);

// The paper's figures printed beside ours.
struct PaperFigures {
  // Table III: config -> 15 per-class pick success rates (fractions, ObjectClass order) + total.
  static const std::map<std::string, std::array<double, 16>>& TableIII();
  // Table II (method comparison): method -> toys, blocks, tools, overall.
  static const std::map<std::string, std::array<double, 4>>& TableII();
  // Table V: method -> toys, tools, blocks, total.
  static const std::map<std::string, std::array<double, 4>>& TableV();
};

// One point of the latency sweep (Table IV model): modelled VLM seconds per reasoner and
// judger call, and per policy the total and per-object figures in model seconds.
struct LatencyPoint {
  double vlm_delay_s = 0.0;
  double streaming_total_s = 0.0, streaming_mean_s = 0.0, streaming_var_s2 = 0.0;
  double async_total_s = 0.0, async_mean_s = 0.0, async_var_s2 = 0.0;
  bool same_decisions = false;
};

struct ReportInput {
  std::string command;  // how the folder was made
  std::string profile;
  std::string started_utc;
  double wall_s = 0.0;
  std::string load_average;
  int jobs = 1;
  int trials_per_object = 0;
  std::vector<TrialResult> trials;  // every trial of every experiment
  std::vector<LatencyPoint> latency;
  std::vector<std::string> notes;  // skipped parts, with why
};

// Writes README.md (the tables), trials.csv, trials.json, latency.csv and the charts
// (success_by_object.png, success_vs_attempts.png, latency_vs_vlm_delay.png) and up to
// `episode_images` annotated episodes (episodes/*.png) into `dir` (created).
absl::Status WriteResults(const std::string& dir, const ReportInput& input, int episode_images);

// The Markdown report alone (what README.md holds).
std::string RenderMarkdown(const ReportInput& input);

}  // namespace clasp::eval
