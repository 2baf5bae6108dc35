#include "services/simulator/render/sensor_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "absl/strings/str_cat.h"
#include "services/common/splitmix64.h"

namespace clasp::render {
namespace {

// splitmix64 draws (services/common/splitmix64.h).
struct Draws {
  std::uint64_t state;
  std::uint64_t Next() { return SplitMix64Next(state); }
  double Uniform() { return (static_cast<double>(Next() >> 11) + 1.0) * 0x1.0p-53; }  // (0, 1]
  // Standard normal: a draw from a fixed table of 65536 Box-Muller samples, four table
  // indices per 64-bit draw. A 512 x 512 frame needs about a million; computing each with a
  // logarithm and a cosine cost 100 ms a frame, the table a few.
  double Gaussian() {
    if (pending == 0) {
      bits = Next();
      pending = 4;
    }
    const float value = GaussianTable()[bits & 0xFFFF];
    bits >>= 16;
    --pending;
    return value;
  }
  std::uint64_t bits = 0;
  int pending = 0;

  static const std::vector<float>& GaussianTable() {
    static const std::vector<float>* const table = [] {
      auto* t = new std::vector<float>(65536);
      std::uint64_t state = 0x5EED5EED5EEDull;
      auto next = [&state] {
        return (SplitMix64Next(state) >> 11) * 0x1.0p-53 + 0x1.0p-54;  // (0, 1)
      };
      constexpr double kTwoPi = 6.28318530717958647692;
      for (size_t i = 0; i < t->size(); i += 2) {
        const double r = std::sqrt(-2.0 * std::log(next())), a = kTwoPi * next();
        (*t)[i] = static_cast<float>(r * std::cos(a));
        (*t)[i + 1] = static_cast<float>(r * std::sin(a));
      }
      return t;
    }();
    return *table;
  }
};

absl::Status CheckNonNegative(const char* field, double value) {
  if (!std::isfinite(value) || value < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be finite and non-negative, got ", value));
  }
  return absl::OkStatus();
}

absl::Status CheckProbability(const char* field, double value) {
  if (!std::isfinite(value) || value < 0.0 || value > 1.0) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be in [0, 1], got ", value));
  }
  return absl::OkStatus();
}

absl::Status Validate(const DepthSensorModel& d, const ColourSensorModel& c) {
  for (const auto& [field, value] : {std::pair{"depth.noise_at_1m_m", d.noise_at_1m_m},
                                     {"depth.quantum_m", d.quantum_m},
                                     {"depth.edge_jump_m", d.edge_jump_m},
                                     {"depth.edge_band_m", d.edge_band_m},
                                     {"depth.dark_grey", d.dark_grey},
                                     {"depth.steep_angle_rad", d.steep_angle_rad},
                                     {"colour.noise_stddev", c.noise_stddev},
                                     {"colour.exposure_gain", c.exposure_gain},
                                     {"colour.white_balance[0]", c.white_balance[0]},
                                     {"colour.white_balance[1]", c.white_balance[1]},
                                     {"colour.white_balance[2]", c.white_balance[2]}}) {
    if (absl::Status s = CheckNonNegative(field, value); !s.ok()) return s;
  }
  for (const auto& [field, value] : {std::pair{"depth.edge_dropout", d.edge_dropout},
                                     {"depth.dark_dropout", d.dark_dropout},
                                     {"depth.steep_dropout", d.steep_dropout}}) {
    if (absl::Status s = CheckProbability(field, value); !s.ok()) return s;
  }
  if (d.steep_angle_rad > M_PI / 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth.steep_angle_rad must be at most pi/2, got ", d.steep_angle_rad));
  }
  return absl::OkStatus();
}

// Frames up to 2048 x 2048 keep their dropout mask between calls.
constexpr size_t kMaxRetainedMaskPixels = size_t{2048} * 2048;

std::uint8_t ToByte(double value) {
  return static_cast<std::uint8_t>(std::clamp(value + 0.5, 0.0, 255.0));
}

// Depth of a neighbour, or NaN outside the image.
inline float At(const cv::Mat& depth, int row, int col) {
  if (row < 0 || col < 0 || row >= depth.rows || col >= depth.cols) {
    return std::numeric_limits<float>::quiet_NaN();
  }
  return depth.at<float>(row, col);
}

}  // namespace

bool IsIdeal(const DepthSensorModel& d, const ColourSensorModel& c) {
  return d.noise_at_1m_m == 0.0 && d.quantum_m == 0.0 &&
         (d.edge_jump_m == 0.0 || d.edge_dropout == 0.0) && d.dark_dropout == 0.0 &&
         d.steep_dropout == 0.0 && c.noise_stddev == 0.0 && c.exposure_gain == 1.0 &&
         c.white_balance == std::array<double, 3>{1.0, 1.0, 1.0};
}

