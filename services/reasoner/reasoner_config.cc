#include "services/reasoner/reasoner_config.h"

#include "absl/strings/str_cat.h"

namespace clasp::reasoner {
namespace {

absl::Status Positive(double x, const char* field) {
  if (!std::isfinite(x) || x <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be positive and finite, got ", x));
  }
  return absl::OkStatus();
}

absl::Status NonNegative(double x, const char* field) {
  if (!std::isfinite(x) || x < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be >= 0 and finite, got ", x));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateConfig(const ReasonerConfig& c) {
  const GripperConfig& g = c.gripper;
  for (const auto& [x, f] : {std::pair{g.min_object_width_m, "gripper.min_object_width_m"},
                             {g.max_object_width_m, "gripper.max_object_width_m"},
                             {g.finger_thickness_m, "gripper.finger_thickness_m"},
                             {g.finger_width_m, "gripper.finger_width_m"},
                             {g.friction_coefficient, "gripper.friction_coefficient"}}) {
    if (auto s = Positive(x, f); !s.ok()) return s;
  }
  if (g.min_object_width_m >= g.max_object_width_m) {
    return absl::InvalidArgumentError(absl::StrCat("gripper.min_object_width_m ",
                                                   g.min_object_width_m, " must be below max ",
                                                   g.max_object_width_m));
  }
  const EnergyWeights& w = c.weights;
  for (const auto& [x, f] :
       {std::pair{w.lambda_geo, "weights.lambda_geo"},
        {w.lambda_sem, "weights.lambda_sem"},
        {w.antipodal, "weights.antipodal"},
        {w.contact, "weights.contact"},
        {w.clearance, "weights.clearance"},
        {w.com, "weights.com"},
        {w.torque, "weights.torque"},
        {w.width, "weights.width"},
        {g.max_opening_m, "gripper.max_opening_m"},
        {g.finger_insert_depth_m, "gripper.finger_insert_depth_m"},
        {g.min_fingertip_height_m, "gripper.min_fingertip_height_m"},
        {c.heuristic.bias_weight, "heuristic.bias_weight"},
        {c.heuristic.max_shift_m, "heuristic.max_shift_m"},
        {c.heuristic.memory_radius_m, "heuristic.memory_radius_m"},
        {c.predicates.max_blocked_fraction, "predicates.max_blocked_fraction"}}) {
    if (auto s = NonNegative(x, f); !s.ok()) return s;
  }
  if (w.lambda_geo + w.lambda_sem <= 0.0) {
    return absl::InvalidArgumentError("weights.lambda_geo + weights.lambda_sem must be positive");
  }
  if (c.workspace.min_radius_m >= c.workspace.max_radius_m) {
    return absl::InvalidArgumentError(
        "workspace.min_radius_m must be below workspace.max_radius_m");
  }
  if (c.sampler.contour_step_px <= 0.0 || c.sampler.directions_per_contact < 1 ||
      c.sampler.max_candidates < 1 || c.sampler.top_k < 0) {
    return absl::InvalidArgumentError(
        "sampler: contour_step_px > 0, directions_per_contact >= 1, max_candidates >= 1, top_k >= "
        "0");
  }
  if (c.backend == Backend::kVlm) {
    if (c.vlm.base_url.empty()) return absl::InvalidArgumentError("vlm.base_url is empty");
    if (c.vlm.model.empty()) return absl::InvalidArgumentError("vlm.model is empty");
    if (c.vlm.max_retries < 0 || c.vlm.max_reasks < 0) {
      return absl::InvalidArgumentError("vlm.max_retries and vlm.max_reasks must be >= 0");
    }
  }
  return absl::OkStatus();
}

}  // namespace clasp::reasoner
