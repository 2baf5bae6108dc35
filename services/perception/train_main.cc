// clasp-perception-train: trains the object classifier and writes the model file.
//
//   clasp-perception-train --out model.yml [--data DIR]... [--synthetic N] [--sizes 128,512]
//                          [--seed S] [--trees T] [--holdout F] [--write_synthetic DIR]
//
// Samples come from dataset directories (training_data.h format, e.g. written by the
// simulator) and/or N synthetic scenes (default 300 when no --data is given). A fraction
// --holdout (default 0.2) of the frames is held out and the accuracy on it printed, per
// depth/RGB-only. Reproducible: the same flags give the same model.

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "services/perception/training_data.h"

namespace {

int Fail(const std::string& msg) {
  std::fprintf(stderr, "clasp-perception-train: %s\n", msg.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace clasp::perception;
  std::string out, write_dir;
  std::vector<std::string> data_dirs;
  int synthetic = -1, trees = 100;
  double holdout = 0.2;
  std::uint64_t seed = 1;
  std::vector<int> sizes = {128, 512};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--out") out = value();
    else if (a == "--data") data_dirs.push_back(value());
    else if (a == "--synthetic") synthetic = std::atoi(value().c_str());
    else if (a == "--trees") trees = std::atoi(value().c_str());
    else if (a == "--holdout") holdout = std::atof(value().c_str());
    else if (a == "--seed") seed = std::strtoull(value().c_str(), nullptr, 10);
    else if (a == "--write_synthetic") write_dir = value();
    else if (a == "--sizes") {
      sizes.clear();
      for (const auto& s : absl::StrSplit(value(), ',')) {
        int v = 0;
        if (!absl::SimpleAtoi(s, &v)) return Fail("--sizes wants comma-separated integers");
        sizes.push_back(v);
      }
    } else {
      return Fail("unknown flag " + a + " (see the header of train_main.cc)");
    }
  }
  if (out.empty() && write_dir.empty()) return Fail("--out is required");
  if (synthetic < 0) synthetic = data_dirs.empty() ? 300 : 0;

  // Frames: directories first, then synthetic scenes.
  std::vector<LabelledFrame> frames;
  for (const auto& dir : data_dirs) {
    FrameSource src = DirectoryFrameSource(dir);
    for (;;) {
      auto f = src();
      if (!f.ok()) return Fail(std::string(f.status().message()));
      if (!*f) break;
      frames.push_back(**f);
    }
  }
  FrameSource syn = SyntheticFrameSource(synthetic, seed, sizes);
  for (int i = 0; i < synthetic; ++i) {
    auto f = syn();
    if (!f.ok()) return Fail(std::string(f.status().message()));
    if (!write_dir.empty()) {
      const auto st = WriteLabelledFrame(**f, write_dir, "synthetic_" + std::to_string(i));
      if (!st.ok()) return Fail(std::string(st.message()));
    }
    frames.push_back(**f);
  }
  std::printf("frames: %zu (%zu from directories, %d synthetic)\n", frames.size(),
              frames.size() - synthetic, synthetic);
  if (out.empty()) return 0;

  // Every k-th frame is held out.
  const int stride = holdout > 0 ? std::max(2, static_cast<int>(1.0 / holdout)) : 0;
  std::vector<TrainingSample> train, test_depth, test_rgb;
  HarvestOptions harvest;
  for (size_t i = 0; i < frames.size(); ++i) {
    const bool held = stride > 0 && static_cast<int>(i % stride) == stride - 1;
    if (!held) {
      auto s = SamplesFromFrame(frames[i], harvest);
      if (!s.ok()) return Fail(std::string(s.status().message()));
      train.insert(train.end(), s->begin(), s->end());
      continue;
    }
    HarvestOptions depth_only = harvest;
    depth_only.rgb_only_variant = false;
    auto sd = SamplesFromFrame(frames[i], depth_only);
    LabelledFrame rgb_only = frames[i];
    rgb_only.depth = cv::Mat();
    auto sr = SamplesFromFrame(rgb_only, harvest);
    if (!sd.ok() || !sr.ok()) return Fail("harvesting a held-out frame failed");
    test_depth.insert(test_depth.end(), sd->begin(), sd->end());
    test_rgb.insert(test_rgb.end(), sr->begin(), sr->end());
  }
  std::printf("samples: %zu train, %zu held-out rgbd, %zu held-out rgb-only\n", train.size(),
              test_depth.size(), test_rgb.size());
  TrainOptions topts;
  topts.num_trees = trees;
  topts.seed = seed;
  auto model = ObjectClassifier::Train(train, topts);
  if (!model.ok()) return Fail(std::string(model.status().message()));
  if (!test_depth.empty()) {
    std::printf("held-out accuracy rgbd: %.3f\n", model->Accuracy(test_depth).value_or(0));
  }
  if (!test_rgb.empty()) {
    std::printf("held-out accuracy rgb-only: %.3f\n", model->Accuracy(test_rgb).value_or(0));
  }
  const auto st = model->Save(out);
  if (!st.ok()) return Fail(std::string(st.message()));
  std::printf("model written to %s\n", out.c_str());
  return 0;
}
