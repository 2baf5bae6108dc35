#include "services/perception/perceiver.h"

#include <cmath>
#include <limits>
#include <map>
#include <utility>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"
#include "services/common/status_macros.h"
#include "services/perception/part_joining.h"
#include "services/perception/semantic_pathway.h"

namespace clasp::perception {
namespace {

std::string SizeString(const cv::Size& s) { return absl::StrCat(s.width, "x", s.height); }

absl::Status ValidateInputs(const cv::Mat& rgb, const CameraModel& camera,
                            const PerceiveOptions& options) {
  if (rgb.empty()) return absl::InvalidArgumentError("rgb is empty");
  if (rgb.type() != CV_8UC3) {
    return absl::InvalidArgumentError(
        absl::StrCat("rgb must be CV_8UC3 (8-bit RGB), got ", cv::typeToString(rgb.type())));
  }
  if (rgb.cols > options.max_image_side_px || rgb.rows > options.max_image_side_px) {
    return absl::InvalidArgumentError(
        absl::StrCat("rgb is ", SizeString(rgb.size()),
                     " px, larger than max_image_side_px=", options.max_image_side_px));
  }
  RETURN_IF_ERROR(ValidateIntrinsics(camera.intrinsics));
  if (camera.intrinsics.width_px != rgb.cols || camera.intrinsics.height_px != rgb.rows) {
    return absl::InvalidArgumentError(absl::StrCat(
        "intrinsics.width_px x height_px (", camera.intrinsics.width_px, "x",
        camera.intrinsics.height_px, ") differ from the rgb size (", SizeString(rgb.size()), ")"));
  }
  if (!camera.X_BC.matrix().allFinite()) {
    return absl::InvalidArgumentError("camera.X_BC must be finite");
  }
  if (!options.exclusion_mask.empty() &&
      (options.exclusion_mask.type() != CV_8UC1 || options.exclusion_mask.size() != rgb.size())) {
    return absl::InvalidArgumentError(
        absl::StrCat("exclusion_mask must be CV_8UC1 of the rgb size ", SizeString(rgb.size()),
                     ", got ", cv::typeToString(options.exclusion_mask.type()), " ",
                     SizeString(options.exclusion_mask.size())));
  }
  if (options.backend == PerceptionBackend::kOracle) {
    if (options.oracle == nullptr) {
      return absl::InvalidArgumentError("the oracle backend needs options.oracle");
    }
    const cv::Mat& ids = options.oracle->instance_ids;
    if (ids.type() != CV_32SC1 || ids.size() != rgb.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "oracle.instance_ids must be CV_32SC1 of the rgb size ", SizeString(rgb.size()), ", got ",
          cv::typeToString(ids.type()), " ", SizeString(ids.size())));
    }
  }
  return absl::OkStatus();
}

// Instance masks from a label image: (id, full-size mask) for labels with >= min_area pixels.
struct LabelMask {
  int id;
  cv::Mat mask;
  cv::Rect box;
};
// Image-sized instance masks from a per-thread pool: a buffer is handed out again once every
// holder of the previous scene has released it (its reference count is back to the pool's
// own). Fresh 256 KB buffers for every instance of every 512x512 frame cost page faults that
// took longer than the segmentation.
class MaskPool {
 public:
  // A zeroed CV_8UC1 mask of `size`.
  cv::Mat Get(const cv::Size& size) {
    for (cv::Mat& m : buffers_) {
      if (m.size() == size && m.u != nullptr && m.u->refcount == 1) {
        m.setTo(0);
        return m;
      }
    }
    cv::Mat m = cv::Mat::zeros(size, CV_8UC1);
    if (bytes_ + m.total() > kMaxBytes) {
      // Forget released buffers (of other sizes) first; if still over, do not pool this one.
      std::erase_if(buffers_, [&](const cv::Mat& b) {
        if (b.u->refcount != 1) return false;
        bytes_ -= b.total();
        return true;
      });
      if (bytes_ + m.total() > kMaxBytes) return m;
    }
    bytes_ += m.total();
    buffers_.push_back(m);
    return m;
  }

 private:
  // 64 masks of 512x512 (16 of 1024x1024) per thread.
  static constexpr size_t kMaxBytes = 16u << 20;
  std::vector<cv::Mat> buffers_;
  size_t bytes_ = 0;
};

std::vector<LabelMask> MasksFromLabels(const cv::Mat& labels, int min_label, int max_label,
                                       int min_area) {
  thread_local MaskPool pool;
  std::vector<cv::Rect> boxes(max_label + 1);
  std::vector<int> area(max_label + 1, 0);
  for (int v = 0; v < labels.rows; ++v) {
    const int* l = labels.ptr<int>(v);
    for (int u = 0; u < labels.cols; ++u) {
      const int id = l[u];
      if (id < min_label || id > max_label) continue;
      if (area[id]++ == 0) {
        boxes[id] = cv::Rect(u, v, 1, 1);
      } else {
        boxes[id] |= cv::Rect(u, v, 1, 1);
      }
    }
  }
  std::vector<LabelMask> out;
  for (int id = min_label; id <= max_label; ++id) {
    if (area[id] < std::max(1, min_area)) continue;
    cv::Mat mask = pool.Get(labels.size());
    cv::Mat roi = mask(boxes[id]);
    cv::compare(labels(boxes[id]), id, roi, cv::CMP_EQ);
    out.push_back({id, mask, boxes[id]});
  }
  return out;
}

