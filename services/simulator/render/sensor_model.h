#pragma once
// A depth camera's and a colour sensor's departures from the ideal render, applied in place to
// a RenderedFrame (docs/SENSING.md): depth noise growing with the square of the distance,
// millimetre quantisation, missing depth at depth edges and on dark or steep surfaces; colour
// sensor noise, an exposure gain and a white balance. The instance image (ground truth) is
// left alone. All draws come from one seed, so a frame is reproducible bit for bit.
//
// Memory: the only scratch is a per-thread byte mask of the frame's size, kept between calls
// (no multi-MB allocation per frame, docs/PERFORMANCE.md).

#include <array>
#include <cstdint>

#include "absl/status/status.h"
#include "services/common/camera.h"
#include "services/simulator/render/renderer.h"

namespace clasp::render {

struct DepthSensorModel {
  // Axial noise of a structured-light / stereo sensor: sigma(z) = noise_at_1m_m * z^2 (z in
  // metres), since stereo depth error grows with z^2 / (focal * baseline). 0 = off.
  double noise_at_1m_m = 0.0;
  // Size of the sensor's own pixel on the surface at 1 m (metres; grows with z like any
  // pixel). An image pixel larger than the sensor's is the mean of (ratio)^2 sensor pixels, so
  // its noise is sigma(z) * sensor pixel / image pixel (a coarse image of a finer sensor).
  // 0 = sigma(z) whatever the image's resolution.
  double sensor_pixel_at_1m_m = 0.0;
  // Output step, metres (a 16-bit millimetre depth image quantises to 0.001). 0 = off.
  double quantum_m = 0.0;
  // A pixel whose 4-neighbour differs in depth by more than this (metres) is on a depth edge,
  // where the projector's pattern or the second view is occluded; it is missing (NaN) with
  // probability edge_dropout. Both 0 = off.
  double edge_jump_m = 0.0;
  double edge_dropout = 0.0;
  // Width of the missing band along an edge on the surface (metres): a pixel larger than the
  // band is missing only with edge_dropout * band / pixel size (a coarse image of a finer
  // sensor fills most of the band from its valid part). 0 = edge_dropout whatever the pixel.
  double edge_band_m = 0.0;
  // Dark surfaces return too little light: a pixel whose ideal grey value (0..255) is below
  // dark_grey is missing with probability dark_dropout * (1 - grey / dark_grey).
  double dark_grey = 0.0;
  double dark_dropout = 0.0;
  // Steep surfaces (seen at a grazing angle): a pixel whose surface normal is more than
  // steep_angle_rad from the viewing direction is missing with probability steep_dropout.
  double steep_angle_rad = 0.0;
  double steep_dropout = 0.0;
};

struct ColourSensorModel {
  // Per-channel Gaussian sensor noise, grey levels (0 = off).
  double noise_stddev = 0.0;
  // Exposure gain applied to every channel, and white-balance gains per channel (RGB order);
  // 1 = unchanged.
  double exposure_gain = 1.0;
  std::array<double, 3> white_balance{1.0, 1.0, 1.0};
};

// True when the models change nothing (then ApplySensorModel returns at once).
bool IsIdeal(const DepthSensorModel& depth, const ColourSensorModel& colour);

// Applies both models to `frame` (rgb CV_8UC3, depth CV_32FC1 of the camera's size) as seen
// by `camera` (the true camera: its focal length turns depth gradients into surface angles).
// INVALID_ARGUMENT naming the field for negative, non-finite or out-of-range settings
// (probabilities outside [0, 1]) or frame images of the wrong type or size.
absl::Status ApplySensorModel(const DepthSensorModel& depth, const ColourSensorModel& colour,
                              const CameraModel& camera, std::uint64_t seed, RenderedFrame& frame);

}  // namespace clasp::render
