#pragma once
// The perception entry point: RGB (+ optional depth) of a calibrated camera, and optionally an
// instruction, to a Scene (objects with geometric descriptors and class scores, zones, global
// descriptor and summary) plus the grounded target candidates.
//
// Backends: kGeometric (default; sees only RGB, depth and camera info) and kOracle (explicitly
// chosen, for ablations: instance masks and classes from the simulator's ground truth, same
// descriptors). The oracle is never used unless options.backend says so.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/scene.h"
#include "services/perception/geometric_pathway.h"
#include "services/perception/object_classifier.h"
#include "services/perception/target_resolver.h"

namespace clasp::perception {

enum class PerceptionBackend { kGeometric = 0, kOracle = 1 };

// Simulator ground truth for the oracle backend.
struct OracleInput {
  cv::Mat instance_ids;              // CV_32SC1, image size; object k has id k + 1 (1..99),
                                     // other ids (table, zones, arm) are ignored
  std::vector<ObjectClass> classes;  // classes[k]: class of object k
};

struct PerceiveOptions {
  PerceptionBackend backend = PerceptionBackend::kGeometric;
  // false: the camera's X_BC is not trusted; the table plane is fitted to the depth with
  // RANSAC (needs depth) and the base frame is the one BaseFrameFromPlane builds.
  bool extrinsics_known = true;
  int max_image_side_px = 2048;  // larger images are rejected (INVALID_ARGUMENT)
  SegmentationOptions segmentation;
  RansacOptions ransac;
  cv::Mat exclusion_mask;   // optional CV_8UC1 of the image size: non-zero pixels are ignored
  std::vector<Zone> zones;  // the category zones (known from the setup), copied to the scene
  const OracleInput* oracle = nullptr;  // required iff backend == kOracle; not owned
  double min_class_score = 0.2;         // below: best_class is kUnknown
  bool semantic = true;                 // compute the global descriptor and summary
  ResolverOptions resolver;
};

struct PerceptionResult {
  Scene scene;
  // The parsed instruction (nullopt when no instruction was given or it did not parse).
  std::optional<ParsedInstruction> instruction;
  // OK with candidates; NOT_FOUND for an unknown object word or nothing matching (the
  // message lists what was seen); INVALID_ARGUMENT for an unparsable instruction;
  // FAILED_PRECONDITION when no instruction was given.
  absl::Status target_status = absl::FailedPreconditionError("no instruction given");
  std::vector<TargetCandidate> candidates;  // ranked, best first
  std::optional<Zone> destination;          // the zone for the best candidate, if resolvable
  absl::Status destination_status = absl::FailedPreconditionError("no target");
};

// Per-stream state kept across frames (see PerceptionStream).
struct StreamState {
  std::optional<TablePlane> fitted_plane;  // RANSAC plane (extrinsics_known == false)
  TableColourModel colour_model;           // RGB-only table appearance
  int frames = 0;
};

class Perceiver {
 public:
  // A perceiver with the given classifier; an untrained one leaves every class unknown.
  explicit Perceiver(ObjectClassifier classifier = {}) : classifier_(std::move(classifier)) {}

  // Loads the classifier model (see ObjectClassifier::Load for the errors).
  static absl::StatusOr<Perceiver> FromModelFile(const std::string& model_path);

  // One frame. `rgb` CV_8UC3 (RGB order); `depth` empty (RGB only), CV_32FC1 metres along
  // the optical axis (NaN/<= 0 invalid) or CV_16UC1 millimetres (0 invalid); `camera` the
  // intrinsics (of the image size) and X_BC; `instruction` may be empty.
  // Errors (INVALID_ARGUMENT naming the field): empty or non-CV_8UC3 rgb, an image side over
  // max_image_side_px, bad intrinsics (ValidateIntrinsics) or intrinsics of another size,
  // non-finite X_BC, depth of another type or size, depth with no valid pixel, a bad
  // exclusion_mask, a missing/bad oracle input for kOracle, RGB only without extrinsics.
  // NOT_FOUND when the RANSAC plane fit finds no table. An unresolvable instruction is not
  // an error of Perceive: see PerceptionResult::target_status.
  absl::StatusOr<PerceptionResult> Perceive(const cv::Mat& rgb, const cv::Mat& depth,
                                            const CameraModel& camera, std::string_view instruction,
                                            const PerceiveOptions& options = {}) const;

  // As Perceive, reusing and updating per-stream state.
  absl::StatusOr<PerceptionResult> PerceiveWithState(const cv::Mat& rgb, const cv::Mat& depth,
                                                     const CameraModel& camera,
                                                     std::string_view instruction,
                                                     const PerceiveOptions& options,
                                                     StreamState* state) const;

  const ObjectClassifier& classifier() const { return classifier_; }

 private:
  ObjectClassifier classifier_;
};

// A stream of frames from one camera: the fitted table plane and the table colour model are
// learnt on the first frame that needs them and reused afterwards. Not thread-safe; the
// perceiver must outlive the stream.
class PerceptionStream {
 public:
  PerceptionStream(const Perceiver* perceiver, PerceiveOptions options)
      : perceiver_(perceiver), options_(std::move(options)) {}

  // Same contract as Perceiver::Perceive.
  absl::StatusOr<PerceptionResult> Next(const cv::Mat& rgb, const cv::Mat& depth,
                                        const CameraModel& camera, std::string_view instruction);
  const StreamState& state() const { return state_; }
  void Reset() { state_ = StreamState{}; }

 private:
  const Perceiver* perceiver_;
  PerceiveOptions options_;
  StreamState state_;
};

// Validates and converts a depth image to CV_32FC1 metres (NaN invalid). Errors as in
// Perceive for the depth field.
absl::StatusOr<cv::Mat> DepthToMetres(const cv::Mat& depth, const cv::Size& rgb_size);

}  // namespace clasp::perception
