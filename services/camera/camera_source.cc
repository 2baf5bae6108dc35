#include "services/camera/camera_source.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#ifdef CLASP_HAVE_OPENCV_VIDEOIO
#include "opencv2/videoio.hpp"
#endif

namespace clasp::camera {
namespace {

namespace fs = std::filesystem;

// BGR (OpenCV's order) or grey to RGB; the caller's Mat is not kept.
cv::Mat ToRgb(const cv::Mat& image) {
  cv::Mat rgb;
  if (image.channels() == 1) {
    cv::cvtColor(image, rgb, cv::COLOR_GRAY2RGB);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, rgb, cv::COLOR_BGRA2RGB);
  } else {
    cv::cvtColor(image, rgb, cv::COLOR_BGR2RGB);
  }
  if (rgb.depth() != CV_8U) rgb.convertTo(rgb, CV_8U, rgb.depth() == CV_16U ? 1.0 / 257.0 : 1.0);
  return rgb;
}

bool IsImageFile(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp";
}

class ImageFolderSource final : public CameraSource {
 public:
  ImageFolderSource(std::string folder, std::vector<std::string> files, bool loop)
      : folder_(std::move(folder)), files_(std::move(files)), loop_(loop) {}

  absl::StatusOr<cv::Mat> Grab() override {
    if (next_ >= files_.size()) {
      if (!loop_)
        return absl::OutOfRangeError(absl::StrCat("images:", folder_, ": no more images"));
      next_ = 0;
    }
    const std::string& path = files_[next_++];
    cv::Mat image;
    try {
      image = cv::imread(path, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      return absl::DataLossError(absl::StrCat(path, ": ", e.what()));
    }
    if (image.empty()) return absl::DataLossError(absl::StrCat(path, ": not a readable image"));
    return ToRgb(image);
  }

  std::string Describe() const override {
    return absl::StrCat("images:", folder_, " (", files_.size(), " files)");
  }

 private:
  const std::string folder_;
  const std::vector<std::string> files_;  // sorted by name
  const bool loop_;
  size_t next_ = 0;
};

#ifdef CLASP_HAVE_OPENCV_VIDEOIO
// Opens the device or file; NOT_FOUND when it does not exist, UNAVAILABLE when VideoCapture
// cannot open it.
absl::StatusOr<cv::VideoCapture> OpenCapture(const CameraSourceSpec& spec) {
  cv::VideoCapture capture;
  try {
    if (spec.kind == CameraSourceSpec::Kind::kV4l2) {
      int index = -1;
      if (absl::SimpleAtoi(spec.location, &index)) {
        capture.open(index, cv::CAP_V4L2);
      } else {
        if (!fs::exists(spec.location)) {
          return absl::NotFoundError(absl::StrCat("v4l2:", spec.location, ": no such device"));
        }
        capture.open(spec.location, cv::CAP_V4L2);
      }
      if (capture.isOpened()) {
        if (spec.width_px > 0) capture.set(cv::CAP_PROP_FRAME_WIDTH, spec.width_px);
        if (spec.height_px > 0) capture.set(cv::CAP_PROP_FRAME_HEIGHT, spec.height_px);
        capture.set(cv::CAP_PROP_BUFFERSIZE, 1);
      }
    } else {
      if (!fs::is_regular_file(spec.location)) {
        return absl::NotFoundError(absl::StrCat("video:", spec.location, ": no such file"));
      }
      capture.open(spec.location, cv::CAP_ANY);
    }
  } catch (const cv::Exception& e) {
    return absl::UnavailableError(absl::StrCat(spec.location, ": ", e.what()));
  }
  if (!capture.isOpened()) {
    return absl::UnavailableError(absl::StrCat(spec.location, ": VideoCapture cannot open it"));
  }
  return capture;
}

class VideoCaptureSource final : public CameraSource {
 public:
  VideoCaptureSource(CameraSourceSpec spec, cv::VideoCapture capture)
      : spec_(std::move(spec)), capture_(std::move(capture)) {}

