#include "services/perception/object_classifier.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace clasp::perception {

namespace {

// Profile of `stations` bins, higher half first (the object's ends are unordered in the image).
void PutProfile(const std::array<double, 8>& bins, double top, int first, FeatureVector* f) {
  double a = 0, b = 0;
  for (int i = 0; i < 4; ++i) {
    a += bins[i];
    b += bins[7 - i];
  }
  for (int i = 0; i < 8; ++i) {
    (*f)[first + i] = static_cast<float>((b > a ? bins[7 - i] : bins[i]) / top);
  }
}

// Features 48..64: the object's height over its footprint, binned along and across the
// principal axis of its minimum-area rectangle, and the share of its top that is flat. Robust
// to missing depth pixels (bins take the highest valid pixel) and to millimetre noise (the
// flat-top band is 15 % of the height).
void DepthShapeFeatures(const ObjectInstance& o, const cv::Rect& roi, const cv::Mat& height_m,
                        double h_max, FeatureVector* f) {
  for (int i = 48; i < kFeatureCount; ++i) (*f)[i] = -1.0f;
  if (height_m.empty() || h_max <= 0.0) return;
  const cv::RotatedRect& r = o.min_area_rect;
  // Long axis of the rectangle (OpenCV: angle of `width`'s side, degrees).
  double angle = r.angle * M_PI / 180.0;
  double length = r.size.width, width = r.size.height;
  if (width > length) {
    std::swap(length, width);
    angle += M_PI / 2;
  }
  if (length < 1.0 || width < 1.0) return;
  const double ca = std::cos(angle), sa = std::sin(angle);
  std::array<double, 8> along{}, across{};
  int flat = 0, valid = 0;
  for (int v = 0; v < roi.height; ++v) {
    const uchar* mk = o.mask.ptr<uchar>(roi.y + v) + roi.x;
    const float* h = height_m.ptr<float>(roi.y + v) + roi.x;
    for (int u = 0; u < roi.width; ++u) {
      if (!mk[u] || !std::isfinite(h[u])) continue;
      const double du = roi.x + u + 0.5 - r.center.x, dv = roi.y + v + 0.5 - r.center.y;
      const double s = du * ca + dv * sa, t = -du * sa + dv * ca;
      const int i = std::clamp(static_cast<int>((s / length + 0.5) * 8), 0, 7);
      const int j = std::clamp(static_cast<int>((t / width + 0.5) * 8), 0, 7);
      along[i] = std::max<double>(along[i], h[u]);
      across[j] = std::max<double>(across[j], h[u]);
      ++valid;
      flat += h[u] >= 0.85 * h_max;
    }
  }
  if (valid == 0) return;
  PutProfile(along, h_max, 48, f);
  PutProfile(across, h_max, 56, f);
  (*f)[64] = static_cast<float>(1.0 * flat / valid);
}

}  // namespace

