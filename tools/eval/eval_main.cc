// clasp-eval: the paper's experiments (Tables II-V and the success-vs-attempts figure) from
// seeded trials over parallel simulator sessions in this process, every figure scored by the
// simulator's ground truth, written as a results folder (docs/EVALUATION.md).
//
//   clasp-eval --out=results/run [--profile=ideal|realistic] [-j 2] [--trials=10] [--quick]
//              [--experiments=ablation,methods,categorisation,latency] [--seed=1]

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "absl/flags/declare.h"
#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "services/common/data_files.h"
#include "services/common/grpc/server.h"
#include "spdlog/spdlog.h"
#include "tools/eval/eval_experiments.h"
#include "tools/eval/eval_harness.h"
#include "tools/eval/eval_report.h"

ABSL_DECLARE_FLAG(std::string, log_level);
ABSL_FLAG(std::string, out, "", "Results folder to write (created); empty = results/<UTC time>");
ABSL_FLAG(std::string, profile, "realistic",
          "Sensing profile of every trial: ideal or realistic (simulator SensingProfile)");
ABSL_FLAG(int, jobs, 2, "Parallel simulator sessions (also -j N)");
ABSL_FLAG(int, trials, 10, "Trials per object and ablation configuration (Table III)");
ABSL_FLAG(int, method_trials, 4, "Trials per object and method (method comparison)");
ABSL_FLAG(int, sort_tasks, 4, "Whole sort-the-table tasks (categorisation)");
ABSL_FLAG(int, sort_objects, 5, "Objects per sort-the-table task");
ABSL_FLAG(bool, quick, false,
          "CI size: 3 objects (banana, cylinder, hammer), 1 trial each, 2 ablation configs, "
          "1 sort task of 3 objects, 3 latency points");
ABSL_FLAG(std::string, experiments, "ablation,methods,categorisation,latency",
          "Comma-separated subset of ablation, methods, categorisation, latency");
ABSL_FLAG(std::string, objects, "", "Comma-separated target classes; empty = all 15");
ABSL_FLAG(uint64_t, seed, 1, "Base seed of every scene");
ABSL_FLAG(std::string, perception_model, "",
          "Object classifier model; empty = the installed one (" CLASP_PERCEPTION_MODEL_NAME ")");
ABSL_FLAG(std::string, vlm_base_url, "",
          "OpenAI-compatible endpoint of the VLM reasoner (method comparison); empty = skip it");
ABSL_FLAG(std::string, vlm_model, "qwen2-vl-7b-instruct", "Model name sent to --vlm_base_url");
ABSL_FLAG(int, episode_images, 8, "Annotated episode images to write");
ABSL_FLAG(double, latency_time_scale, 0.004,
          "Real seconds per model second in the latency sweep (smaller = faster, noisier)");

namespace {

// "-j N" and "-jN" (make's spelling) become --jobs=N for absl.
std::vector<std::string> RewriteJobs(int argc, char** argv) {
  std::vector<std::string> out;
  for (int i = 0; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-j" && i + 1 < argc) {
      out.push_back(absl::StrCat("--jobs=", argv[++i]));
    } else if (a.size() > 2 && a.rfind("-j", 0) == 0 && a[2] != '-') {
      out.push_back(absl::StrCat("--jobs=", a.substr(2)));
    } else {
      out.push_back(a);
    }
  }
  return out;
}

std::string LoadAverage() {
  std::ifstream f("/proc/loadavg");
  std::string a, b, c;
  f >> a >> b >> c;
  return absl::StrCat(a, " ", b, " ", c);
}

