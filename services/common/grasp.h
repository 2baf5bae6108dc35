#pragma once
// Grasp decisions (reasoner output) and verdicts (judger output): pure domain types shared by
// the reasoner, judger, controller and coordinator.

#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "opencv2/core/mat.hpp"
#include "services/common/camera.h"
#include "services/common/execution_outcome.h"
#include "services/common/scene.h"

namespace clasp {

// A planar parallel-jaw grasp in the image (paper, Definition 2): two contact points.
// centre = midpoint, angle = direction p1 -> p2 from +u toward +v in (-pi/2, pi/2].
struct ImageGrasp {
  Eigen::Vector2d p1_px = Eigen::Vector2d::Zero();
  Eigen::Vector2d p2_px = Eigen::Vector2d::Zero();
  Eigen::Vector2d center_px() const { return 0.5 * (p1_px + p2_px); }
  double width_px() const { return (p2_px - p1_px).norm(); }
  // Jaw-closing direction folded into (-pi/2, pi/2].
  double angle_rad() const;
};

// How the top surface under a grasp is read from depth. The controller sends the fingertips
// to that top minus the cell's finger insertion (Pix2Base), and the reasoner predicts where
// the pads will close from the same estimate, so that what it checks is what runs.
struct TopSurfaceSampling {
  // Half-size of the square window around the grasp centre (px), in [0, 64].
  int window_radius_px = 2;
  // Fraction of the jaw line p1 -> p2 (centred) also sampled, in [0, 1].
  double jaw_line_fraction = 0.8;
  // Percentile of the sampled heights taken as the top surface, in [0, 1].
  double height_percentile = 0.9;
};

struct TopSurfaceEstimate {
  double height_m = 0.0;  // above the table plane, >= 0
  int samples = 0;        // valid depth pixels it came from
};

// The top surface under a grasp: the sampling's percentile of the heights above the plane
// z = table_z_m (B) of the valid depth pixels (CV_32FC1 metres along the optical axis, NaN
// or <= 0 invalid) in the window around the grasp centre and along the central
// jaw_line_fraction of p1 -> p2 (pixels outside the image skipped). nullopt when no pixel is
// valid or the depth is empty.
std::optional<TopSurfaceEstimate> EstimateTopSurface(const CameraModel& camera,
                                                     const cv::Mat& depth_m,
                                                     const ImageGrasp& grasp,
                                                     const TopSurfaceSampling& sampling,
                                                     double table_z_m);

// Which backend produced a decision, and whether a fallback replaced it.
enum class DecisionSource { kUnspecified = 0, kAnalytic = 1, kVlm = 2, kVlmFallbackAnalytic = 3 };

// The reasoner's structured decision A = (u, v, theta, width, category, zone) plus evidence.
struct GraspDecision {
  int target_id = 0;  // ObjectInstance::id in the scene it was reasoned on
  ObjectClass target_class = ObjectClass::kUnknown;
  ImageGrasp grasp;
  double width_m = 0.0;  // jaw opening needed at the contacts, metres
  Category category = Category::kUnknown;
  std::string zone;      // destination zone name, e.g. "tools"
  double energy = 0.0;   // E(g) = lambda_g E_geo + lambda_s E_sem (lower is better)
  double score = 0.0;    // in [0, 1], higher is better
  std::string rationale;
  DecisionSource source = DecisionSource::kUnspecified;
  std::vector<ImageGrasp> alternatives;  // next best, best first
  // Seconds a remote reasoner reported computing this decision (0 = not reported / local).
  double server_compute_s = 0.0;
};

// The judger's discrete state S (paper, Eq. for the evaluator).
enum class Verdict { kUnspecified = 0, kSuccess = 1, kAdjustmentNeeded = 2, kObjectRemoved = 3 };

// "SUCCESS", "ADJUSTMENT_NEEDED", "OBJECT_REMOVED"; "UNSPECIFIED".
const char* VerdictName(Verdict v);

// A bounded correction for the next grasp, in the image of the "before" scene and in metres.
struct GraspCorrection {
  Eigen::Vector2d shift_px = Eigen::Vector2d::Zero();
  Eigen::Vector2d shift_m = Eigen::Vector2d::Zero();  // base-frame x, y
  double rotate_rad = 0.0;
  double width_change_m = 0.0;
};

struct Judgement {
  Verdict verdict = Verdict::kUnspecified;
  std::string rationale;
  GraspCorrection correction;
  bool placed_in_correct_zone = false;
  double placement_iou = 0.0;
  // Seconds a remote judger reported computing this judgement (0 = not reported / local).
  double server_compute_s = 0.0;
  // What the judged motion came to by the arm's own signals (the judge's input, kept with
  // the verdict so that the reasoner's feedback memory can react to it).
  ExecutionOutcome execution_outcome = ExecutionOutcome::kUnspecified;
};

}  // namespace clasp
