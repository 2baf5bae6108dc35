#pragma once
// Geometric pathway: table removal, instance segmentation and per-instance geometric
// descriptors from RGB-D (or RGB only) of a calibrated top-down camera over a table whose
// surface is the plane z = 0 of the base frame B.
//
//   depth ──► height above the table (plane from X_BC, or RANSAC-fitted) ──┐
//   rgb ────► table colour model (RGB-only: learnt from the border) ───────┴► foreground
//   foreground ─► cut at depth steps and colour (chromaticity) edges ─► components
//              ─► cut pixels reassigned to the nearest component ─► instances
//   instance ─► box, mask, area, centroids (pixel and B), principal axis, metric length,
//               width, height, min-area rect, hull, width profile, dominant colours
//
// Zone markings (flat, < min_object_height_m) and the arm (taller than
// max_object_height_m, and everything connected to it, or an exclusion mask) are ignored.
//
// One stage a file: table_plane.cc, foreground.cc, instance_segmentation.cc,
// instance_description.cc.

#include <cstdint>
#include <optional>
#include <vector>

#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/camera.h"
#include "services/common/scene.h"

namespace clasp::perception {

// The table plane in the camera frame C: height of a point above the table is
// h(p_C) = normal_C · p_C + offset_m, with normal_C a unit vector pointing up (toward the
// camera side), so offset_m is the camera's height above the table.
struct TablePlane {
  Eigen::Vector3d normal_C = Eigen::Vector3d(0, 0, -1);
  double offset_m = 0.0;
};

// The plane z = 0 of B seen from a camera at X_BC.
TablePlane TablePlaneFromExtrinsics(const Eigen::Isometry3d& X_BC);

// A base frame for a camera without extrinsics: z along the plane's normal, origin at the
// foot of the optical centre on the plane, x along the image's "up" (-y_C) projected onto
// the plane. Used so that metric outputs remain meaningful.
Eigen::Isometry3d BaseFrameFromPlane(const TablePlane& plane);

struct RansacOptions {
  int iterations = 200;
  double inlier_threshold_m = 0.004;
  int max_samples = 4000;  // valid depth pixels sampled (evenly strided) for the fit
  std::uint64_t seed = 1;
  double max_tilt_rad = 0.35;  // reject planes tilted further than this from the optical axis
};

// Fits the table plane to the depth image (CV_32FC1 metres) by RANSAC on a strided sample,
// refined by least squares on the inliers. The table must be the dominant plane.
// Errors: INVALID_ARGUMENT for a wrong type or too few (< 50) valid pixels; NOT_FOUND when no
// plane within max_tilt_rad of facing the camera gathers 30% of the samples.
absl::StatusOr<TablePlane> FitTablePlaneRansac(const cv::Mat& depth_m,
                                               const PinholeIntrinsics& intrinsics,
                                               const RansacOptions& options = {});

// Height above the table per pixel (CV_32FC1, metres; NaN where depth is invalid), for a
// CV_32FC1 depth image in metres along the optical axis (NaN, <= 0 or inf: invalid).
cv::Mat HeightAboveTable(const cv::Mat& depth_m, const PinholeIntrinsics& intrinsics,
                         const TablePlane& plane);
// As HeightAboveTable, into *height (reallocated only when its size or type differs).
void HeightAboveTableInto(const cv::Mat& depth_m, const PinholeIntrinsics& intrinsics,
                          const TablePlane& plane, cv::Mat* height);

// Frame-sized buffers reused from one frame to the next: allocating ~10 MB of intermediates
// afresh every 512x512 frame cost more (page faults) than the segmentation itself. Results
// written into a workspace (the Mats ForegroundMask and LabelInstances return when given one)
// stay valid until the next call with the same workspace. One workspace per thread.
struct SegmentationWorkspace {
  cv::Mat height_m, foreground, labels;        // outputs
  cv::Mat chroma, cut, component_labels, arm;  // intermediates
  cv::Mat crop_foreground, crop_rgb, crop_height, crop_labels;
  std::vector<int> queue;
  // Denoised height for the foreground's thresholds (SegmentationOptions denoise_height).
  cv::Mat height_filtered, height_scratch;
  std::vector<float> height_samples;
};

// Appearance model of the table (and flat zone markings) for RGB-only segmentation: a set of
// quantised RGB bins (16 levels a channel) that count as background.
struct TableColourModel {
  std::vector<std::uint8_t> background_bin;  // 4096 flags; empty = not learnt
  bool learnt() const { return !background_bin.empty(); }
};

struct SegmentationOptions {
  double min_object_height_m = 0.004;  // lower: table or zone marking (flat, 1-3 mm)
  // Pixels between this and min_object_height_m are foreground only when connected to a
  // taller part: thin parts of an object (a spatula's 3 mm blade, the low edges of a prism)
  // join it, while a free-standing zone marking (1 mm) does not.
  double min_attached_height_m = 0.002;
  double max_object_height_m = 0.30;  // higher: the arm; components touching it are dropped
  // Neighbour height step that separates two instances. Differently coloured segments that
  // meet without such a step along most of their boundary are merged (one multi-coloured
  // object), so touching objects need a step of at least this to stay apart.
  double depth_jump_m = 0.012;
  bool split_by_colour = true;          // also cut at chromaticity edges
  double colour_edge_threshold = 0.10;  // chromaticity (r, g of r+g+b) difference for a cut
  // Touching objects that neither colour nor depth separates (two same-coloured balls): an
  // instance whose distance transform has two or more cores (distance to the outline
  // >= split_neck_radius_m) that each reach split_core_radius_m is split between them, every
  // pixel going to the nearest core. The cores must be wider than any tool's part (hammer
  // head 13 mm, screwdriver handle 13 mm), so tools never split. 0 disables.
  double split_core_radius_m = 0.018;
  double split_neck_radius_m = 0.010;
  double min_area_m2 = 3.0e-4;  // smaller components are noise (absorbed or dropped)
  int min_area_px = 8;
  // RGB-only: components larger than this are the table or zone markings (also those above
  // min_zone_area_m2 that fill their min-area rectangle); their dominant colour is learnt as
  // background and the foreground recomputed.
  double max_object_area_m2 = 0.05;
  double min_zone_area_m2 = 0.012;
  int profile_stations = 16;
  int max_dominant_colours = 3;
  // Height assumed for RGB-only projection onto the table (metres above z = 0).
  double rgb_only_projection_height_m = 0.0;
  // The arm's base column, centred on the origin of B (the robot's base frame): instances
  // that reach into its image region are the arm (a folded arm stays below
  // max_object_height_m), with or without depth. Half-width 0 disables the rule.
  double arm_base_half_width_m = 0.06;
  double arm_base_height_m = 0.072;
  // Depth noise (a real sensor, or the simulator's `realistic` profile, docs/SENSING.md: sigma
  // about 1.5 mm at 0.9 m, 1 mm quantisation, holes at edges, dark and steep surfaces) lifts
  // table pixels over the thresholds above and cuts masks at holes; a calibration error of a
  // few mm and a fraction of a degree leaves a residual tilt and offset on the plane from
  // X_BC (2-4 mm at the image corners under `realistic`). The foreground therefore measures,
  // per frame on a 64 x 64 sample of the pixels below min_object_height_m, the residual plane
  // (an affine fit, iterated on inliers) and the table's noise sigma (1.4826 x the median
  // absolute residual). When the residual plane exceeds plane_correction_trigger_m anywhere,
  // or the noise calls for the median (sigma > noise_trigger_m and attached_noise_sigmas *
  // sigma > min_attached_height_m, on pixels no coarser than max_median_pixel_m), it
  // thresholds a filtered copy of the height: the residual plane removed; holes with at least
  // hole_fill_min_valid valid 8-neighbours that agree within depth_jump_m filled with their
  // median (a dark handle, a ball's steep side); the rest (the hole band along a depth step)
  // left unknown, neither table nor object, and joined to an adjacent object when their colour
  // is closer to its pixels' than to the table's; then the height_median_px median when
  // called for. The thresholds become max(fixed, k * the filtered noise). Only the
  // foreground sees the filtered map (instance cuts, descriptions and the classifier keep the
  // raw height). Exact depth (the `ideal` profile) has neither noise nor residual plane:
  // nothing is filtered and the result is unchanged.
  bool denoise_height = true;
  double noise_trigger_m = 0.0003;
  double plane_correction_trigger_m = 0.0005;
  int hole_fill_min_valid = 3;
  int height_median_px = 3;  // 3 or 5 (cv::medianBlur on float)
  // No median on pixels coarser than this at the table (it removes parts narrower than two
  // pixels; 1.7 mm at 512 x 512, 6.7 mm at 128 x 128 from 0.9 m).
  double max_median_pixel_m = 0.0035;
  double object_noise_sigmas = 5.0;    // min_object_height_m >= this * filtered spread
  double attached_noise_sigmas = 3.0;  // min_attached_height_m >= this * filtered spread
  // Touching objects (issue 11): segments that differ in colour but meet without a depth
  // step or along a short boundary (a hammer's head on its handle, but also a lego brick
  // against a banana), or share a colour across a depth step, are joined only when the
  // classifier recognises the union at least as well as the weaker side
  // (JoinPartsByClassifier, part_joining.h; with a trained classifier in Perceiver). Off, or
  // without a classifier: LabelInstances joins them all, as before.
  bool verify_weak_joins = true;
  // Sides smaller than this (visible area) are fragments (a banana's tip, a screwdriver's
  // shaft) and always join their best-recognised neighbour.
  double min_part_area_m2 = 4.0e-4;
  // A weak join across a depth step over soft_depth_step_m along most of the boundary
  // (WeakJoin::stepped: one object lying on another) needs the union to score at least the
  // better side's score minus stepped_join_score_drop.
  double soft_depth_step_m = 0.005;
  double stepped_join_score_drop = 0.1;
  // Two same-coloured instances that both meet a third one with a step up of more than this
  // along most of their boundary with it may be one object that the third lies across (a
  // hammer's handle under a scissors' 3 mm blade): they are weakly linked, as stepped.
  double occluder_step_m = 0.002;
  // With verify_weak_joins, depth and pixels no coarser than max_median_pixel_m: unsaturated
  // neighbours (max - min channel <= 40) whose grey levels (channel mean, 0..255) differ by
  // more than this are also cut (a black handle and a steel blade share a chromaticity).
  // 0 disables.
  int grey_edge_threshold = 50;
};

// Two segments that LabelInstances would join on weak evidence (different colours meeting
// without a depth step or along a short boundary, or one colour across a depth step): one
// pixel of each (row-major image indices), next to each other on their shared boundary.
struct WeakJoin {
  int pixel_a = 0;
  int pixel_b = 0;
  // A depth step over soft_depth_step_m along at least half of the shared boundary: one
  // object lying on another (pliers on a spatula's blade) more likely than parts of one.
  bool stepped = false;
};

// Per-pixel inputs shared by segmentation and description.
struct FrameGeometry {
  CameraModel camera;  // X_BC: camera in the base frame (given, or from BaseFrameFromPlane)
  TablePlane plane;    // the table in C
  cv::Mat height_m;    // CV_32FC1 height above the table, NaN invalid; empty: RGB only
  cv::Mat depth_m;     // CV_32FC1 metres; empty: RGB only
};

// Learns the table colour model from the image border (outer 5%) and the dominant colours
// (bins holding more than 12% of the image). `rgb` is CV_8UC3.
TableColourModel LearnTableColourModel(const cv::Mat& rgb);

// Foreground mask (CV_8UC1, 255 = object) from height (objects between the two height
// limits, minus components touching the arm) or, when height is empty, from the colour
// model (updating it with zone-marking colours, see max_object_area_m2). Pixels where
// `exclusion_mask` (optional CV_8UC1) is non-zero are never foreground.
// In RGB-only mode the dominant colour inside each known zone rectangle (`zones`, in B) and
// of large rectangular components (zone markings not given) joins the background.
// With `workspace`, the returned mask is workspace->foreground.
cv::Mat ForegroundMask(const cv::Mat& rgb, const FrameGeometry& geometry,
                       const SegmentationOptions& options, const cv::Mat& exclusion_mask,
                       TableColourModel* colour_model, const std::vector<Zone>& zones = {},
                       SegmentationWorkspace* workspace = nullptr);

// Splits the foreground into instances: CV_32SC1 labels 0 (background) and 1..N. With
// `workspace`, the returned labels are workspace->labels (`foreground` must not be
// workspace->cut). With `weak_joins`, the weak joins (WeakJoin) are left unmade and listed
// there instead (for JoinPartsByClassifier, part_joining.h).
cv::Mat LabelInstances(const cv::Mat& rgb, const cv::Mat& foreground, const FrameGeometry& geometry,
                       const SegmentationOptions& options, int* num_labels,
                       SegmentationWorkspace* workspace = nullptr,
                       std::vector<WeakJoin>* weak_joins = nullptr);

// Fills every geometric field of an ObjectInstance (all but the class fields) for the
// instance `mask` (CV_8UC1, non-zero inside, image size). Metric quantities use the depth
// when present (3D points of the visible surface in B) and otherwise the ray through each
// pixel cut with the plane z = rgb_only_projection_height_m. `box_hint`, when given, must be
// the mask's exact bounding box (saves a scan). Errors: INVALID_ARGUMENT for an empty mask.
absl::StatusOr<ObjectInstance> DescribeInstance(const cv::Mat& mask, const cv::Mat& rgb,
                                                const FrameGeometry& geometry,
                                                const SegmentationOptions& options, int id,
                                                const cv::Rect& box_hint = cv::Rect());

// The image region (CV_8UC1, 255 inside) of the arm's base column (SegmentationOptions
// arm_base_*) as seen by `camera`: the convex hull of the projected corners of its box, one
// pixel wider. All zeros when the rule is disabled or the base is behind the camera.
cv::Mat ArmBaseRegion(const CameraModel& camera, const SegmentationOptions& options);

// Sets to 0 every label 1..num_labels of `labels` (CV_32SC1) that has a pixel inside
// `region` (CV_8UC1) and renumbers the rest consecutively; updates *num_labels.
void DropLabelsInRegion(const cv::Mat& region, cv::Mat* labels, int* num_labels);

// The metric size of one pixel (metres) at the table's distance along the optical axis.
double PixelSizeAtTable(const FrameGeometry& geometry);

}  // namespace clasp::perception
