// clasp-data: the data engine (docs/DATA.md).
//   clasp-data generate --out DIR [--shard i --num-shards N] [--samples S --seed X ...]
//   clasp-data merge --out DIR
//   clasp-data validate --out DIR
// generate resumes a shard where an interrupted run left it; merge writes one COCO file,
// grasps.jsonl, templates.jsonl and dataset.json over all shards; validate checks them.

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "tools/data/data_engine.h"

ABSL_FLAG(std::string, out, "", "dataset root directory");
ABSL_FLAG(int, shard, 0, "this worker's shard, 0..num-shards-1 (generate)");
ABSL_FLAG(std::string, shard_env, "",
          "read the shard from this environment variable instead of --shard (a Kubernetes "
          "Indexed Job sets JOB_COMPLETION_INDEX)");
ABSL_FLAG(int, num_shards, 1, "number of shards of the dataset (generate)");
ABSL_FLAG(int64_t, samples, 100, "samples in the whole dataset (generate)");
ABSL_FLAG(uint64_t, seed, 1, "the run's seed (generate)");
ABSL_FLAG(int, grasps_per_sample, 4, "candidate grasps executed per sample, 1..16 (generate)");
ABSL_FLAG(int, camera_px, 320, "square frame side in pixels (generate)");
ABSL_FLAG(std::string, sensing, "realistic", "ideal | realistic (docs/SENSING.md) (generate)");
ABSL_FLAG(int, min_objects, 2, "objects per scene, at least (generate)");
ABSL_FLAG(int, max_objects, 4, "objects per scene, at most (generate)");
ABSL_FLAG(int, threads, 1, "samples generated concurrently (generate)");
ABSL_FLAG(std::string, prior, "geometric",
          "perception prior of the grasp candidates and templates: geometric (the default "
          "perception on RGB-D + calibration) | oracle (simulator masks) (generate)");
ABSL_FLAG(std::string, perception_model, "",
          "classifier model of the geometric prior; empty = the installed one (generate)");
ABSL_FLAG(bool, quiet, false, "no progress lines");