FeatureVector ExtractFeatures(const ObjectInstance& o, const cv::Mat& rgb,
                              const cv::Mat& height_m) {
  FeatureVector f{};
  const double length = std::max(o.length_m, 1e-6);
  f[0] = static_cast<float>(o.length_m);
  f[1] = static_cast<float>(o.width_m);
  f[2] = height_m.empty() ? -1.0f : static_cast<float>(o.height_m);
  f[3] = static_cast<float>(o.width_m / length);
  const double rect_area = std::max(1.0, static_cast<double>(o.min_area_rect.size.area()));
  const double fill = std::min(1.0, o.area_px / rect_area);
  f[4] = static_cast<float>(fill * o.length_m * o.width_m);
  f[5] = static_cast<float>(fill);
  const double hull_area = o.convex_hull_px.size() >= 3 ? cv::contourArea(o.convex_hull_px) : 0;
  f[6] = static_cast<float>(hull_area > 0 ? std::min(1.0, o.area_px / hull_area) : 1.0);

  // Height statistics and colour over the mask.
  const cv::Rect roi(o.box.x_px, o.box.y_px, o.box.width_px, o.box.height_px);
  double h_sum = 0, h_sq = 0, h_max = 0;
  int h_n = 0;
  std::array<double, 12> hue{};
  double sat_sum = 0, val_sum = 0, grey = 0;
  int n = 0;
  cv::Mat hsv;
  cv::cvtColor(rgb(roi), hsv, cv::COLOR_RGB2HSV_FULL);
  for (int v = 0; v < roi.height; ++v) {
    const uchar* mk = o.mask.ptr<uchar>(roi.y + v) + roi.x;
    const cv::Vec3b* c = hsv.ptr<cv::Vec3b>(v);
    const float* h = height_m.empty() ? nullptr : height_m.ptr<float>(roi.y + v) + roi.x;
    for (int u = 0; u < roi.width; ++u) {
      if (!mk[u]) continue;
      ++n;
      const double s = c[u][1] / 255.0, val = c[u][2] / 255.0;
      sat_sum += s;
      val_sum += val;
      if (s < 0.18 || val < 0.15) {
        grey += 1;
      } else {
        hue[std::min(11, c[u][0] * 12 / 256)] += s;
      }
      if (h && std::isfinite(h[u])) {
        h_sum += h[u];
        h_sq += h[u] * h[u];
        h_max = std::max<double>(h_max, h[u]);
        ++h_n;
      }
    }
  }
  if (h_n > 0 && h_max > 0) {
    const double mean = h_sum / h_n;
    f[7] = static_cast<float>(mean / h_max);
    f[8] = static_cast<float>(std::sqrt(std::max(0.0, h_sq / h_n - mean * mean)) / h_max);
  } else {
    f[7] = -1.0f;
    f[8] = -1.0f;
  }

  // Width profile resampled to 16 stations, normalised, wider end first.
  std::array<double, 16> prof{};
  const auto& wp = o.width_profile_m;
  if (!wp.empty()) {
    for (int i = 0; i < 16; ++i) {
      prof[i] = wp[std::min(wp.size() - 1, static_cast<size_t>((i + 0.5) * wp.size() / 16))];
    }
  }
  const double wmax = std::max(1e-9, *std::max_element(prof.begin(), prof.end()));
  double first = 0, second = 0;
  for (int i = 0; i < 8; ++i) {
    first += prof[i];
    second += prof[15 - i];
  }
  for (int i = 0; i < 16; ++i) {
    f[9 + i] = static_cast<float>((second > first ? prof[15 - i] : prof[i]) / wmax);
  }

  // Hu moments of the mask (log scale), and colour.
  const cv::Moments m = cv::moments(o.mask(roi), true);
  double hu[7];
  cv::HuMoments(m, hu);
  for (int i = 0; i < 7; ++i) {
    f[25 + i] = static_cast<float>(
        hu[i] == 0 ? 0.0 : -std::copysign(1.0, hu[i]) * std::log10(std::abs(hu[i])));
  }
  double hue_total = 0;
  for (double h : hue) hue_total += h;
  for (int i = 0; i < 12; ++i)
    f[32 + i] = static_cast<float>(hue_total > 0 ? hue[i] / hue_total : 0);
  f[44] = static_cast<float>(n ? sat_sum / n : 0);
  f[45] = static_cast<float>(n ? val_sum / n : 0);
  f[46] = static_cast<float>(n ? grey / n : 0);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(o.mask(roi).clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  double perimeter = 0;
  for (const auto& c : contours) perimeter += cv::arcLength(c, true);
  f[47] = static_cast<float>(o.area_px > 0 ? perimeter * perimeter / (4 * M_PI * o.area_px) : 0);
  DepthShapeFeatures(o, roi, height_m, h_max, &f);
  return f;
}

absl::StatusOr<ObjectClassifier> ObjectClassifier::Train(const std::vector<TrainingSample>& samples,
                                                         const TrainOptions& options) {
  if (samples.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("training needs at least 2 samples, got ", samples.size()));
  }
  cv::Mat x(static_cast<int>(samples.size()), kFeatureCount, CV_32F);
  cv::Mat y(static_cast<int>(samples.size()), 1, CV_32S);
  std::vector<int> labels;
  for (size_t i = 0; i < samples.size(); ++i) {
    std::copy(samples[i].features.begin(), samples[i].features.end(), x.ptr<float>(i));
    y.at<int>(i) = static_cast<int>(samples[i].label);
    labels.push_back(y.at<int>(i));
  }
  std::sort(labels.begin(), labels.end());
  if (std::unique(labels.begin(), labels.end()) - labels.begin() < 2) {
    return absl::InvalidArgumentError("training needs samples of at least 2 distinct labels");
  }
  try {
    cv::theRNG().state = options.seed;
    ObjectClassifier c;
    c.model_ = cv::ml::RTrees::create();
    c.model_->setMaxDepth(options.max_depth);
    c.model_->setMinSampleCount(options.min_sample_count);
    c.model_->setCalculateVarImportance(false);
    c.model_->setActiveVarCount(0);
    c.model_->setTermCriteria(cv::TermCriteria(cv::TermCriteria::MAX_ITER, options.num_trees, 0.0));
    // Response type: categorical.
    cv::Mat var_type(kFeatureCount + 1, 1, CV_8U, cv::Scalar(cv::ml::VAR_ORDERED));
    var_type.at<uchar>(kFeatureCount) = cv::ml::VAR_CATEGORICAL;
    auto data = cv::ml::TrainData::create(x, cv::ml::ROW_SAMPLE, y, cv::noArray(), cv::noArray(),
                                          cv::noArray(), var_type);
    if (!c.model_->train(data)) return absl::InternalError("RTrees training failed");
    return c;
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("RTrees training failed: ", e.what()));
  }
}