absl::Status ApplySensorModel(const DepthSensorModel& d, const ColourSensorModel& c,
                              const CameraModel& camera, std::uint64_t seed, RenderedFrame& frame) {
  if (absl::Status s = Validate(d, c); !s.ok()) return s;
  const int width = camera.intrinsics.width_px, height = camera.intrinsics.height_px;
  if (frame.rgb.type() != CV_8UC3 || frame.depth.type() != CV_32FC1 || frame.rgb.cols != width ||
      frame.rgb.rows != height || frame.depth.size() != frame.rgb.size()) {
    return absl::InvalidArgumentError(
        "frame: rgb (CV_8UC3) and depth (CV_32FC1) must both have the camera's size");
  }
  if (IsIdeal(d, c)) return absl::OkStatus();
  Draws draws{seed};

  // 1. Which depth pixels go missing, decided on the clean depth and colour (a neighbour's
  // noise must not make an edge). Per-thread mask, reused frame to frame.
  thread_local std::vector<std::uint8_t> missing;
  missing.assign(static_cast<size_t>(width) * height, 0);
  const double focal_px = 0.5 * (camera.intrinsics.fx_px + camera.intrinsics.fy_px);
  const double tan_steep = d.steep_dropout > 0.0 ? std::tan(d.steep_angle_rad) : 0.0;
  const bool edges = d.edge_jump_m > 0.0 && d.edge_dropout > 0.0;
  for (int row = 0; row < height; ++row) {
    const float* z = frame.depth.ptr<float>(row);
    const std::uint8_t* rgb = frame.rgb.ptr<std::uint8_t>(row);
    std::uint8_t* out = missing.data() + static_cast<size_t>(row) * width;
    for (int col = 0; col < width; ++col) {
      if (std::isnan(z[col])) continue;
      const float left = At(frame.depth, row, col - 1), right = At(frame.depth, row, col + 1);
      const float up = At(frame.depth, row - 1, col), down = At(frame.depth, row + 1, col);
      bool edge = false;
      if (edges) {
        for (const float n : {left, right, up, down}) {
          if (!std::isnan(n) && std::abs(n - z[col]) > d.edge_jump_m) edge = true;
        }
      }
      double p_miss = 0.0;
      if (edge) {
        const double pixel_m = z[col] / focal_px;
        p_miss = d.edge_band_m > 0.0 ? d.edge_dropout * std::min(1.0, d.edge_band_m / pixel_m)
                                     : d.edge_dropout;
      }
      if (d.dark_dropout > 0.0 && d.dark_grey > 0.0) {
        const double grey = (rgb[3 * col] + rgb[3 * col + 1] + rgb[3 * col + 2]) / 3.0;
        if (grey < d.dark_grey)
          p_miss = std::max(p_miss, d.dark_dropout * (1.0 - grey / d.dark_grey));
      }
      if (!edge && tan_steep > 0.0 && !std::isnan(left) && !std::isnan(right) && !std::isnan(up) &&
          !std::isnan(down)) {
        // Surface slope from the central differences: tan(angle to the view) ~ |grad z| f / z.
        const double gu = 0.5 * (right - left), gv = 0.5 * (down - up);
        const double tan_angle = std::sqrt(gu * gu + gv * gv) * focal_px / z[col];
        if (tan_angle > tan_steep) p_miss = std::max(p_miss, d.steep_dropout);
      }
      if (p_miss > 0.0 && draws.Uniform() <= p_miss) out[col] = 1;
    }
  }

  // 2. Depth: noise growing with z^2 (less on pixels coarser than the sensor's), quantisation,
  // dropout.
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const double image_pixel_at_1m_m = 1.0 / focal_px;
  const double noise_at_1m_m =
      d.noise_at_1m_m * (d.sensor_pixel_at_1m_m > 0.0
                             ? std::min(1.0, d.sensor_pixel_at_1m_m / image_pixel_at_1m_m)
                             : 1.0);
  for (int row = 0; row < height; ++row) {
    float* z = frame.depth.ptr<float>(row);
    const std::uint8_t* gone = missing.data() + static_cast<size_t>(row) * width;
    for (int col = 0; col < width; ++col) {
      if (std::isnan(z[col])) continue;
      if (gone[col]) {
        z[col] = nan;
        continue;
      }
      double value = z[col];
      if (noise_at_1m_m > 0.0) value += noise_at_1m_m * value * value * draws.Gaussian();
      if (d.quantum_m > 0.0) value = std::round(value / d.quantum_m) * d.quantum_m;
      z[col] = static_cast<float>(value);
    }
  }

  // Keep the mask warm for camera-sized frames, not for occasional huge ones (16 MB at 4096^2).
  if (missing.size() > kMaxRetainedMaskPixels) std::vector<std::uint8_t>().swap(missing);

  // 3. Colour: exposure and white balance (a per-channel gain), then sensor noise.
  const std::array<double, 3> gain = {c.exposure_gain * c.white_balance[0],
                                      c.exposure_gain * c.white_balance[1],
                                      c.exposure_gain * c.white_balance[2]};
  for (int row = 0; row < height; ++row) {
    std::uint8_t* rgb = frame.rgb.ptr<std::uint8_t>(row);
    for (int col = 0; col < 3 * width; ++col) {
      double value = rgb[col] * gain[col % 3];
      if (c.noise_stddev > 0.0) value += c.noise_stddev * draws.Gaussian();
      rgb[col] = ToByte(value);
    }
  }
  return absl::OkStatus();
}

}  // namespace clasp::render
