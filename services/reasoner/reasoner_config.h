#pragma once
// Typed configuration of the reasoner: gripper geometry, energy weights, constraint limits,
// heuristic-correction bounds and the VLM endpoint. Every number has a default that matches the
// WidowX 250S (see /work/shared/reference/widowx250s.md) and the paper's simulation.

#include <cmath>
#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"

namespace clasp::reasoner {

// Parallel-jaw gripper limits. The WidowX 250S fingers each travel 0.015-0.037 m from the centre,
// i.e. 0.030-0.074 m between the finger frames; the pads take ~0.018 m of that, so the object
// width that fits between the pads is about 0.010-0.055 m.
struct GripperConfig {
  // The simulated pads' free gap is 14-58 mm (services/simulator/PHYSICS.md); the
  // controller's planner accepts up to 54 mm with its clearance.
  double min_object_width_m = 0.016;     // narrowest object the closed pads still squeeze
  double max_object_width_m = 0.054;     // widest object the open pads clear
  double finger_thickness_m = 0.012;     // pad + finger extent along the closing axis
  double finger_width_m = 0.018;         // pad extent across the closing axis
  double opening_margin_m = 0.008;       // extra opening beyond the object width before closing
  double finger_insert_depth_m = 0.015;  // how far below the object's top the pads go
  double friction_coefficient = 0.5;     // mu; the friction cone half-angle is atan(mu)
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

// OpenAI-compatible chat-completions endpoint of the VLM backend.
struct VlmConfig {
  std::string base_url = "http://127.0.0.1:8000/v1";  // POST {base_url}/chat/completions
  std::string model = "qwen2-vl-7b-instruct";
  std::string api_key_env = "CLASP_VLM_API_KEY";  // name of the env var holding the key
  absl::Duration connect_timeout = absl::Seconds(5);
  absl::Duration request_timeout = absl::Seconds(60);  // per HTTP attempt
  int max_retries = 3;                                 // for 429, 5xx and timeouts
  absl::Duration initial_backoff = absl::Milliseconds(200);
  absl::Duration max_backoff = absl::Seconds(5);
  int max_reasks = 2;  // re-asks after an invalid reply before the analytic fallback
  bool include_perception_prior = true;
  bool fallback_on_unavailable = true;  // analytic fallback when the endpoint stays down
  double temperature = 0.0;
  int max_tokens = 1024;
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