// The geometric pathway's instances: foreground, instance labels (the arm's base column
// dropped when the extrinsics are known), a description of each, and class scores when the
// classifier is trained.
absl::Status AddGeometricInstances(const cv::Mat& rgb, const FrameGeometry& g,
                                   const PerceiveOptions& options,
                                   const ObjectClassifier& classifier,
                                   SegmentationWorkspace* workspace, StreamState* state,
                                   Scene* scene) {
  const SegmentationOptions& seg = options.segmentation;
  const cv::Mat fg = ForegroundMask(rgb, g, seg, options.exclusion_mask, &state->colour_model,
                                    options.zones, workspace);
  int n = 0;
  // Weak joins (touching objects or parts of one) are decided by the classifier.
  const bool verify = seg.verify_weak_joins && classifier.trained();
  std::vector<WeakJoin> weak;
  cv::Mat labels = LabelInstances(rgb, fg, g, seg, &n, workspace, verify ? &weak : nullptr);
  // The arm's base column is at the origin of B only when the extrinsics are known.
  const cv::Mat arm = options.extrinsics_known ? ArmBaseRegion(g.camera, seg) : cv::Mat();
  if (verify) {
    RETURN_IF_ERROR(JoinPartsByClassifier(weak, rgb, g, seg, classifier, arm, &labels, &n));
  }
  if (!arm.empty()) DropLabelsInRegion(arm, &labels, &n);
  for (auto& [id, mask, box] : MasksFromLabels(labels, 1, n, 1)) {
    ASSIGN_OR_RETURN(ObjectInstance o, DescribeInstance(mask, rgb, g, seg, id, box));
    if (classifier.trained()) {
      ASSIGN_OR_RETURN(const ClassScores scores,
                       classifier.Score(ExtractFeatures(o, rgb, g.height_m)));
      ApplyScores(scores, options.min_class_score, &o);
    }
    scene->objects.push_back(std::move(o));
  }
  return absl::OkStatus();
}

// The oracle backend's instances: the simulator's instance ids and classes, described by
// the same geometric description.
absl::Status AddOracleInstances(const cv::Mat& rgb, const FrameGeometry& g,
                                const PerceiveOptions& options, Scene* scene) {
  const OracleInput& oracle = *options.oracle;
  const SegmentationOptions& seg = options.segmentation;
  for (auto& [id, mask, box] : MasksFromLabels(oracle.instance_ids, 1, 99, seg.min_area_px)) {
    if (id > static_cast<int>(oracle.classes.size())) {
      return absl::InvalidArgumentError(absl::StrCat("oracle.classes has ", oracle.classes.size(),
                                                     " entries but instance id ", id,
                                                     " is in oracle.instance_ids"));
    }
    ASSIGN_OR_RETURN(ObjectInstance o, DescribeInstance(mask, rgb, g, seg, id, box));
    ClassScores scores{};
    const ObjectClass c = oracle.classes[id - 1];
    if (c != ObjectClass::kUnknown) scores[static_cast<int>(c) - 1] = 1.0;
    ApplyScores(scores, 0.0, &o);
    scene->objects.push_back(std::move(o));
  }
  return absl::OkStatus();
}

// Target grounding: parses the instruction, ranks the scene's candidates and resolves the
// destination zone; failures land in result's target/destination statuses, not the call's.
void GroundTarget(std::string_view instruction, const PerceiveOptions& options,
                  PerceptionResult* result) {
  auto parsed = language::ParseInstruction(instruction);
  if (!parsed.ok()) {
    result->target_status = parsed.status();
    return;
  }
  result->instruction = *parsed;
  const Scene& scene = result->scene;
  auto candidates = ResolveTarget(parsed->target, scene, options.resolver);
  if (!candidates.ok()) {
    result->target_status = candidates.status();
    return;
  }
  result->target_status = absl::OkStatus();
  result->candidates = *std::move(candidates);
  ObjectClass cls = parsed->target.object.object_class;
  for (const auto& o : scene.objects) {
    if (o.id == result->candidates.front().object_id) cls = o.best_class;
  }
  auto zone = ResolveDestination(parsed->destination, cls, scene.zones);
  result->destination_status = zone.status();
  if (zone.ok()) result->destination = *zone;
}

}  // namespace