namespace {

// Accept the spelling --num-shards as well as --num_shards.
std::vector<char*> NormaliseFlags(int argc, char** argv, std::vector<std::string>* storage) {
  storage->reserve(argc);
  std::vector<char*> out;
  for (int i = 0; i < argc; ++i) {
    std::string a = argv[i];
    if (a.rfind("--num-shards", 0) == 0) a.replace(0, 12, "--num_shards");
    if (a.rfind("--grasps-per-sample", 0) == 0) a.replace(0, 19, "--grasps_per_sample");
    if (a.rfind("--camera-px", 0) == 0) a.replace(0, 11, "--camera_px");
    storage->push_back(a);
  }
  for (std::string& s : *storage) out.push_back(s.data());
  return out;
}

int PrintSummary(const clasp::data::DatasetSummary& s, const char* what) {
  std::printf("%s: %d shards, %lld samples, %lld annotations, %lld grasp labels, %lld templates\n",
              what, s.num_shards, static_cast<long long>(s.samples),
              static_cast<long long>(s.annotations), static_cast<long long>(s.grasp_labels),
              static_cast<long long>(s.templates));
  std::printf("label balance: %s\n", clasp::data::FormatLabelBalance(s.labels).c_str());
  for (size_t i = 0; i < s.problems.size() && i < 50; ++i) {
    std::printf("problem: %s\n", s.problems[i].c_str());
  }
  if (!s.problems.empty()) {
    std::printf("INVALID: %zu problems\n", s.problems.size());
    return 1;
  }
  std::printf("valid\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "clasp-data generate|merge|validate --out DIR [--shard i --num-shards N --samples S "
      "--seed X]");
  std::vector<std::string> storage;
  std::vector<char*> args = NormaliseFlags(argc, argv, &storage);
  const std::vector<char*> rest =
      absl::ParseCommandLine(static_cast<int>(args.size()), args.data());
  if (rest.size() != 2) {
    std::fprintf(stderr, "usage: %s\n", absl::ProgramUsageMessage().data());
    return 2;
  }
  const std::string command = rest[1];
  const std::string out = absl::GetFlag(FLAGS_out);
  if (out.empty()) {
    std::fprintf(stderr, "--out is required\n");
    return 2;
  }
  if (command == "generate") {
    clasp::data::GenerateOptions o;
    o.out_dir = out;
    o.shard = absl::GetFlag(FLAGS_shard);
    if (const std::string env = absl::GetFlag(FLAGS_shard_env); !env.empty()) {
      const char* value = std::getenv(env.c_str());
      if (value == nullptr || !absl::SimpleAtoi(value, &o.shard)) {
        std::fprintf(stderr, "--shard_env: $%s is not set to a shard index\n", env.c_str());
        return 2;
      }
    }
    o.num_shards = absl::GetFlag(FLAGS_num_shards);
    o.threads = absl::GetFlag(FLAGS_threads);
    o.config.samples = absl::GetFlag(FLAGS_samples);
    o.config.seed = absl::GetFlag(FLAGS_seed);
    o.config.grasps_per_sample = absl::GetFlag(FLAGS_grasps_per_sample);
    o.config.camera_px = absl::GetFlag(FLAGS_camera_px);
    o.config.min_objects = absl::GetFlag(FLAGS_min_objects);
    o.config.max_objects = absl::GetFlag(FLAGS_max_objects);
    const std::string sensing = absl::GetFlag(FLAGS_sensing);
    if (sensing == "ideal") {
      o.config.sensing = clasp::v1::SENSING_PROFILE_IDEAL;
    } else if (sensing == "realistic") {
      o.config.sensing = clasp::v1::SENSING_PROFILE_REALISTIC;
    } else {
      std::fprintf(stderr, "--sensing '%s' is not ideal or realistic\n", sensing.c_str());
      return 2;
    }
    const std::string prior = absl::GetFlag(FLAGS_prior);
    if (prior != "geometric" && prior != "oracle") {
      std::fprintf(stderr, "--prior '%s' is not geometric or oracle\n", prior.c_str());
      return 2;
    }
    o.config.geometric_prior = prior == "geometric";
    o.perception_model = absl::GetFlag(FLAGS_perception_model);
    const bool quiet = absl::GetFlag(FLAGS_quiet);
    const int shard = o.shard;
    const int num_shards = o.num_shards;
    o.on_progress = [quiet, shard, num_shards](const clasp::data::Progress& p) {
      if (quiet) return;
      std::fprintf(stderr,
                   "shard %d/%d: %lld/%lld samples (%lld resumed), %.2f samples/s, %.3f "
                   "samples/s per core, elapsed %.0f s, ETA %.0f s\n",
                   shard, num_shards, static_cast<long long>(p.done),
                   static_cast<long long>(p.total), static_cast<long long>(p.resumed),
                   p.samples_per_s, p.samples_per_cpu_s, p.elapsed_s, p.eta_s);
    };
    absl::StatusOr<clasp::data::ShardReport> r = clasp::data::GenerateShard(o);
    if (!r.ok()) {
      std::fprintf(stderr, "generate: %s\n", r.status().ToString().c_str());
      return 1;
    }
    std::printf("shard %d/%d done: %lld generated, %lld resumed, %lld total in %.1f s\n", shard,
                num_shards, static_cast<long long>(r->generated),
                static_cast<long long>(r->progress.resumed),
                static_cast<long long>(r->progress.total), r->progress.elapsed_s);
    std::printf("throughput: %.3f samples/s, %.3f samples/s per core\n", r->progress.samples_per_s,
                r->progress.samples_per_cpu_s);
    std::printf("label balance (this run): %s\n",
                clasp::data::FormatLabelBalance(r->labels).c_str());
    return 0;
  }
  if (command == "merge") {
    absl::StatusOr<clasp::data::DatasetSummary> s = clasp::data::Merge(out);
    if (!s.ok()) {
      std::fprintf(stderr, "merge: %s\n", s.status().ToString().c_str());
      return 1;
    }
    return PrintSummary(*s, "merged");
  }
  if (command == "validate") {
    absl::StatusOr<clasp::data::DatasetSummary> s = clasp::data::Validate(out);
    if (!s.ok()) {
      std::fprintf(stderr, "validate: %s\n", s.status().ToString().c_str());
      return 1;
    }
    return PrintSummary(*s, "dataset");
  }
  std::fprintf(stderr, "unknown command '%s' (generate | merge | validate)\n", command.c_str());
  return 2;
}
