// clasp-train-perception: trains perception's object classifier and writes the model file
// that clasp-perception loads. One training path, fed by the data engine (docs/DATA.md
// "Training the classifier"):
//
//   clasp-train-perception --out FILE --dataset DIR [--holdout_every K]
//       trains on every sample of the clasp-data dataset DIR (DIR/shard-*/samples/*/frame.*),
//       which must validate;
//   clasp-train-perception --out FILE [--samples 300 --seed 1000 --profiles ideal,realistic
//       --sizes 512,128 --min_objects 1 --max_objects 10] [--holdout_every K]
//       renders the samples 0..samples-1 of a clasp-data run with that seed in memory, once per
//       sensing profile and image size, through the engine's own code (SampleSpecFor →
//       GraspLab::Observe → TrainingFrame): the frames `clasp-data generate --seed S
//       --sensing P --camera_px N ...` writes, without executing grasps.
//
// Each sample is harvested by the default geometric pathway (training_data.h). With
// --holdout_every K, samples whose index k has k % K == K - 1 are not trained on, and the
// classifier's accuracy on them is printed. Reproducible: the same flags give the same frames,
// samples and forest.
//
// Scene seeds are SplitMix64 hashes of (seed, k), far above the seeds < 1000 that
// tests/perception/sim_eval_test.cc evaluates on; a sample whose seed is below 1000 would be
// skipped, so training and evaluation scenes never coincide.

#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "services/perception/object_classifier.h"
#include "services/perception/training_data.h"
#include "tools/data/data_engine.h"
#include "tools/data/training_frames.h"

ABSL_FLAG(std::string, out, "", "Model file to write (required)");
ABSL_FLAG(std::string, dataset, "",
          "A clasp-data dataset root (DIR/shard-*/samples/*/) to train on; empty = render the "
          "samples in memory through the data engine");
ABSL_FLAG(int, holdout_every, 0,
          "Hold out the samples k with k % K == K-1 and report the accuracy on them (0 = none)");
ABSL_FLAG(int, samples, 300, "Without --dataset: samples (scenes) of the engine run to render");
ABSL_FLAG(int64_t, seed, 1000, "Without --dataset: the engine run's seed (clasp-data --seed)");
ABSL_FLAG(std::vector<std::string>, profiles, std::vector<std::string>({"ideal", "realistic"}),
          "Without --dataset: sensing profiles to render each sample under (ideal, realistic)");
ABSL_FLAG(std::vector<std::string>, sizes, std::vector<std::string>({"512", "128"}),
          "Without --dataset: square image sizes to render each sample at (64..1024)");
ABSL_FLAG(int, min_objects, 1, "Without --dataset: objects per scene, at least");
ABSL_FLAG(int, max_objects, 10, "Without --dataset: objects per scene, at most");

namespace {

using namespace clasp;  // NOLINT

// Scene seeds the perception evaluation uses (tests/perception/sim_eval_test.cc).
constexpr std::uint64_t kEvaluationSeedsBelow = 1000;

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "error: %s\n", s.ToString().c_str());
  return 1;
}