int Fail(const std::string& message) {
  std::fprintf(stderr, "error: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args = RewriteJobs(argc, argv);
  std::string command = "clasp-eval";
  for (size_t i = 1; i < args.size(); ++i) command += " " + args[i];
  std::vector<char*> argp;
  for (std::string& a : args) argp.push_back(a.data());
  clasp::InitBinary(static_cast<int>(argp.size()), argp.data(), "clasp-eval",
                    "clasp-eval: the paper's tables from seeded simulator trials\n"
                    "Usage: clasp-eval [--out=DIR] [--profile=ideal|realistic] [-j N] "
                    "[--trials=N] [--quick]");
  // The in-process services log every call at info; keep the progress line readable.
  if (absl::GetFlag(FLAGS_log_level).empty() && std::getenv("SPDLOG_LEVEL") == nullptr) {
    spdlog::set_level(spdlog::level::warn);
  }

  const std::string profile_name = absl::GetFlag(FLAGS_profile);
  clasp::eval::ExperimentOptions opts;
  if (profile_name == "ideal") {
    opts.profile = clasp::eval::SensingProfile::kIdeal;
  } else if (profile_name == "realistic") {
    opts.profile = clasp::eval::SensingProfile::kRealistic;
  } else {
    return Fail(absl::StrCat("--profile must be ideal or realistic, got \"", profile_name, "\""));
  }
  const int jobs = absl::GetFlag(FLAGS_jobs);
  if (jobs < 1 || jobs > 16) return Fail(absl::StrCat("--jobs must be in 1..16, got ", jobs));
  const bool quick = absl::GetFlag(FLAGS_quick);
  opts.seed = absl::GetFlag(FLAGS_seed);
  opts.trials_per_object = quick ? 1 : absl::GetFlag(FLAGS_trials);
  opts.method_trials_per_object = quick ? 1 : absl::GetFlag(FLAGS_method_trials);
  opts.sort_tasks = quick ? 1 : absl::GetFlag(FLAGS_sort_tasks);
  opts.sort_objects = quick ? 3 : absl::GetFlag(FLAGS_sort_objects);
  if (opts.trials_per_object < 1 || opts.method_trials_per_object < 1 || opts.sort_tasks < 0 ||
      opts.sort_objects < 1 || opts.sort_objects > 10) {
    return Fail("--trials, --method_trials >= 1, --sort_tasks >= 0, --sort_objects in 1..10");
  }
  if (quick) {
    opts.objects = {clasp::ObjectClass::kBanana, clasp::ObjectClass::kCylinder,
                    clasp::ObjectClass::kHammer};
    opts.ablation_configs = {"R", "P+R+H+J"};
  }
  const std::string objects = absl::GetFlag(FLAGS_objects);
  if (!objects.empty()) {
    opts.objects.clear();
    for (absl::string_view name : absl::StrSplit(objects, ',')) {
      const clasp::ObjectClass c = clasp::ObjectClassFromName(std::string(name));
      if (c == clasp::ObjectClass::kUnknown) {
        return Fail(absl::StrCat("--objects: unknown class \"", name, "\""));
      }
      opts.objects.push_back(c);
    }
  }
  std::set<std::string> experiments;
  for (absl::string_view e : absl::StrSplit(absl::GetFlag(FLAGS_experiments), ',')) {
    if (e != "ablation" && e != "methods" && e != "categorisation" && e != "latency") {
      return Fail(absl::StrCat("--experiments: unknown experiment \"", e, "\""));
    }
    experiments.insert(std::string(e));
  }

  absl::StatusOr<std::string> model = clasp::ResolveDataFileFlag(
      absl::GetFlag(FLAGS_perception_model), "--perception_model", CLASP_PERCEPTION_MODEL_NAME);
  if (!model.ok()) return Fail(std::string(model.status().message()));
  clasp::eval::HarnessOptions hopts;
  hopts.sessions = jobs;
  hopts.perception_model = *model;
  clasp::eval::ReportInput report;
  if (!absl::GetFlag(FLAGS_vlm_base_url).empty()) {
    clasp::reasoner::VlmConfig vlm;
    vlm.base_url = absl::GetFlag(FLAGS_vlm_base_url);
    vlm.model = absl::GetFlag(FLAGS_vlm_model);
    hopts.vlm = vlm;
    opts.include_vlm = true;
  } else if (experiments.count("methods")) {
    report.notes.push_back(
        "VLM reasoner skipped in the method comparison: no endpoint configured "
        "(--vlm_base_url).");
  }

  const absl::Time start = absl::Now();
  std::string out = absl::GetFlag(FLAGS_out);
  if (out.empty())
    out = absl::StrCat("results/", absl::FormatTime("%Y%m%dT%H%M%SZ", start, absl::UTCTimeZone()));
  report.command = command;
  report.profile = profile_name;
  report.started_utc = absl::FormatTime("%Y-%m-%d %H:%M:%S UTC", start, absl::UTCTimeZone());
  report.jobs = jobs;
  report.trials_per_object = opts.trials_per_object;

  std::vector<clasp::eval::TrialSpec> specs;
  if (experiments.count("ablation")) {
    for (auto& s : clasp::eval::AblationTrials(opts)) specs.push_back(s);
  }
  if (experiments.count("methods")) {
    for (auto& s : clasp::eval::MethodTrials(opts)) specs.push_back(s);
  }
  if (experiments.count("categorisation")) {
    for (auto& s : clasp::eval::SortTrials(opts)) specs.push_back(s);
    if (!experiments.count("methods") && !experiments.count("ablation")) {
      report.notes.push_back(
          "Categorisation's pick-and-place rows come from the ablation's or the method "
          "comparison's trials; neither ran.");
    }
  }
  if (!specs.empty()) {
    std::fprintf(stderr, "clasp-eval: %zu trials on %d sessions, profile %s\n", specs.size(), jobs,
                 profile_name.c_str());
    absl::StatusOr<std::unique_ptr<clasp::eval::EvalHarness>> harness =
        clasp::eval::EvalHarness::Start(hopts);
    if (!harness.ok()) return Fail(std::string(harness.status().message()));
    report.trials = clasp::eval::RunTrials(**harness, specs, jobs, true);
  }
  if (experiments.count("latency")) {
    const std::vector<double> delays =
        quick ? std::vector<double>{0.05, 1.0, 16.0}
              : std::vector<double>{0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0};
    std::fprintf(stderr, "clasp-eval: latency sweep, %zu delays\n", delays.size());
    report.latency =
        clasp::eval::LatencySweep(delays, absl::GetFlag(FLAGS_latency_time_scale), opts.seed);
  }
  report.wall_s = absl::ToDoubleSeconds(absl::Now() - start);
  report.load_average = LoadAverage();
  const absl::Status written =
      clasp::eval::WriteResults(out, report, absl::GetFlag(FLAGS_episode_images));
  if (!written.ok()) return Fail(std::string(written.message()));
  const clasp::eval::ClaimTally claims = clasp::eval::TallyClaims(report.trials);
  std::printf(
      "clasp-eval: %d trials, ground-truth success %d, loop claimed %d (%d falsely), "
      "%d errors, %.0f s; results in %s\n",
      claims.trials, claims.truth_success, claims.claimed_success, claims.claimed_not_true,
      claims.errors, report.wall_s, out.c_str());
  return 0;
}
