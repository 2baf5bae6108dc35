#pragma once
// TargetView: the geometry of one target instance in a scene, computed once and shared by the
// constraint predicates, the analytic sampler, the energy and the heuristic correction: the mask
// and its contour with outward normals, distance maps, the neighbours' occupancy, metres per pixel
// at the object's depth, the object's principal frame and its width profile.

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "services/common/scene.h"

namespace clasp::reasoner {

// The object's own image frame: origin at the mask centroid (the centre-of-mass estimate), +a
// along the principal axis (angle from +u toward +v in (-pi/2, pi/2]).
struct ObjectFrame {
  Eigen::Vector2d centroid_px = Eigen::Vector2d::Zero();
  double axis_rad = 0.0;
  double min_along_px = 0.0;  // extent of the mask along the axis, relative to the centroid
  double max_along_px = 0.0;
  double elongation = 1.0;       // sqrt of the eigenvalue ratio of the mask's second moments (>= 1)
  Eigen::Vector2d axis() const;  // unit vector along the principal axis
  Eigen::Vector2d normal() const;  // unit vector across it
  // Coordinates (along, across) of an image point in this frame, in pixels.
  Eigen::Vector2d ToFrame(const Eigen::Vector2d& p_px) const;
  Eigen::Vector2d FromFrame(const Eigen::Vector2d& q) const;
};

struct ContourPoint {
  Eigen::Vector2d p_px;    // boundary point (pixel centre of a boundary pixel)
  Eigen::Vector2d normal;  // outward unit normal, smoothed over a few pixels
};

struct TargetView {
  const Scene* scene = nullptr;
  const ObjectInstance* target = nullptr;
  int width_px = 0;
  int height_px = 0;
  cv::Mat mask;         // CV_8UC1 0/255, the target
  cv::Mat others;       // CV_8UC1 0/255, union of every other instance's mask
  cv::Mat dist_in;      // CV_32F, distance of a mask pixel to the nearest non-mask pixel
  cv::Mat dist_out;     // CV_32F, distance of a non-mask pixel to the nearest mask pixel
  cv::Mat dist_others;  // CV_32F, distance to the nearest pixel of another instance
  std::vector<ContourPoint> contour;
  ObjectFrame frame;
  double metres_per_px = 0.0;  // at the object's top surface
  double top_depth_m = 0.0;    // depth of the object's top along the optical axis
  double height_m = 0.0;       // top above the table
  // Width of the mask across the principal axis at 32 evenly spaced stations from
  // frame.min_along_px to frame.max_along_px, in pixels.
  std::vector<double> width_profile_px;

  // True iff pixel (u, v) (continuous coordinates, pixel centres at integers) lies in the image.
  bool InImage(const Eigen::Vector2d& p_px) const;
  // Mask lookup with the nearest pixel; false outside the image.
  bool InMask(const Eigen::Vector2d& p_px) const;
  // Distance of a point to the mask boundary in pixels (0 when unknown / off image).
  double BoundaryDistancePx(const Eigen::Vector2d& p_px) const;
  // Depth of the table plane z = 0 seen at pixel p (optical-axis depth), NaN if not visible.
  double TableDepthAt(const Eigen::Vector2d& p_px) const;
};

// Validates the scene (camera, mask sizes and types) and builds the view of instance
// `target_id`. INVALID_ARGUMENT naming the field when: the scene has no objects
// ("scene.objects"), the id is not in the scene ("target_id"), a mask is empty or not CV_8UC1 of
// the image size ("objects[i].mask"), the intrinsics are invalid, or the target mask is empty.
absl::StatusOr<TargetView> BuildTargetView(const Scene& scene, int target_id);

// Frame of an arbitrary mask (used by the judger too). Requires a non-empty CV_8UC1 mask.
ObjectFrame ComputeObjectFrame(const cv::Mat& mask);

// Metres per pixel at optical depth z_m for the scene's camera (mean of fx, fy).
double MetresPerPixel(const PinholeIntrinsics& intrinsics, double z_m);

// Folds an undirected angle into (-pi/2, pi/2].
double FoldAngle(double a);
// Difference of two undirected angles, in [0, pi/2].
double UndirectedAngleDiff(double a, double b);

}  // namespace clasp::reasoner