  absl::StatusOr<cv::Mat> Grab() override {
    cv::Mat bgr;
    try {
      if (spec_.kind == CameraSourceSpec::Kind::kV4l2) {
        // The driver queues frames (4 by default for V4L2): drop what was captured before
        // this call, so that the frame shows the table after the arm's last move. Asking
        // for a one-frame queue at open time is not honoured by every driver.
        for (int i = 0; i < kStaleFramesDropped; ++i) capture_.grab();
      }
      if (!capture_.read(bgr) || bgr.empty()) {
        if (spec_.kind == CameraSourceSpec::Kind::kV4l2) {
          // A camera unplugged and plugged back, or a driver that stopped streaming, comes
          // back after a reopen; if this one fails too, the next capture tries again.
          capture_.release();
          absl::StatusOr<cv::VideoCapture> reopened = OpenCapture(spec_);
          if (!reopened.ok() || !reopened->read(bgr) || bgr.empty()) {
            return absl::UnavailableError(absl::StrCat(
                "v4l2:", spec_.location, ": the camera gave no frame, also after reopening"));
          }
          capture_ = *std::move(reopened);
          return ToRgb(bgr);
        }
        if (!spec_.loop) {
          return absl::OutOfRangeError(absl::StrCat("video:", spec_.location, ": no more frames"));
        }
        capture_.set(cv::CAP_PROP_POS_FRAMES, 0);
        if (!capture_.read(bgr) || bgr.empty()) {
          return absl::DataLossError(absl::StrCat("video:", spec_.location, ": no frame"));
        }
      }
    } catch (const cv::Exception& e) {
      return absl::UnavailableError(absl::StrCat(Describe(), ": ", e.what()));
    }
    return ToRgb(bgr);
  }

  std::string Describe() const override {
    const char* scheme = spec_.kind == CameraSourceSpec::Kind::kV4l2 ? "v4l2:" : "video:";
    return absl::StrCat(scheme, spec_.location, " ",
                        static_cast<int>(capture_.get(cv::CAP_PROP_FRAME_WIDTH)), "x",
                        static_cast<int>(capture_.get(cv::CAP_PROP_FRAME_HEIGHT)));
  }

 private:
  // More than the V4L2 backend's default queue of 4 buffers.
  static constexpr int kStaleFramesDropped = 5;
  const CameraSourceSpec spec_;
  cv::VideoCapture capture_;
};

absl::StatusOr<std::unique_ptr<CameraSource>> OpenVideoCapture(const CameraSourceSpec& spec) {
  absl::StatusOr<cv::VideoCapture> capture = OpenCapture(spec);
  if (!capture.ok()) return capture.status();
  return std::make_unique<VideoCaptureSource>(spec, *std::move(capture));
}
#endif

}  // namespace

absl::StatusOr<CameraSourceSpec> ParseCameraSource(absl::string_view text,
                                                   const std::string& field) {
  CameraSourceSpec spec;
  const std::pair<absl::string_view, CameraSourceSpec::Kind> schemes[] = {
      {"v4l2:", CameraSourceSpec::Kind::kV4l2},
      {"video:", CameraSourceSpec::Kind::kVideoFile},
      {"images:", CameraSourceSpec::Kind::kImageFolder}};
  for (const auto& [scheme, kind] : schemes) {
    if (absl::StartsWith(text, scheme)) {
      spec.kind = kind;
      spec.location = std::string(text.substr(scheme.size()));
      if (spec.location.empty()) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, ": '", text, "' names no device, file or folder"));
      }
      return spec;
    }
  }
  return absl::InvalidArgumentError(
      absl::StrCat(field, ": '", text, "' is not v4l2:DEVICE, video:FILE or images:FOLDER"));
}

bool VideoCaptureAvailable() {
#ifdef CLASP_HAVE_OPENCV_VIDEOIO
  return true;
#else
  return false;
#endif
}

absl::StatusOr<std::unique_ptr<CameraSource>> OpenCameraSource(const CameraSourceSpec& spec) {
  if (spec.kind == CameraSourceSpec::Kind::kImageFolder) {
    std::error_code ec;
    if (!fs::is_directory(spec.location, ec)) {
      return absl::NotFoundError(absl::StrCat("images:", spec.location, ": no such folder"));
    }
    std::vector<std::string> files;
    for (const fs::directory_entry& entry : fs::directory_iterator(spec.location, ec)) {
      if (entry.is_regular_file() && IsImageFile(entry.path())) files.push_back(entry.path());
    }
    if (ec) return absl::NotFoundError(absl::StrCat("images:", spec.location, ": ", ec.message()));
    if (files.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat("images:", spec.location, ": no .png, .jpg, .jpeg or .bmp files"));
    }
    std::sort(files.begin(), files.end());
    return std::make_unique<ImageFolderSource>(spec.location, std::move(files), spec.loop);
  }
#ifdef CLASP_HAVE_OPENCV_VIDEOIO
  return OpenVideoCapture(spec);
#else
  return absl::UnimplementedError(
      absl::StrCat(spec.location,
                   ": this build reads no cameras or video files (OpenCV videoio was not found: "
                   "install libopencv-videoio-dev and rebuild)"));
#endif
}

}  // namespace clasp::camera
