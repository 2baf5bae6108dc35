// clasp-perception-train: trains the object classifier and writes the model file.
//
//   clasp-perception-train --out model.yml [--data DIR]... [--synthetic N] [--sizes 128,512]
//                          [--seed S] [--trees T] [--holdout F] [--write_synthetic DIR]
//                          [--eval_data DIR] [--eval_synthetic N]
//
// Samples come from dataset directories (training_data.h format, e.g. written by the
// simulator) and/or N synthetic scenes (default 300 when no --data is given). A fraction
// --holdout (default 0.2) of the frames is held out and the accuracy on it printed, per
// depth/RGB-only. Reproducible: the same flags give the same model.
// --eval_data / --eval_synthetic then run the whole default pathway (segmentation and the new
// model) on those frames and print, per image size, instance recall (a ground-truth object
// matched by a perceived mask with IoU >= 0.5), the share matched with IoU >= 0.85, the mean
// IoU of matches and the class accuracy of matches: the simulator evaluation protocol.

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "opencv2/core.hpp"
#include "services/perception/perceiver.h"
#include "services/perception/training_data.h"

namespace {

int Fail(const std::string& msg) {
  std::fprintf(stderr, "clasp-perception-train: %s\n", msg.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace clasp::perception;
  std::string out, write_dir, eval_dir;
  int eval_synthetic = 0;
  std::vector<std::string> data_dirs;
  int synthetic = -1, trees = 100;
  double holdout = 0.2;
  std::uint64_t seed = 1;
  std::vector<int> sizes = {128, 512};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--out")
      out = value();
    else if (a == "--data")
      data_dirs.push_back(value());
    else if (a == "--synthetic")
      synthetic = std::atoi(value().c_str());
    else if (a == "--trees")
      trees = std::atoi(value().c_str());
    else if (a == "--holdout")
      holdout = std::atof(value().c_str());
    else if (a == "--seed")
      seed = std::strtoull(value().c_str(), nullptr, 10);
    else if (a == "--write_synthetic")
      write_dir = value();
    else if (a == "--eval_data")
      eval_dir = value();
    else if (a == "--eval_synthetic")
      eval_synthetic = std::atoi(value().c_str());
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

  // Evaluation of the whole default pathway.
  std::vector<LabelledFrame> eval;
  if (!eval_dir.empty()) {
    FrameSource src = DirectoryFrameSource(eval_dir);
    for (;;) {
      auto f = src();
      if (!f.ok()) return Fail(std::string(f.status().message()));
      if (!*f) break;
      eval.push_back(**f);
    }
  }
  FrameSource esyn = SyntheticFrameSource(eval_synthetic, seed + 7919, sizes);
  for (int i = 0; i < eval_synthetic; ++i) eval.push_back(*esyn().value());
  if (eval.empty()) return 0;
  const Perceiver perceiver(*std::move(model));
  struct Tally {
    int objects = 0, found = 0, tight = 0, correct = 0;
    double iou = 0;
    std::map<std::string, int> loose;  // class -> matches below IoU 0.85
  };
  std::map<int, Tally> by_size;
  for (const auto& f : eval) {
    auto r = perceiver.Perceive(f.rgb, f.depth, f.camera, "");
    if (!r.ok()) return Fail(std::string(r.status().message()));
    Tally& t = by_size[f.rgb.cols];
    for (size_t k = 0; k < f.classes.size(); ++k) {
      const cv::Mat gt = f.instance_ids == static_cast<int>(k) + 1;
      const double gt_area = cv::countNonZero(gt);
      if (gt_area == 0) continue;
      ++t.objects;
      double best = 0;
      const clasp::ObjectInstance* match = nullptr;
      for (const auto& o : r->scene.objects) {
        const double inter = cv::countNonZero(gt & o.mask);
        const double iou = inter / (gt_area + o.area_px - inter);
        if (iou > best) {
          best = iou;
          match = &o;
        }
      }
      if (best < 0.5) continue;
      ++t.found;
      t.tight += best >= 0.85;
      if (best < 0.85) ++t.loose[clasp::ObjectClassName(f.classes[k])];
      t.iou += best;
      t.correct += match->best_class == f.classes[k];
    }
  }
  for (const auto& [size, t] : by_size) {
    std::printf(
        "eval %dpx: %d objects, recall %.3f, IoU>=0.85 %.3f, mean IoU %.3f, "
        "class accuracy %.3f\n",
        size, t.objects, t.objects ? 1.0 * t.found / t.objects : 0.0,
        t.objects ? 1.0 * t.tight / t.objects : 0.0, t.found ? t.iou / t.found : 0.0,
        t.found ? 1.0 * t.correct / t.found : 0.0);
    std::printf("  below IoU 0.85:");
    for (const auto& [name, n] : t.loose) std::printf(" %s %d", name.c_str(), n);
    std::printf("\n");
  }
  return 0;
}
