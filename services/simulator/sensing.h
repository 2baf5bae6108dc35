#pragma once
// Sensing conditions of the simulated cell (docs/SENSING.md): how the camera and the world
// depart from the ideal. Each condition is a named knob; the profiles `ideal` (flat class
// colours, exact depth, exact calibration, the catalogue's friction and masses: the
// behaviour before these conditions existed, bit for bit) and `realistic` combine them.
// Every draw is seeded (ResetRequest.sensing_seed), so an episode is reproducible as a whole.

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include "Eigen/Geometry"
#include "opencv2/core.hpp"
#include "services/common/scene.h"
#include "services/simulator/render/sensor_model.h"

namespace clasp::sim {

enum class SensingProfile { kIdeal = 0, kRealistic = 1 };

// "ideal" / "realistic"; nullopt for anything else.
std::optional<SensingProfile> SensingProfileFromName(std::string_view name);
std::string_view SensingProfileName(SensingProfile profile);

struct SensingConditions {
  // Depth: sigma = noise_at_1m_m * z^2, quantisation, missing pixels at edges and on dark or
  // steep surfaces (render::DepthSensorModel).
  render::DepthSensorModel depth;
  // Colour, per frame: Gaussian sensor noise (grey levels); the exposure gain is drawn
  // uniformly in 1 +- exposure_jitter and each channel's white-balance gain in
  // 1 +- white_balance_jitter.
  double colour_noise_stddev = 0.0;
  double exposure_jitter = 0.0;
  double white_balance_jitter = 0.0;
  // Colour, per object instance: one of its class's plausible colours (InstanceColourChoices
  // in object_catalog.h), every part's brightness scaled by 1 +- instance_brightness_jitter
  // and each channel moved by +- instance_rgb_jitter grey levels.
  bool instance_colours = false;
  double instance_brightness_jitter = 0.0;
  double instance_rgb_jitter = 0.0;
  // Calibration: the camera pose handed to perception is the true one moved, in the camera
  // frame, by a Gaussian translation (per axis, metres) and rotation (per axis, radians),
  // drawn once per episode.
  double calibration_translation_stddev_m = 0.0;
  double calibration_rotation_stddev_rad = 0.0;
  // World, per object: Coulomb friction uniformly in mu (1 +- friction_spread) around the
  // cell's mu; mass (and inertia) scaled uniformly by 1 +- mass_spread.
  double friction_spread = 0.0;
  double mass_spread = 0.0;
};

// The knobs of a profile (their values and reasons: docs/SENSING.md).
const SensingConditions& ConditionsFor(SensingProfile profile);

// What one episode drew for one object.
struct ObjectVariation {
  double friction = 0.0;  // Coulomb mu of the object's surfaces
  double mass_scale = 1.0;
  std::vector<cv::Vec3b> part_rgb;  // one per catalogue part; empty = the catalogue's colours
};

// Everything one episode draws (at Reset): per-object variations, the calibration error.
struct EpisodeSensing {
  SensingProfile profile = SensingProfile::kIdeal;
  std::uint64_t seed = 0;
  std::vector<ObjectVariation> objects;
  // The reported camera pose is X_BC_true * X_CtrueCreported.
  Eigen::Isometry3d X_CtrueCreported = Eigen::Isometry3d::Identity();
};

// The seed of an episode's sensing draws: `sensing_seed`, or when 0 one derived from the
// scene seed.
std::uint64_t EffectiveSensingSeed(std::uint64_t sensing_seed, std::uint64_t scene_seed);

// Draws an episode's sensing for objects of `classes` with the cell's friction `mu`.
// The ideal profile draws nothing: catalogue colours and masses, mu, identity calibration.
EpisodeSensing DrawEpisodeSensing(SensingProfile profile, std::uint64_t seed,
                                  const std::vector<ObjectClass>& classes, double mu);

// The per-frame colour model of frame number `frame` of an episode (exposure and white
// balance drawn from the episode seed and the frame number).
render::ColourSensorModel FrameColourModel(const SensingConditions& conditions,
                                           std::uint64_t episode_seed, std::uint64_t frame);

// The seed of frame `frame`'s noise.
std::uint64_t FrameNoiseSeed(std::uint64_t episode_seed, std::uint64_t frame);

}  // namespace clasp::sim
