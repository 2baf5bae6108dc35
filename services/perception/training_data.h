#pragma once
// Labelled frames for training the object classifier: harvesting (segment a frame with the
// default geometric pathway, label each segment by its best-overlapping ground-truth
// instance), a small on-disk dataset format the simulator can write, and frame sources
// (directory, synthetic scenes, or any callback).
//
// Dataset directory: for each sample <name>,
//   <name>.json       {"camera": {"width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px",
//                      "X_BC": [16 numbers, row-major 4x4]}, "classes": ["banana", ...],
//                      "depth_scale_m": 0.0001}
//   <name>.rgb.png    8-bit colour (PNG stores BGR; loaded as RGB)
//   <name>.depth.png  16-bit, depth along the optical axis in units of depth_scale_m, 0 invalid
//                     (optional: RGB-only samples)
//   <name>.ids.png    16-bit instance ids: object k → k + 1 (1..99), others ignored
// classes[k] is the class name (ObjectClassName) of object k.

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/perception/geometric_pathway.h"
#include "services/perception/object_classifier.h"

namespace clasp::perception {

struct LabelledFrame {
  cv::Mat rgb;    // CV_8UC3 RGB
  cv::Mat depth;  // CV_32FC1 metres, or empty
  CameraModel camera;
  cv::Mat instance_ids;              // CV_32SC1
  std::vector<ObjectClass> classes;  // classes[k] for id k + 1
};

struct HarvestOptions {
  SegmentationOptions segmentation;
  bool rgb_only_variant = true;  // also harvest the frame without depth
  double min_iou = 0.5;          // a segment is labelled only if it matches an object this well
};

// Training samples from one frame (segments that match no object well enough are skipped).
// Errors: INVALID_ARGUMENT for inconsistent inputs (as Perceiver::Perceive), instance ids of
// another type or size.
absl::StatusOr<std::vector<TrainingSample>> SamplesFromFrame(const LabelledFrame& frame,
                                                             const HarvestOptions& options);

// Returns the next frame, nullopt at the end, or an error.
using FrameSource = std::function<absl::StatusOr<std::optional<LabelledFrame>>()>;

// Pulls up to max_frames frames (< 0: all) from `source` and harvests them.
absl::StatusOr<std::vector<TrainingSample>> CollectSamples(const FrameSource& source,
                                                           const HarvestOptions& options,
                                                           int max_frames = -1);

// `num_frames` random synthetic scenes (synthetic_scene.h) of 3..10 objects, cycling through
// the image sizes in `sizes_px`, seeded.
FrameSource SyntheticFrameSource(int num_frames, std::uint64_t seed, std::vector<int> sizes_px);

// Every sample of a dataset directory, in name order. Errors on the first bad sample.
FrameSource DirectoryFrameSource(const std::string& dir);

// Writes / reads one sample in the dataset format. Errors: INTERNAL when a file cannot be
// written; NOT_FOUND for a missing file; INVALID_ARGUMENT for malformed content.
absl::Status WriteLabelledFrame(const LabelledFrame& frame, const std::string& dir,
                                const std::string& name);
absl::StatusOr<LabelledFrame> ReadLabelledFrame(const std::string& dir, const std::string& name);

}  // namespace clasp::perception
