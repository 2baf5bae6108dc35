#pragma once
// Object classifier of the target-grounding pathway: scores an instance over the 15 classes
// (+ unknown) from shape, depth and colour features, with an OpenCV random forest (cv::ml::RTrees)
// trained from labelled instances (simulator renders or synthetic scenes) and stored in a
// small model file (OpenCV FileStorage YAML/XML).

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "opencv2/ml.hpp"
#include "services/common/scene.h"

namespace clasp::perception {

// Feature layout (all float): 0 length_m, 1 width_m, 2 height_m (-1 without depth),
// 3 width/length, 4 footprint area m^2, 5 fill ratio (area / min-area-rect area), 6 hull
// solidity, 7 mean/max height, 8 height std/max (-1 without depth), 9..24 width profile /
// max width (wider end first), 25..31 log Hu moments, 32..43 hue histogram (12 bins,
// saturation-weighted, sums to 1), 44 mean saturation, 45 mean value, 46 grey fraction,
// 47 compactness perimeter^2 / (4 pi area); from depth (all -1 without depth): 48..55 height
// profile along the principal axis (8 stations, the highest point of each / the object's
// height, higher half first), 56..63 height profile across it (likewise), 64 flat-top share
// (pixels within 15 % of the top). The depth features tell shapes apart that colour no
// longer does (a cuboid from a semi-cylinder or a triangular prism of the same colour).
inline constexpr int kFeatureCount = 65;
using FeatureVector = std::array<float, kFeatureCount>;

// Features of a described instance (geometric fields filled, see DescribeInstance).
// `height_m` is the per-pixel height above the table (CV_32FC1, NaN invalid) or empty for
// RGB-only frames; `rgb` is the CV_8UC3 frame.
FeatureVector ExtractFeatures(const ObjectInstance& instance, const cv::Mat& rgb,
                              const cv::Mat& height_m);

struct TrainingSample {
  FeatureVector features{};
  ObjectClass label = ObjectClass::kUnknown;  // kUnknown allowed: distractors
};

struct TrainOptions {
  int num_trees = 100;
  int max_depth = 16;
  int min_sample_count = 2;
  std::uint64_t seed = 7;  // OpenCV's RNG is seeded with it: training is reproducible
};

// Classifier scores: per class (ObjectClass - 1), sum <= 1, the remainder is "unknown".
using ClassScores = std::array<double, kNumObjectClasses>;

class ObjectClassifier {
 public:
  // An untrained classifier: Score() returns FAILED_PRECONDITION.
  ObjectClassifier() = default;

  // Trains a random forest. Errors: INVALID_ARGUMENT with fewer than 2 samples or fewer than
  // 2 distinct labels; INTERNAL if OpenCV fails.
  static absl::StatusOr<ObjectClassifier> Train(const std::vector<TrainingSample>& samples,
                                                const TrainOptions& options = {});

  // Loads a model written by Save. Errors: NOT_FOUND if the file does not exist or cannot
  // be read; INVALID_ARGUMENT if it is not an RTrees model over kFeatureCount features.
  static absl::StatusOr<ObjectClassifier> Load(const std::string& path);

  // Writes the model (YAML if the path ends in .yml/.yaml, XML for .xml; .gz compresses).
  // Errors: FAILED_PRECONDITION if untrained; INTERNAL if the file cannot be written.
  absl::Status Save(const std::string& path) const;

  bool trained() const { return !model_.empty() && model_->isTrained(); }

  // Vote shares of the forest per class. Errors: FAILED_PRECONDITION if untrained.
  absl::StatusOr<ClassScores> Score(const FeatureVector& features) const;

  // Fraction of `samples` whose arg-max class equals the label (for evaluation).
  absl::StatusOr<double> Accuracy(const std::vector<TrainingSample>& samples) const;

 private:
  cv::Ptr<cv::ml::RTrees> model_;
};

// Fills class_scores, best_class and best_score of `instance` from `scores`; the best class
// is kUnknown when no class reaches `min_score`.
void ApplyScores(const ClassScores& scores, double min_score, ObjectInstance* instance);

}  // namespace clasp::perception
