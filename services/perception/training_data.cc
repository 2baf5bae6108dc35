#include "services/perception/training_data.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <random>

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/status_macros.h"
#include "services/perception/perceiver.h"
#include "services/perception/synthetic_scene.h"

namespace clasp::perception {
namespace {

constexpr double kDepthScaleM = 1e-4;

absl::Status HarvestOne(const LabelledFrame& frame, const cv::Mat& depth,
                        const HarvestOptions& options, std::vector<TrainingSample>* out) {
  const Perceiver perceiver;  // untrained: descriptors only
  PerceiveOptions popts;
  popts.segmentation = options.segmentation;
  popts.semantic = false;
  ASSIGN_OR_RETURN(PerceptionResult result,
                   perceiver.Perceive(frame.rgb, depth, frame.camera, "", popts));
  cv::Mat height;
  if (!result.scene.depth.empty()) {
    height = HeightAboveTable(result.scene.depth, frame.camera.intrinsics,
                              TablePlaneFromExtrinsics(frame.camera.X_BC));
  }
  // Ground-truth areas.
  std::map<int, int> gt_area;
  for (int v = 0; v < frame.instance_ids.rows; ++v) {
    const int* id = frame.instance_ids.ptr<int>(v);
    for (int u = 0; u < frame.instance_ids.cols; ++u) {
      if (id[u] >= 1 && id[u] <= 99) ++gt_area[id[u]];
    }
  }
  for (const auto& o : result.scene.objects) {
    std::map<int, int> overlap;
    const cv::Rect roi(o.box.x_px, o.box.y_px, o.box.width_px, o.box.height_px);
    for (int v = roi.y; v < roi.y + roi.height; ++v) {
      const uchar* m = o.mask.ptr<uchar>(v);
      const int* id = frame.instance_ids.ptr<int>(v);
      for (int u = roi.x; u < roi.x + roi.width; ++u) {
        if (m[u] && id[u] >= 1 && id[u] <= 99) ++overlap[id[u]];
      }
    }
    int best_id = 0;
    double best_iou = 0;
    for (const auto& [id, inter] : overlap) {
      const double iou = inter / (o.area_px + gt_area[id] - inter);
      if (iou > best_iou) {
        best_iou = iou;
        best_id = id;
      }
    }
    if (best_iou < options.min_iou || best_id > static_cast<int>(frame.classes.size())) continue;
    out->push_back({ExtractFeatures(o, frame.rgb, height), frame.classes[best_id - 1]});
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::vector<TrainingSample>> SamplesFromFrame(const LabelledFrame& frame,
                                                             const HarvestOptions& options) {
  if (frame.instance_ids.type() != CV_32SC1 || frame.instance_ids.size() != frame.rgb.size()) {
    return absl::InvalidArgumentError("instance_ids must be CV_32SC1 of the rgb size");
  }
  std::vector<TrainingSample> out;
  if (!frame.depth.empty()) RETURN_IF_ERROR(HarvestOne(frame, frame.depth, options, &out));
  if (frame.depth.empty() || options.rgb_only_variant) {
    RETURN_IF_ERROR(HarvestOne(frame, cv::Mat(), options, &out));
  }
  return out;
}

absl::StatusOr<std::vector<TrainingSample>> CollectSamples(const FrameSource& source,
                                                           const HarvestOptions& options,
                                                           int max_frames) {
  std::vector<TrainingSample> all;
  for (int i = 0; max_frames < 0 || i < max_frames; ++i) {
    ASSIGN_OR_RETURN(std::optional<LabelledFrame> frame, source());
    if (!frame) break;
    ASSIGN_OR_RETURN(std::vector<TrainingSample> samples, SamplesFromFrame(*frame, options));
    all.insert(all.end(), samples.begin(), samples.end());
  }
  return all;
}

FrameSource SyntheticFrameSource(int num_frames, std::uint64_t seed, std::vector<int> sizes_px) {
  if (sizes_px.empty()) sizes_px = {512};
  auto next = std::make_shared<int>(0);
  return [=]() -> absl::StatusOr<std::optional<LabelledFrame>> {
    if (*next >= num_frames) return std::optional<LabelledFrame>();
    const int i = (*next)++;
    std::mt19937_64 rng(seed * 1000003 + i);
    std::uniform_int_distribution<int> count(3, 10);
    std::uniform_real_distribution<double> tilt(0.0, 0.17);
    const CameraModel cam =
        synthetic::TopDownCamera(sizes_px[i % sizes_px.size()], 0.9, 0.62, tilt(rng));
    ASSIGN_OR_RETURN(synthetic::SyntheticScene scene,
                     synthetic::RandomScene(count(rng), rng(), cam, /*with_zones=*/true));
    const synthetic::SyntheticFrame f = synthetic::Render(scene, 0.0005, rng());
    LabelledFrame frame{f.rgb, f.depth, cam, f.instance_ids, {}};
    for (const auto& o : scene.objects) frame.classes.push_back(o.object_class);
    return std::optional<LabelledFrame>(std::move(frame));
  };
}

FrameSource DirectoryFrameSource(const std::string& dir) {
  auto names = std::make_shared<std::vector<std::string>>();
  auto next = std::make_shared<size_t>(0);
  auto listed = std::make_shared<bool>(false);
  return [=]() -> absl::StatusOr<std::optional<LabelledFrame>> {
    if (!*listed) {
      std::error_code ec;
      if (!std::filesystem::is_directory(dir, ec)) {
        return absl::NotFoundError(absl::StrCat("dataset directory '", dir, "' does not exist"));
      }
      for (const auto& e : std::filesystem::directory_iterator(dir)) {
        if (e.path().extension() == ".json") names->push_back(e.path().stem().string());
      }
      std::sort(names->begin(), names->end());
      *listed = true;
    }
    if (*next >= names->size()) return std::optional<LabelledFrame>();
    ASSIGN_OR_RETURN(LabelledFrame f, ReadLabelledFrame(dir, (*names)[(*next)++]));
    return std::optional<LabelledFrame>(std::move(f));
  };
}

absl::Status WriteLabelledFrame(const LabelledFrame& frame, const std::string& dir,
                                const std::string& name) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  const std::string base = (std::filesystem::path(dir) / name).string();
  nlohmann::json j;
  const auto& k = frame.camera.intrinsics;
  std::vector<double> X(16);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) X[r * 4 + c] = frame.camera.X_BC.matrix()(r, c);
  }
  j["camera"] = {
      {"width_px", k.width_px}, {"height_px", k.height_px}, {"fx_px", k.fx_px}, {"fy_px", k.fy_px},
      {"cx_px", k.cx_px},       {"cy_px", k.cy_px},         {"X_BC", X}};
  std::vector<std::string> classes;
  for (ObjectClass c : frame.classes) classes.push_back(ObjectClassName(c));
  j["classes"] = classes;
  j["depth_scale_m"] = kDepthScaleM;
  std::ofstream(base + ".json") << j.dump(1);
  cv::Mat bgr, ids16;
  cv::cvtColor(frame.rgb, bgr, cv::COLOR_RGB2BGR);
  bool ok = cv::imwrite(base + ".rgb.png", bgr);
  frame.instance_ids.convertTo(ids16, CV_16UC1);
  ok &= cv::imwrite(base + ".ids.png", ids16);
  if (!frame.depth.empty()) {
    cv::Mat d = frame.depth / kDepthScaleM, d16;
    d.setTo(0, frame.depth != frame.depth);  // NaN → 0
    d.convertTo(d16, CV_16UC1);
    ok &= cv::imwrite(base + ".depth.png", d16);
  }
  if (!ok) return absl::InternalError(absl::StrCat("cannot write sample '", base, "'"));
  return absl::OkStatus();
}

absl::StatusOr<LabelledFrame> ReadLabelledFrame(const std::string& dir, const std::string& name) {
  const std::string base = (std::filesystem::path(dir) / name).string();
  std::ifstream in(base + ".json");
  if (!in) return absl::NotFoundError(absl::StrCat("missing '", base, ".json'"));
  LabelledFrame f;
  try {
    const nlohmann::json j = nlohmann::json::parse(in);
    const auto& c = j.at("camera");
    f.camera.intrinsics = {c.at("width_px").get<int>(), c.at("height_px").get<int>(),
                           c.at("fx_px").get<double>(), c.at("fy_px").get<double>(),
                           c.at("cx_px").get<double>(), c.at("cy_px").get<double>()};
    const auto X = c.at("X_BC").get<std::vector<double>>();
    if (X.size() != 16)
      return absl::InvalidArgumentError(absl::StrCat(base, ": X_BC needs 16 numbers"));
    for (int r = 0; r < 4; ++r) {
      for (int col = 0; col < 4; ++col) f.camera.X_BC.matrix()(r, col) = X[r * 4 + col];
    }
    for (const auto& n : j.at("classes"))
      f.classes.push_back(ObjectClassFromName(n.get<std::string>()));
    const double scale = j.value("depth_scale_m", kDepthScaleM);
    const cv::Mat bgr = cv::imread(base + ".rgb.png", cv::IMREAD_COLOR);
    if (bgr.empty()) return absl::NotFoundError(absl::StrCat("missing '", base, ".rgb.png'"));
    cv::cvtColor(bgr, f.rgb, cv::COLOR_BGR2RGB);
    const cv::Mat ids = cv::imread(base + ".ids.png", cv::IMREAD_UNCHANGED);
    if (ids.empty()) return absl::NotFoundError(absl::StrCat("missing '", base, ".ids.png'"));
    ids.convertTo(f.instance_ids, CV_32SC1);
    const cv::Mat d16 = cv::imread(base + ".depth.png", cv::IMREAD_UNCHANGED);
    if (!d16.empty()) {
      d16.convertTo(f.depth, CV_32FC1, scale);
      f.depth.setTo(std::numeric_limits<float>::quiet_NaN(), d16 == 0);
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(base, ".json: ", e.what()));
  }
  return f;
}

}  // namespace clasp::perception