// The flags of the in-memory path, one engine config per (profile, size).
absl::StatusOr<std::vector<data::EngineConfig>> EngineConfigs() {
  std::vector<data::EngineConfig> configs;
  data::EngineConfig base;
  base.samples = absl::GetFlag(FLAGS_samples);
  base.seed = static_cast<std::uint64_t>(absl::GetFlag(FLAGS_seed));
  base.min_objects = absl::GetFlag(FLAGS_min_objects);
  base.max_objects = absl::GetFlag(FLAGS_max_objects);
  base.geometric_prior = false;  // no grasps are planned: the prior is not needed
  for (const std::string& p : absl::GetFlag(FLAGS_profiles)) {
    v1::SensingProfile profile;
    if (p == "ideal") {
      profile = v1::SENSING_PROFILE_IDEAL;
    } else if (p == "realistic") {
      profile = v1::SENSING_PROFILE_REALISTIC;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("--profiles: unknown profile '", p, "' (ideal, realistic)"));
    }
    for (const std::string& s : absl::GetFlag(FLAGS_sizes)) {
      data::EngineConfig c = base;
      c.sensing = profile;
      try {
        c.camera_px = std::stoi(s);
      } catch (const std::exception&) {
        return absl::InvalidArgumentError(absl::StrCat("--sizes: '", s, "' is not a number"));
      }
      // The engine's own checks, with its flag names (--camera_px is --sizes here).
      if (absl::Status v = data::ValidateConfig(c); !v.ok()) {
        return absl::InvalidArgumentError(
            absl::StrCat(v.message(), absl::StrContains(v.message(), "--camera_px")
                                          ? " (this tool's --sizes is the engine's --camera_px)"
                                          : ""));
      }
      configs.push_back(c);
    }
  }
  if (configs.empty())
    return absl::InvalidArgumentError("--profiles and --sizes must not be empty");
  return configs;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "clasp-train-perception --out FILE [--dataset DIR | --samples N --seed S --profiles P "
      "--sizes PX] [--holdout_every K]");
  absl::ParseCommandLine(argc, argv);
  const std::string out = absl::GetFlag(FLAGS_out);
  if (out.empty()) return Fail(absl::InvalidArgumentError("--out is required"));
  const int holdout_every = absl::GetFlag(FLAGS_holdout_every);
  if (holdout_every < 0 || holdout_every == 1) {
    return Fail(absl::InvalidArgumentError("--holdout_every must be 0 (none) or >= 2"));
  }
  auto held_out = [&](std::int64_t k) {
    return holdout_every > 0 && k % holdout_every == holdout_every - 1;
  };

  std::unique_ptr<data::GraspLab> lab;  // the in-memory path's simulator; outlives the sources
  // Two sources over the same path: the training samples and the held-out ones.
  perception::FrameSource train_source, holdout_source;
  std::vector<perception::FrameSource> train_parts, holdout_parts;
  int skipped = 0;
  std::string from;
  const std::string dataset = absl::GetFlag(FLAGS_dataset);
  if (!dataset.empty()) {
    absl::StatusOr<std::vector<data::DatasetSample>> samples = data::ListDatasetSamples(dataset);
    if (!samples.ok()) return Fail(samples.status());
    std::vector<data::DatasetSample> train, holdout;
    for (const data::DatasetSample& s : *samples)
      (held_out(s.index) ? holdout : train).push_back(s);
    from = absl::StrCat(samples->size(), " samples of dataset '", dataset, "'");
    train_parts.push_back(data::DatasetFrameSource(std::move(train)));
    holdout_parts.push_back(data::DatasetFrameSource(std::move(holdout)));
  } else {
    absl::StatusOr<std::vector<data::EngineConfig>> configs = EngineConfigs();
    if (!configs.ok()) return Fail(configs.status());
    absl::StatusOr<std::unique_ptr<data::GraspLab>> started = data::GraspLab::Start();
    if (!started.ok()) return Fail(started.status());
    lab = *std::move(started);
    // Sample-major: every profile and size of sample k before sample k + 1.
    std::vector<std::int64_t> train, holdout;
    for (std::int64_t k = 0; k < configs->front().samples; ++k) {
      if (data::SampleSpecFor(configs->front(), k).scene_seed < kEvaluationSeedsBelow) continue;
      (held_out(k) ? holdout : train).push_back(k);
    }
    for (bool is_train : {true, false}) {
      for (std::int64_t k : is_train ? train : holdout) {
        for (const data::EngineConfig& c : *configs) {
          (is_train ? train_parts : holdout_parts)
              .push_back(data::EngineFrameSource(lab.get(), c, {k}, &skipped));
        }
      }
    }
    from = absl::StrCat(configs->front().samples, " engine samples (seed ", configs->front().seed,
                        ") x ", configs->size(), " profile/size renders, in memory");
  }
  auto chain = [](std::vector<perception::FrameSource> parts) -> perception::FrameSource {
    auto list = std::make_shared<std::vector<perception::FrameSource>>(std::move(parts));
    auto at = std::make_shared<std::size_t>(0);
    return [list, at]() -> absl::StatusOr<std::optional<perception::LabelledFrame>> {
      for (; *at < list->size(); ++*at) {
        absl::StatusOr<std::optional<perception::LabelledFrame>> f = (*list)[*at]();
        if (!f.ok() || f->has_value()) return f;
      }
      return std::optional<perception::LabelledFrame>();
    };
  };
  train_source = chain(std::move(train_parts));
  holdout_source = chain(std::move(holdout_parts));

  const perception::HarvestOptions harvest;
  absl::StatusOr<std::vector<perception::TrainingSample>> samples =
      perception::CollectSamples(train_source, harvest);
  if (!samples.ok()) return Fail(samples.status());
  std::printf("harvested %zu training samples from %s\n", samples->size(), from.c_str());
  if (skipped > 0) std::printf("skipped %d renders whose layout did not fit the table\n", skipped);
  absl::StatusOr<perception::ObjectClassifier> model =
      perception::ObjectClassifier::Train(*samples);
  if (!model.ok()) return Fail(model.status());
  absl::StatusOr<double> train_accuracy = model->Accuracy(*samples);
  if (train_accuracy.ok()) std::printf("training-set accuracy %.3f\n", *train_accuracy);
  if (holdout_every > 0) {
    absl::StatusOr<std::vector<perception::TrainingSample>> held =
        perception::CollectSamples(holdout_source, harvest);
    if (!held.ok()) return Fail(held.status());
    absl::StatusOr<double> accuracy = model->Accuracy(*held);
    if (accuracy.ok()) {
      std::printf("held-out accuracy %.3f over %zu samples\n", *accuracy, held->size());
    } else {
      std::printf("held-out accuracy: %s\n", accuracy.status().ToString().c_str());
    }
  }
  if (absl::Status s = model->Save(out); !s.ok()) return Fail(s);
  std::printf("wrote %s\n", out.c_str());
  return 0;
}