absl::StatusOr<cv::Mat> DepthToMetres(const cv::Mat& depth, const cv::Size& rgb_size) {
  if (depth.type() != CV_32FC1 && depth.type() != CV_16UC1) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth must be CV_32FC1 (metres) or CV_16UC1 (millimetres), got ",
                     cv::typeToString(depth.type())));
  }
  if (depth.size() != rgb_size) {
    return absl::InvalidArgumentError(absl::StrCat("depth size ", SizeString(depth.size()),
                                                   " differs from the rgb size ",
                                                   SizeString(rgb_size)));
  }
  cv::Mat metres;
  if (depth.type() == CV_16UC1) {
    depth.convertTo(metres, CV_32FC1, 0.001);
    metres.setTo(std::numeric_limits<float>::quiet_NaN(), depth == 0);
  } else {
    metres = depth;
  }
  int valid = 0;
  for (int v = 0; v < metres.rows && valid == 0; ++v) {
    const float* z = metres.ptr<float>(v);
    for (int u = 0; u < metres.cols; ++u) {
      if (std::isfinite(z[u]) && z[u] > 0) {
        ++valid;
        break;
      }
    }
  }
  if (valid == 0) {
    return absl::InvalidArgumentError("depth has no valid pixel (all NaN, zero or negative)");
  }
  return metres;
}

absl::StatusOr<Perceiver> Perceiver::FromModelFile(const std::string& model_path) {
  ASSIGN_OR_RETURN(ObjectClassifier classifier, ObjectClassifier::Load(model_path));
  return Perceiver(std::move(classifier));
}

absl::StatusOr<PerceptionResult> Perceiver::Perceive(const cv::Mat& rgb, const cv::Mat& depth,
                                                     const CameraModel& camera,
                                                     std::string_view instruction,
                                                     const PerceiveOptions& options) const {
  StreamState state;
  return PerceiveWithState(rgb, depth, camera, instruction, options, &state);
}

absl::StatusOr<PerceptionResult> Perceiver::PerceiveWithState(
    const cv::Mat& rgb, const cv::Mat& depth, const CameraModel& camera_in,
    std::string_view instruction, const PerceiveOptions& options, StreamState* state) const {
  RETURN_IF_ERROR(ValidateInputs(rgb, camera_in, options));
  FrameGeometry g;
  g.camera = camera_in;
  if (!depth.empty()) {
    ASSIGN_OR_RETURN(g.depth_m, DepthToMetres(depth, rgb.size()));
  } else if (!options.extrinsics_known) {
    return absl::InvalidArgumentError(
        "RGB-only perception needs the camera extrinsics camera.X_BC (extrinsics_known=false "
        "requires depth)");
  }
  try {
    // Table plane: from the extrinsics, or fitted once per stream.
    if (options.extrinsics_known) {
      g.plane = TablePlaneFromExtrinsics(g.camera.X_BC);
    } else {
      if (!state->fitted_plane) {
        ASSIGN_OR_RETURN(state->fitted_plane,
                         FitTablePlaneRansac(g.depth_m, g.camera.intrinsics, options.ransac));
      }
      g.plane = *state->fitted_plane;
      g.camera.X_BC = BaseFrameFromPlane(g.plane);
    }
    // Frame-sized intermediates live in a per-thread workspace per image size (see
    // SegmentationWorkspace; callers may alternate sizes); nothing in the result refers to them.
    thread_local std::map<std::pair<int, int>, SegmentationWorkspace> workspaces;
    if (workspaces.size() > 4 && !workspaces.count({rgb.cols, rgb.rows})) workspaces.clear();
    SegmentationWorkspace& workspace = workspaces[{rgb.cols, rgb.rows}];
    if (!g.depth_m.empty()) {
      HeightAboveTableInto(g.depth_m, g.camera.intrinsics, g.plane, &workspace.height_m);
      g.height_m = workspace.height_m;
    }

    PerceptionResult result;
    Scene& scene = result.scene;
    scene.camera = g.camera;
    scene.rgb = rgb;
    scene.depth = g.depth_m;
    scene.zones = options.zones;
    if (options.backend == PerceptionBackend::kGeometric) {
      RETURN_IF_ERROR(
          AddGeometricInstances(rgb, g, options, classifier_, &workspace, state, &scene));
    } else {
      RETURN_IF_ERROR(AddOracleInstances(rgb, g, options, &scene));
    }
    if (options.semantic) {
      scene.global_descriptor = GlobalDescriptor(rgb);
      scene.summary = SceneSummary(scene);
    }
    if (!instruction.empty()) GroundTarget(instruction, options, &result);
    ++state->frames;
    return result;
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV failed in perception: ", e.what()));
  }
}

absl::StatusOr<PerceptionResult> PerceptionStream::Next(const cv::Mat& rgb, const cv::Mat& depth,
                                                        const CameraModel& camera,
                                                        std::string_view instruction) {
  return perceiver_->PerceiveWithState(rgb, depth, camera, instruction, options_, &state_);
}

}  // namespace clasp::perception
