#include "services/camera/calibration_file.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgproc.hpp"
#ifdef CLASP_HAVE_OPENCV_CALIB3D
#include "opencv2/calib3d.hpp"
#endif

namespace clasp::camera {
namespace {

using json = nlohmann::ordered_json;

absl::StatusOr<double> Number(const json& object, const std::string& key,
                              const std::string& field) {
  if (!object.contains(key)) return absl::InvalidArgumentError(absl::StrCat(field, ": missing"));
  const json& v = object.at(key);
  if (!v.is_number()) return absl::InvalidArgumentError(absl::StrCat(field, ": not a number"));
  const double d = v.get<double>();
  if (!std::isfinite(d)) return absl::InvalidArgumentError(absl::StrCat(field, ": not finite"));
  return d;
}

absl::StatusOr<std::vector<double>> Numbers(const json& v, const std::string& field) {
  if (!v.is_array()) return absl::InvalidArgumentError(absl::StrCat(field, ": not a list"));
  std::vector<double> out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number() || !std::isfinite(v[i].get<double>())) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", i, "]: not a finite number"));
    }
    out.push_back(v[i].get<double>());
  }
  return out;
}

absl::StatusOr<CameraCalibration> FromJson(const json& j) {
  if (!j.is_object()) return absl::InvalidArgumentError("calibration: not a JSON object");
  CameraCalibration c;
  PinholeIntrinsics& k = c.intrinsics;
  for (auto [key, dst] : {std::pair<const char*, double*>{"fx_px", &k.fx_px},
                          {"fy_px", &k.fy_px},
                          {"cx_px", &k.cx_px},
                          {"cy_px", &k.cy_px}}) {
    absl::StatusOr<double> v = Number(j, key, key);
    if (!v.ok()) return v.status();
    *dst = *v;
  }
  for (auto [key, dst] : {std::pair<const char*, int*>{"image_width_px", &k.width_px},
                          {"image_height_px", &k.height_px}}) {
    if (!j.contains(key) || !j.at(key).is_number_integer()) {
      return absl::InvalidArgumentError(absl::StrCat(key, ": missing or not an integer"));
    }
    *dst = j.at(key).get<int>();
  }
  if (absl::Status s = ValidateIntrinsics(k); !s.ok()) return s;
  if (j.contains("distortion")) {
    absl::StatusOr<std::vector<double>> d = Numbers(j.at("distortion"), "distortion");
    if (!d.ok()) return d.status();
    if (d->size() != 0 && d->size() != 4 && d->size() != 5 && d->size() != 8) {
      return absl::InvalidArgumentError(
          absl::StrCat("distortion: ", d->size(),
                       " coefficients; OpenCV's k1 k2 p1 p2 [k3 [k4 k5 k6]] has 4, 5 or 8"));
    }
    c.distortion = *std::move(d);
  }
  if (j.contains("X_BC")) {
    const json& x = j.at("X_BC");
    if (!x.is_object() || !x.contains("translation_m") || !x.contains("rotation_xyzw")) {
      return absl::InvalidArgumentError("X_BC: needs translation_m and rotation_xyzw");
    }
    absl::StatusOr<std::vector<double>> t = Numbers(x.at("translation_m"), "X_BC.translation_m");
    if (!t.ok()) return t.status();
    absl::StatusOr<std::vector<double>> q = Numbers(x.at("rotation_xyzw"), "X_BC.rotation_xyzw");
    if (!q.ok()) return q.status();
    if (t->size() != 3) return absl::InvalidArgumentError("X_BC.translation_m: needs 3 numbers");
    if (q->size() != 4) return absl::InvalidArgumentError("X_BC.rotation_xyzw: needs 4 numbers");
    Eigen::Quaterniond quat((*q)[3], (*q)[0], (*q)[1], (*q)[2]);
    if (std::abs(quat.norm() - 1.0) > 1e-3) {
      return absl::InvalidArgumentError(
          absl::StrCat("X_BC.rotation_xyzw: norm ", quat.norm(), ", not a unit quaternion"));
    }
    Eigen::Isometry3d X_BC = Eigen::Isometry3d::Identity();
    X_BC.linear() = quat.normalized().toRotationMatrix();
    X_BC.translation() = Eigen::Vector3d((*t)[0], (*t)[1], (*t)[2]);
    c.X_BC = X_BC;
  }
  if (j.contains("intrinsics_rms_px") && j.at("intrinsics_rms_px").is_number()) {
    c.intrinsics_rms_px = j.at("intrinsics_rms_px").get<double>();
  }
  if (j.contains("extrinsics_rms_px") && j.at("extrinsics_rms_px").is_number()) {
    c.extrinsics_rms_px = j.at("extrinsics_rms_px").get<double>();
  }
  if (j.contains("views") && j.at("views").is_number_integer()) c.views = j.at("views").get<int>();
  return c;
}

}  // namespace

