#pragma once
// Typed configuration of the reasoner: gripper geometry, energy weights, constraint limits,
// heuristic-correction bounds and the VLM endpoint. Every number has a default that matches the
// WidowX 250S (see /work/shared/reference/widowx250s.md) and the paper's simulation.

#include <cmath>
#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "services/common/cell/cell.h"
#include "services/common/vlm/chat_client.h"

namespace clasp::reasoner {

// Parallel-jaw gripper limits, derived from the cell (services/common/cell/cell.h): the WidowX
// 250S fingers each travel 0.015-0.037 m from the centre and the pads stand 8 mm in from
// them, so the free gap is 14-58 mm; the controller's planner accepts up to 54 mm with its
// clearance.
struct GripperConfig {
  // Narrowest object the closed pads still squeeze, widest the open pads clear.
  double min_object_width_m = cell::MinGraspWidth_m(cell::DefaultCell());
  double max_object_width_m = cell::MaxGraspWidth_m(cell::DefaultCell());
  // Pad extent along the closing axis (outward from the object's side) and across it.
  double finger_thickness_m = cell::DefaultCell().gripper.pad.thickness_m;
  double finger_width_m = cell::DefaultCell().gripper.pad.width_m;
  // The palm above the pads, and how far its underside stands above the fingertips.
  double palm_span_m = cell::DefaultCell().gripper.palm.span_m;
  double palm_thickness_m = cell::DefaultCell().gripper.palm.thickness_m;
  double palm_above_fingertip_m =
      cell::DefaultCell().gripper.pad.length_m + cell::DefaultCell().gripper.palm.gap_above_pads_m;
  // The free gap between the pads when the gripper opens: the controller's OPEN drives the
  // fingers to their stop, so each pad comes down this far out and sweeps in to its contact.
  double max_opening_m = cell::MaxPadGap_m(cell::DefaultCell());
  // How far below the object's top the pads go, and the fingertip's floor above the table.
  double finger_insert_depth_m = cell::DefaultCell().gripper.finger_insertion_m;
  double min_fingertip_height_m = cell::DefaultCell().floors.min_fingertip_height_m;
  // mu; the friction cone half-angle is atan(mu).
  double friction_coefficient = cell::DefaultCell().contact.friction_coefficient;
};

// Weights of the grasp energy E = lambda_g E_geo + lambda_s E_sem (paper, Definition 1) and of
// the terms inside E_geo. All terms are normalised to [0, 1]; lower is better.
struct EnergyWeights {
  double lambda_geo = 0.6;
  double lambda_sem = 0.4;
  double antipodal = 1.0;  // angle between the closing line and the contact normals
  double contact = 0.6;    // how much of each pad touches a flat face
  double clearance = 0.8;  // distance of the finger footprints from neighbours
  double com = 0.6;        // grasp centre to the estimated centre of mass
  double torque = 0.8;     // gravity torque about the jaw axis (COM off the closing line)
  double width = 0.2;      // width close to the gripper limits
};

// Where the arm can reach, in the base frame B on the table plane z = 0.
struct WorkspaceConfig {
  double min_radius_m = 0.10;
  double max_radius_m = 0.55;
  double min_x_m = 0.05;
  double max_x_m = 0.60;
  double min_y_m = -0.45;
  double max_y_m = 0.45;
};

// Tolerances of the constraint predicates.
struct PredicateConfig {
  double contact_boundary_tol_px = 2.5;  // contacts within this of the mask boundary
  double max_blocked_fraction = 0.02;    // finger footprint pixels allowed to be occupied
  double width_consistency = 0.35;  // reported width_m may differ from the contacts by this ratio
  bool check_workspace = true;
};

// Candidate sampling of the analytic backend.
struct SamplerConfig {
  double contour_step_px = 1.5;    // spacing of the first contacts along the contour
  int directions_per_contact = 5;  // rays per contact spread over the friction cone
  int max_candidates = 4000;
  int top_k = 5;  // alternatives kept in the decision
};

// Bounds of the heuristic correction H and of the failed-grasp memory.
struct HeuristicConfig {
  double max_shift_m = 0.02;
  double max_rotate_rad = 0.5;
  double max_width_change_m = 0.01;
  double bias_weight = 2.0;        // pull of the corrected pose in the energy
  double memory_radius_m = 0.008;  // candidates this close to a failed grasp are rejected
  double memory_angle_rad = 0.26;  // ... and this close in angle
};

// The VLM backend: its OpenAI-compatible chat-completions endpoint (vlm::ChatConfig) and the
// reasoner's own re-ask and fallback policy.
struct VlmConfig : vlm::ChatConfig {
  int max_reasks = 2;  // re-asks after an invalid reply before the analytic fallback
  bool include_perception_prior = true;
  bool fallback_on_unavailable = true;  // analytic fallback when the endpoint stays down
};

enum class Backend { kAnalytic = 0, kVlm = 1 };

struct ReasonerConfig {
  Backend backend = Backend::kAnalytic;
  GripperConfig gripper;
  EnergyWeights weights;
  WorkspaceConfig workspace;
  PredicateConfig predicates;
  SamplerConfig sampler;
  HeuristicConfig heuristic;
  VlmConfig vlm;
};

// OK iff every limit is finite and ordered (min < max, weights >= 0, ...); otherwise
// INVALID_ARGUMENT naming the field.
absl::Status ValidateConfig(const ReasonerConfig& config);

}  // namespace clasp::reasoner