absl::StatusOr<ObjectClassifier> ObjectClassifier::Load(const std::string& path) {
  if (!std::filesystem::exists(path)) {
    return absl::NotFoundError(absl::StrCat("classifier model '", path, "' does not exist"));
  }
  ObjectClassifier c;
  try {
    c.model_ = cv::Algorithm::load<cv::ml::RTrees>(path);
  } catch (const cv::Exception& e) {
    return absl::NotFoundError(
        absl::StrCat("cannot read classifier model '", path, "': ", e.what()));
  }
  if (c.model_.empty() || !c.model_->isTrained()) {
    return absl::InvalidArgumentError(
        absl::StrCat("'", path, "' does not hold a trained RTrees classifier"));
  }
  if (c.model_->getVarCount() != kFeatureCount) {
    return absl::InvalidArgumentError(absl::StrCat("classifier model '", path, "' has ",
                                                   c.model_->getVarCount(), " features, want ",
                                                   kFeatureCount));
  }
  return c;
}

absl::Status ObjectClassifier::Save(const std::string& path) const {
  if (!trained()) return absl::FailedPreconditionError("cannot save an untrained classifier");
  try {
    model_->save(path);
  } catch (const cv::Exception& e) {
    return absl::InternalError(
        absl::StrCat("cannot write classifier model '", path, "': ", e.what()));
  }
  if (!std::filesystem::exists(path)) {
    return absl::InternalError(absl::StrCat("cannot write classifier model '", path, "'"));
  }
  return absl::OkStatus();
}

absl::StatusOr<ClassScores> ObjectClassifier::Score(const FeatureVector& features) const {
  if (!trained()) return absl::FailedPreconditionError("classifier is not trained");
  cv::Mat x(1, kFeatureCount, CV_32F, const_cast<float*>(features.data()));
  cv::Mat votes;
  try {
    model_->getVotes(x, votes, 0);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("RTrees voting failed: ", e.what()));
  }
  // Row 0 holds the class labels, row 1 the vote counts of our sample.
  ClassScores scores{};
  double total = 0;
  for (int j = 0; j < votes.cols; ++j) total += votes.at<int>(1, j);
  if (total <= 0) return scores;
  for (int j = 0; j < votes.cols; ++j) {
    const int label = votes.at<int>(0, j);
    if (label >= 1 && label <= kNumObjectClasses) scores[label - 1] = votes.at<int>(1, j) / total;
  }
  return scores;
}

absl::StatusOr<double> ObjectClassifier::Accuracy(
    const std::vector<TrainingSample>& samples) const {
  if (samples.empty()) return absl::InvalidArgumentError("no samples to evaluate");
  int correct = 0;
  for (const auto& s : samples) {
    auto scores = Score(s.features);
    if (!scores.ok()) return scores.status();
    ObjectInstance tmp;
    ApplyScores(*scores, 0.0, &tmp);
    correct += tmp.best_class == s.label;
  }
  return static_cast<double>(correct) / samples.size();
}

void ApplyScores(const ClassScores& scores, double min_score, ObjectInstance* o) {
  o->class_scores = scores;
  int best = -1;
  double total = 0;
  for (int i = 0; i < kNumObjectClasses; ++i) {
    total += scores[i];
    if (best < 0 || scores[i] > scores[best]) best = i;
  }
  // Unknown wins when its remainder beats every class.
  const double unknown = std::max(0.0, 1.0 - total);
  if (best < 0 || scores[best] < min_score || scores[best] < unknown) {
    o->best_class = ObjectClass::kUnknown;
    o->best_score = unknown;
  } else {
    o->best_class = static_cast<ObjectClass>(best + 1);
    o->best_score = scores[best];
  }
}

}  // namespace clasp::perception
