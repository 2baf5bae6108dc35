#pragma once
// clasp-eval's experiments: the trial lists of the paper's tables (seeded, so a run is
// reproducible), a parallel runner with a progress line and ETA, and the latency sweep on
// the coordinator benchmark's model.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "tools/eval/eval_harness.h"
#include "tools/eval/eval_report.h"

namespace clasp::eval {

struct ExperimentOptions {
  std::vector<ObjectClass> objects;  // targets (default: all 15)
  int trials_per_object = 10;
  uint64_t seed = 1;
  SensingProfile profile = SensingProfile::kIdeal;
  std::vector<std::string> ablation_configs = {"R", "R+J", "P+R+J", "P+R+H+J"};
  int method_trials_per_object = 4;
  bool include_vlm = false;
  int sort_tasks = 4;
  int sort_objects = 5;
  int keep_images_per_config = 1;  // first trial(s) of each config keep their frames
};

// The clutter of a trial: 2-4 distinct classes other than `target`, from `seed`.
std::vector<ObjectClass> ClutterScene(ObjectClass target, uint64_t seed);

// Table III: every ablation config x object x trial (maximum 3 attempts).
std::vector<TrialSpec> AblationTrials(const ExperimentOptions& o);
// Method comparison: clasp, clasp + oracle perception, centroid + principal axis,
// geometry-only antipodal (and the VLM reasoner when include_vlm).
std::vector<TrialSpec> MethodTrials(const ExperimentOptions& o);
// Whole sort-the-table tasks.
std::vector<TrialSpec> SortTrials(const ExperimentOptions& o);

// Runs `specs` on `jobs` threads, printing a progress line with an ETA to stderr when
// `progress`. Results in spec order. A trial whose spec is rejected comes back with `error`.
std::vector<TrialResult> RunTrials(EvalHarness& harness, const std::vector<TrialSpec>& specs,
                                   int jobs, bool progress);

// Table IV's model (bench/coordinator/latency_bench.cc) at each modelled VLM delay per
// reasoner/judger call, STREAMING and ASYNC; `time_scale` real seconds per model second.
std::vector<LatencyPoint> LatencySweep(const std::vector<double>& delays_s, double time_scale,
                                       uint64_t seed);

}  // namespace clasp::eval
