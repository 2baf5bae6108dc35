#include "tools/data/training_frames.h"

#include <algorithm>
#include <filesystem>
#include <memory>
#include <optional>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "services/common/status_macros.h"

namespace clasp::data {
namespace fs = std::filesystem;

absl::StatusOr<std::vector<DatasetSample>> ListDatasetSamples(const std::string& root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) {
    return absl::NotFoundError(absl::StrCat("dataset '", root, "' is not a directory"));
  }
  absl::StatusOr<DatasetSummary> summary = Validate(root);
  if (!summary.ok()) {
    return absl::Status(summary.status().code(),
                        absl::StrCat("dataset '", root, "': ", summary.status().message()));
  }
  if (!summary->problems.empty()) {
    const std::size_t shown = std::min<std::size_t>(summary->problems.size(), 3);
    return absl::FailedPreconditionError(absl::StrCat(
        "dataset '", root, "' is not a valid clasp-data dataset (", summary->problems.size(),
        " problems; `clasp-data validate --out ", root, "` lists them): ",
        absl::StrJoin(summary->problems.begin(), summary->problems.begin() + shown, "; ")));
  }
  // Validate has checked the layout: every index once, in its own shard, complete.
  std::vector<DatasetSample> samples;
  for (const fs::directory_entry& shard : fs::directory_iterator(root)) {
    if (!shard.is_directory() || !absl::StartsWith(shard.path().filename().string(), "shard-"))
      continue;
    const fs::path dir = shard.path() / "samples";
    if (!fs::is_directory(dir, ec)) continue;
    for (const fs::directory_entry& s : fs::directory_iterator(dir)) {
      std::int64_t index = 0;
      if (!s.is_directory() || !absl::SimpleAtoi(s.path().filename().string(), &index)) continue;
      samples.push_back({index, s.path().string()});
    }
  }
  std::sort(samples.begin(), samples.end(),
            [](const DatasetSample& a, const DatasetSample& b) { return a.index < b.index; });
  if (samples.empty()) {
    return absl::FailedPreconditionError(absl::StrCat("dataset '", root, "' has no samples"));
  }
  return samples;
}

perception::FrameSource DatasetFrameSource(std::vector<DatasetSample> samples) {
  auto list = std::make_shared<std::vector<DatasetSample>>(std::move(samples));
  auto next = std::make_shared<std::size_t>(0);
  return [list, next]() -> absl::StatusOr<std::optional<perception::LabelledFrame>> {
    if (*next >= list->size()) return std::optional<perception::LabelledFrame>();
    const DatasetSample& s = (*list)[(*next)++];
    absl::StatusOr<perception::LabelledFrame> f = perception::ReadLabelledFrame(s.dir, "frame");
    if (!f.ok()) {
      return absl::Status(f.status().code(),
                          absl::StrCat("sample '", s.dir, "': ", f.status().message()));
    }
    return std::optional<perception::LabelledFrame>(*std::move(f));
  };
}

perception::FrameSource EngineFrameSource(GraspLab* lab, const EngineConfig& config,
                                          std::vector<std::int64_t> indices, int* skipped) {
  auto list = std::make_shared<std::vector<std::int64_t>>(std::move(indices));
  auto next = std::make_shared<std::size_t>(0);
  return [lab, config, list, next,
          skipped]() -> absl::StatusOr<std::optional<perception::LabelledFrame>> {
    while (*next < list->size()) {
      const SampleSpec spec = SampleSpecFor(config, (*list)[(*next)++]);
      // The scene GenerateSample observes.
      SceneRequest scene;
      scene.seed = spec.scene_seed;
      scene.classes = spec.classes;
      scene.sensing = config.sensing;
      scene.camera_px = config.camera_px;
      absl::StatusOr<Observation> obs = lab->Observe(scene);
      if (absl::IsResourceExhausted(obs.status())) {
        if (skipped != nullptr) ++*skipped;
        continue;
      }
      if (!obs.ok()) {
        return absl::Status(obs.status().code(),
                            absl::StrCat("sample ", spec.index, ": ", obs.status().message()));
      }
      return std::optional<perception::LabelledFrame>(TrainingFrame(*obs, spec));
    }
    return std::optional<perception::LabelledFrame>();
  };
}

}  // namespace clasp::data
