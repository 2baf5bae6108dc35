#pragma once
// Where a real robot's frames come from: a V4L2/USB camera through OpenCV's VideoCapture, a
// video file, or a folder of images (the last two replay recorded sessions and make the real
// path testable without a camera). Frames come out as CV_8UC3 in RGB order, the layout every
// CLASP stage takes (services/coordinator/stages.h Frame::rgb); a source has no depth.

#include <memory>
#include <string>
#include "absl/strings/string_view.h"

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace clasp::camera {

struct CameraSourceSpec {
  enum class Kind { kV4l2, kVideoFile, kImageFolder };
  Kind kind = Kind::kImageFolder;
  // kV4l2: a device path ("/dev/video0") or index ("0"); kVideoFile: the file; kImageFolder:
  // the folder, whose *.png / *.jpg / *.jpeg / *.bmp files are served in name order.
  std::string location;
  // kV4l2 only: the capture size asked of the driver (0 = the device's default). It must
  // match the calibration's image size; a driver that picks another size is caught at the
  // first capture.
  int width_px = 0;
  int height_px = 0;
  // Files: start again from the first frame after the last (false: OUT_OF_RANGE then).
  bool loop = true;
};

// Parses "v4l2:/dev/video0", "v4l2:0", "video:PATH" or "images:DIR". INVALID_ARGUMENT naming
// `field` for another scheme or an empty location.
absl::StatusOr<CameraSourceSpec> ParseCameraSource(absl::string_view text,
                                                   const std::string& field);

// True when this build reads cameras and video files (OpenCV videoio was found at build time).
bool VideoCaptureAvailable();

class CameraSource {
 public:
  virtual ~CameraSource() = default;
  // The next frame, CV_8UC3 RGB. A camera's frame is taken after the call starts (stale
  // frames the driver buffered are dropped), so it shows the table as it is now.
  // UNAVAILABLE when the device gives no frame (unplugged, busy); OUT_OF_RANGE at the end of
  // a file source that does not loop; DATA_LOSS for an unreadable image file. Not
  // thread-safe: one caller at a time.
  virtual absl::StatusOr<cv::Mat> Grab() = 0;
  // "images:/path (12 files)", "v4l2:/dev/video0 640x480", ... for logs.
  virtual std::string Describe() const = 0;
};

// Opens the source. NOT_FOUND for a missing folder, file or device; INVALID_ARGUMENT for a
// folder without images; UNAVAILABLE for a device or file VideoCapture cannot open;
// UNIMPLEMENTED for kV4l2 / kVideoFile in a build without videoio.
absl::StatusOr<std::unique_ptr<CameraSource>> OpenCameraSource(const CameraSourceSpec& spec);

}  // namespace clasp::camera
