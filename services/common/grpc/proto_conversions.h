#pragma once
// Translations between the pure domain types (Eigen, OpenCV, services/common/*.h) and the
// clasp.v1 protos. Every From* validates what it reads and returns INVALID_ARGUMENT naming
// the field (`field` is the path used in the message, e.g. "frame.depth").

#include <string>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "clasp/v1/common.pb.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/grasp.h"
#include "services/common/robot/wx250s.h"
#include "services/common/scene.h"

namespace clasp {

// Largest image side accepted anywhere.
inline constexpr int kMaxImageSidePx = 4096;

// --- Images ---------------------------------------------------------------------------
// Colour: CV_8UC3 in RGB order. Grey: CV_8UC1. Depth: CV_32FC1 metres (NaN invalid).
// Instance ids: CV_32SC1.

// Encodes a CV_8UC3 (RGB) or CV_8UC1 image as PNG (or raw when `raw` is true).
absl::StatusOr<v1::Image> ToProtoImage(const cv::Mat& image, bool raw = false);

// How a frame's images travel. The defaults are raw (no codec work, lossless), the cheapest
// between local services; PNG/JPEG are for links where bytes cost more than CPU (remote
// clients, artifacts).
struct FrameEncoding {
  v1::ImageEncoding rgb = v1::IMAGE_ENCODING_RGB8;       // RGB8, PNG or JPEG
  v1::ImageEncoding depth = v1::IMAGE_ENCODING_FLOAT32;  // FLOAT32, UINT16 (mm) or PNG (mm)
};

// The encoding a request asks for: UNSPECIFIED = raw (RGB8, FLOAT32). INVALID_ARGUMENT naming
// `rgb_field` / `depth_field` for an encoding that image kind cannot use (e.g. JPEG depth) or
// an unknown value.
absl::StatusOr<FrameEncoding> FrameEncodingFrom(v1::ImageEncoding rgb, v1::ImageEncoding depth,
                                                const std::string& rgb_field,
                                                const std::string& depth_field);

// Writes a CV_8UC3 RGB image into `out` as RGB8, PNG or JPEG, reusing `out`'s buffer
// (a message kept across frames allocates nothing). INVALID_ARGUMENT for another encoding
// or image type; INTERNAL if the codec fails.
absl::Status SetProtoColorImage(const cv::Mat& rgb, v1::ImageEncoding encoding, v1::Image* out);
// Writes CV_32FC1 depth in metres into `out` as FLOAT32 metres, or UINT16 / 16-bit PNG
// millimetres (NaN, <= 0 -> 0 = invalid; beyond 65.535 m saturates), reusing its buffer.
absl::Status SetProtoDepth(const cv::Mat& depth_m, v1::ImageEncoding encoding, v1::Image* out);
// Decodes PNG, JPEG, RGB8 or MONO8 into CV_8UC3 RGB (grey is expanded to three channels).
absl::StatusOr<cv::Mat> FromProtoColorImage(const v1::Image& image, const std::string& field);

// Depth in metres as FLOAT32 raw bytes (lossless; NaN kept).
v1::Image ToProtoDepth(const cv::Mat& depth_m);
// Accepts FLOAT32 metres, UINT16 millimetres, or 16-bit PNG millimetres (0 -> NaN).
absl::StatusOr<cv::Mat> FromProtoDepth(const v1::Image& image, const std::string& field);

v1::Image ToProtoInstanceIds(const cv::Mat& ids);
absl::StatusOr<cv::Mat> FromProtoInstanceIds(const v1::Image& image, const std::string& field);

// --- Geometry -------------------------------------------------------------------------
v1::Pose ToProtoPose(const Eigen::Isometry3d& X);
absl::StatusOr<Eigen::Isometry3d> FromProtoPose(const v1::Pose& pose, const std::string& field);

v1::CameraInfo ToProtoCamera(const CameraModel& camera);
absl::StatusOr<CameraModel> FromProtoCamera(const v1::CameraInfo& camera, const std::string& field);

// --- Masks: COCO RLE (column-major, size = [h, w], counts start with zeros) ------------
v1::RleMask ToProtoRle(const cv::Mat& mask);
absl::StatusOr<cv::Mat> FromProtoRle(const v1::RleMask& rle, const std::string& field);

// --- Scene, decisions, verdicts -------------------------------------------------------
v1::Zone ToProtoZone(const Zone& zone);
absl::StatusOr<Zone> FromProtoZone(const v1::Zone& zone, const std::string& field);

v1::Category ToProtoCategory(Category c);
Category FromProtoCategory(v1::Category c);

absl::StatusOr<v1::ObjectDescriptor> ToProtoObject(const ObjectInstance& object);
absl::StatusOr<ObjectInstance> FromProtoObject(const v1::ObjectDescriptor& object, int width_px,
                                               int height_px, const std::string& field);

// A scene with its frame (rgb and depth as `encoding` says; with include_frame false, no
// frame: the objects, zones and descriptors only) and objects.
absl::StatusOr<v1::Scene> ToProtoScene(const Scene& scene, const FrameEncoding& encoding = {},
                                       bool include_frame = true);
// borrow_raw: as for FromProtoFrame (the Mats may point into `scene`'s bytes).
absl::StatusOr<Scene> FromProtoScene(const v1::Scene& scene, const std::string& field,
                                     bool borrow_raw = false);

// The frame part alone (rgb, optional depth, camera); the rgb is required. With borrow_raw,
// RGB8 and FLOAT32 images are not copied: the Mats point into `frame`'s bytes, which must
// outlive them unchanged (a handler perceiving its own request); other encodings decode.
absl::StatusOr<Scene> FromProtoFrame(const v1::Frame& frame, const std::string& field,
                                     bool borrow_raw = false);
absl::StatusOr<v1::Frame> ToProtoFrame(const cv::Mat& rgb, const cv::Mat& depth_m,
                                       const CameraModel& camera,
                                       const FrameEncoding& encoding = {});
// As ToProtoFrame, into `out` (its image buffers are reused; its other fields are left).
absl::Status SetProtoFrame(const cv::Mat& rgb, const cv::Mat& depth_m, const CameraModel& camera,
                           const FrameEncoding& encoding, v1::Frame* out);

v1::GraspDecision ToProtoDecision(const GraspDecision& decision);
absl::StatusOr<GraspDecision> FromProtoDecision(const v1::GraspDecision& decision,
                                                const std::string& field);

v1::Judgement ToProtoJudgement(const Judgement& judgement);
// INVALID_ARGUMENT naming `field` for an unknown verdict, a non-finite correction or an IoU
// outside [0, 1].
absl::StatusOr<Judgement> FromProtoJudgement(const v1::Judgement& judgement,
                                             const std::string& field);

// Joint vectors: exactly six finite values, else INVALID_ARGUMENT.
absl::StatusOr<robot::JointVector> FromProtoJoints(const google::protobuf::RepeatedField<double>& q,
                                                   const std::string& field);
void ToProtoJoints(const robot::JointVector& q, google::protobuf::RepeatedField<double>* out);

}  // namespace clasp
