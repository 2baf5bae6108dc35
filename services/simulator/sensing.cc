#include "services/simulator/sensing.h"

#include <algorithm>
#include <cmath>

#include "services/common/splitmix64.h"
#include "services/simulator/object_catalog.h"

namespace clasp::sim {
namespace {

// splitmix64 draws (services/common/splitmix64.h).
struct Draws {
  std::uint64_t state;
  std::uint64_t Next() { return SplitMix64Next(state); }
  double Uniform() { return (static_cast<double>(Next() >> 11) + 0.5) * 0x1.0p-53; }  // (0, 1)
  double Symmetric() { return 2.0 * Uniform() - 1.0; }                                // (-1, 1)
  double Gaussian() {
    constexpr double kTwoPi = 6.28318530717958647692;
    return std::sqrt(-2.0 * std::log(Uniform())) * std::cos(kTwoPi * Uniform());
  }
  int Index(int n) { return static_cast<int>(Next() % static_cast<std::uint64_t>(n)); }
};

std::uint64_t Mix(std::uint64_t a, std::uint64_t b) {
  Draws d{a ^ (b * 0xD1B54A32D192ED03ull)};
  return d.Next();
}

SensingConditions Realistic() {
  SensingConditions c;
  // Structured-light / active-stereo depth (RealSense D4xx class): about 1.5 mm at 0.9 m,
  // growing with z^2; 16-bit millimetre output; holes where the pattern is shadowed at depth
  // edges, on dark (low-return) and on grazing surfaces.
  c.depth.noise_at_1m_m = 0.0018;
  // That sigma is per sensor pixel, taken as the simulator's 512 px camera's (focal 549 px):
  // a 128 px image, each pixel the mean of 4 x 4 of them, has a quarter of it.
  c.depth.sensor_pixel_at_1m_m = 1.0 / 540.0;
  c.depth.quantum_m = 0.001;
  c.depth.edge_jump_m = 0.01;
  c.depth.edge_dropout = 0.5;
  c.depth.edge_band_m = 0.002;
  c.depth.dark_grey = 40.0;
  c.depth.dark_dropout = 0.6;
  c.depth.steep_angle_rad = 75.0 * M_PI / 180.0;
  c.depth.steep_dropout = 0.3;
  // A consumer colour sensor: a few grey levels of noise; auto exposure and white balance
  // that wander by several per cent from frame to frame.
  c.colour_noise_stddev = 3.0;
  c.exposure_jitter = 0.10;
  c.white_balance_jitter = 0.05;
  c.instance_colours = true;
  c.instance_brightness_jitter = 0.15;
  c.instance_rgb_jitter = 12.0;
  // A hand-eye calibration good to a few millimetres and a fraction of a degree.
  c.calibration_translation_stddev_m = 0.0015;
  c.calibration_rotation_stddev_rad = 0.15 * M_PI / 180.0;
  // Objects of the same class differ in surface and fill: mu 0.4..0.6, mass +-20 %.
  c.friction_spread = 0.2;
  c.mass_spread = 0.2;
  return c;
}

}  // namespace

std::optional<SensingProfile> SensingProfileFromName(std::string_view name) {
  if (name == "ideal") return SensingProfile::kIdeal;
  if (name == "realistic") return SensingProfile::kRealistic;
  return std::nullopt;
}

std::string_view SensingProfileName(SensingProfile profile) {
  return profile == SensingProfile::kRealistic ? "realistic" : "ideal";
}

const SensingConditions& ConditionsFor(SensingProfile profile) {
  static const SensingConditions ideal;
  static const SensingConditions realistic = Realistic();
  return profile == SensingProfile::kRealistic ? realistic : ideal;
}

std::uint64_t EffectiveSensingSeed(std::uint64_t sensing_seed, std::uint64_t scene_seed) {
  return sensing_seed != 0 ? sensing_seed : Mix(scene_seed, 0x5E45196ull);
}

EpisodeSensing DrawEpisodeSensing(SensingProfile profile, std::uint64_t seed,
                                  const std::vector<ObjectClass>& classes, double mu) {
  const SensingConditions& c = ConditionsFor(profile);
  EpisodeSensing out;
  out.profile = profile;
  out.seed = seed;
  for (size_t i = 0; i < classes.size(); ++i) {
    ObjectVariation v;
    v.friction = mu;
    if (profile == SensingProfile::kIdeal) {
      out.objects.push_back(v);
      continue;
    }
    // Each object its own stream, so that one object's draws do not shift another's.
    Draws d{Mix(seed, 1000 + i)};
    v.friction = mu * (1.0 + c.friction_spread * d.Symmetric());
    v.mass_scale = 1.0 + c.mass_spread * d.Symmetric();
    if (c.instance_colours) {
      const ObjectModel& model = CatalogModel(classes[i]);
      const InstanceColourChoices& choices = InstanceColours(classes[i]);
      const cv::Vec3b chosen =
          choices.colours.empty()
              ? choices.base
              : choices.colours[d.Index(static_cast<int>(choices.colours.size()))];
      const double brightness = 1.0 + c.instance_brightness_jitter * d.Symmetric();
      std::array<double, 3> shift{};
      for (double& s : shift) s = c.instance_rgb_jitter * d.Symmetric();
      for (const PartSpec& part : model.parts) {
        const cv::Vec3b base = part.rgb == choices.base ? chosen : part.rgb;
        cv::Vec3b rgb;
        for (int ch = 0; ch < 3; ++ch) {
          rgb[ch] = static_cast<std::uint8_t>(
              std::clamp(base[ch] * brightness + shift[ch] + 0.5, 0.0, 255.0));
        }
        v.part_rgb.push_back(rgb);
      }
    }
    out.objects.push_back(std::move(v));
  }
  if (profile != SensingProfile::kIdeal) {
    Draws d{Mix(seed, 77)};
    Eigen::Vector3d t, r;
    for (int k = 0; k < 3; ++k) t[k] = c.calibration_translation_stddev_m * d.Gaussian();
    for (int k = 0; k < 3; ++k) r[k] = c.calibration_rotation_stddev_rad * d.Gaussian();
    out.X_CtrueCreported = Eigen::Isometry3d::Identity();
    out.X_CtrueCreported.translation() = t;
    if (r.norm() > 0.0) {
      out.X_CtrueCreported.linear() =
          Eigen::AngleAxisd(r.norm(), r.normalized()).toRotationMatrix();
    }
  }
  return out;
}

std::uint64_t FrameNoiseSeed(std::uint64_t episode_seed, std::uint64_t frame) {
  return Mix(episode_seed, 0xF000000ull + frame);
}

render::ColourSensorModel FrameColourModel(const SensingConditions& c, std::uint64_t episode_seed,
                                           std::uint64_t frame) {
  render::ColourSensorModel m;
  m.noise_stddev = c.colour_noise_stddev;
  if (c.exposure_jitter == 0.0 && c.white_balance_jitter == 0.0) return m;
  Draws d{Mix(episode_seed, 0xE000000ull + frame)};
  m.exposure_gain = 1.0 + c.exposure_jitter * d.Symmetric();
  for (double& g : m.white_balance) g = 1.0 + c.white_balance_jitter * d.Symmetric();
  return m;
}

}  // namespace clasp::sim