absl::StatusOr<CameraModel> CameraCalibration::Model() const {
  if (!X_BC) {
    return absl::FailedPreconditionError(
        "the calibration has no camera-to-base transform X_BC (run clasp-calibrate with "
        "--table_image)");
  }
  CameraModel model;
  model.intrinsics = intrinsics;
  model.X_BC = *X_BC;
  return model;
}

absl::StatusOr<CameraCalibration> ReadCalibrationFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  std::stringstream text;
  text << in.rdbuf();
  const json j = json::parse(text.str(), nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return absl::InvalidArgumentError(absl::StrCat(path, ": not JSON"));
  return FromJson(j);
}

std::string CalibrationJson(const CameraCalibration& c) {
  json j;
  j["image_width_px"] = c.intrinsics.width_px;
  j["image_height_px"] = c.intrinsics.height_px;
  j["fx_px"] = c.intrinsics.fx_px;
  j["fy_px"] = c.intrinsics.fy_px;
  j["cx_px"] = c.intrinsics.cx_px;
  j["cy_px"] = c.intrinsics.cy_px;
  j["distortion"] = c.distortion;
  if (c.X_BC) {
    const Eigen::Vector3d t = c.X_BC->translation();
    const Eigen::Quaterniond q(c.X_BC->linear());
    j["X_BC"] = {{"translation_m", {t.x(), t.y(), t.z()}},
                 {"rotation_xyzw", {q.x(), q.y(), q.z(), q.w()}}};
  }
  j["intrinsics_rms_px"] = c.intrinsics_rms_px;
  j["extrinsics_rms_px"] = c.extrinsics_rms_px;
  j["views"] = c.views;
  return j.dump(2) + "\n";
}

absl::Status WriteCalibrationFile(const std::string& path, const CameraCalibration& calibration) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << CalibrationJson(calibration);
    if (!out.flush()) return absl::InternalError(absl::StrCat("cannot write ", tmp));
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot rename ", tmp, ": ", ec.message()));
  return absl::OkStatus();
}

absl::StatusOr<Undistorter> Undistorter::Create(const CameraCalibration& calibration) {
  Undistorter u;
  u.width_px_ = calibration.intrinsics.width_px;
  u.height_px_ = calibration.intrinsics.height_px;
  bool distorted = false;
  for (double d : calibration.distortion) distorted |= d != 0.0;
  if (!distorted) return u;
#ifdef CLASP_HAVE_OPENCV_CALIB3D
  const PinholeIntrinsics& k = calibration.intrinsics;
  // OpenCV's pixel centres sit at integer coordinates, the project's at +0.5.
  const cv::Matx33d K(k.fx_px, 0, k.cx_px - 0.5, 0, k.fy_px, k.cy_px - 0.5, 0, 0, 1);
  try {
    cv::initUndistortRectifyMap(K, calibration.distortion, cv::noArray(), K,
                                cv::Size(k.width_px, k.height_px), CV_32FC1, u.map_x_, u.map_y_);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("distortion: ", e.what()));
  }
  return u;
#else
  return absl::FailedPreconditionError(
      "distortion: non-zero, and this build cannot undistort (OpenCV calib3d was not found)");
#endif
}

absl::StatusOr<cv::Mat> Undistorter::Apply(const cv::Mat& rgb) const {
  if (rgb.cols != width_px_ || rgb.rows != height_px_) {
    return absl::InvalidArgumentError(absl::StrCat("frame is ", rgb.cols, "x", rgb.rows,
                                                   " px but the calibration is ", width_px_, "x",
                                                   height_px_, " px"));
  }
  if (map_x_.empty()) return rgb;
  cv::Mat out;
  cv::remap(rgb, out, map_x_, map_y_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

}  // namespace clasp::camera
