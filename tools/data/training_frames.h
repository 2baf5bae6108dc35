#pragma once
// Frames for training perception's object classifier from the data engine (docs/DATA.md
// "Training the classifier"): one training path. clasp-train-perception either walks a
// clasp-data dataset on disk or, without one, renders the same samples in memory through the
// engine's own code (SampleSpecFor → GraspLab::Observe → TrainingFrame), so the frames are
// exactly those clasp-data would write for that config.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "services/perception/training_data.h"
#include "tools/data/data_engine.h"
#include "tools/data/grasp_lab.h"

namespace clasp::data {

// One sample directory of a dataset: root/shard-*/samples/<index>/, holding frame.json and
// frame.{rgb,depth,ids}.png.
struct DatasetSample {
  std::int64_t index = 0;
  std::string dir;
};

// Every sample of the clasp-data dataset at `root`, ascending by index, after Validate.
// Errors name the path: NOT_FOUND when `root` is not a directory; FAILED_PRECONDITION
// "dataset '<root>' is not a valid clasp-data dataset: <first problems>" otherwise.
absl::StatusOr<std::vector<DatasetSample>> ListDatasetSamples(const std::string& root);

// The labelled frames of `samples`, in order (ReadLabelledFrame(dir, "frame")); an error
// names the sample directory.
perception::FrameSource DatasetFrameSource(std::vector<DatasetSample> samples);

// The frames of samples `indices` of a dataset made with `config`, rendered in memory:
// TrainingFrame(lab->Observe(scene of SampleSpecFor(config, k)), spec), no grasps executed.
// A sample whose layout does not fit on the table (the simulator's RESOURCE_EXHAUSTED) is
// skipped and counted in *skipped; clasp-data would fail on it. `lab` must outlive the source.
perception::FrameSource EngineFrameSource(GraspLab* lab, const EngineConfig& config,
                                          std::vector<std::int64_t> indices,
                                          int* skipped = nullptr);

}  // namespace clasp::data
