#include "services/common/grpc/proto_conversions.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "services/common/status_macros.h"

namespace clasp {
namespace {

absl::Status CheckSize(int width, int height, const std::string& field) {
  if (width <= 0 || height <= 0 || width > kMaxImageSidePx || height > kMaxImageSidePx) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": image size ", width, "x", height,
                                                   " must be within 1..", kMaxImageSidePx));
  }
  return absl::OkStatus();
}

// Decodes compressed bytes with OpenCV, catching its exceptions at this edge.
absl::StatusOr<cv::Mat> Decode(const std::string& bytes, int flags, const std::string& field) {
  if (bytes.empty()) return absl::InvalidArgumentError(absl::StrCat(field, ": empty image data"));
  cv::Mat out;
  try {
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8UC1,
                      const_cast<char*>(bytes.data()));
    out = cv::imdecode(buf, flags);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": cannot decode image: ", e.what()));
  }
  if (out.empty()) return absl::InvalidArgumentError(absl::StrCat(field, ": cannot decode image"));
  return out;
}

// Wraps raw row-major bytes of the declared size and element type, checking the length: a
// copy, or with `borrow` a header over the message's bytes (no copy).
absl::StatusOr<cv::Mat> FromRaw(const v1::Image& image, int type, const std::string& field,
                                bool borrow = false) {
  RETURN_IF_ERROR(CheckSize(image.width_px(), image.height_px(), field));
  const size_t expected = static_cast<size_t>(image.width_px()) * image.height_px() *
                          CV_ELEM_SIZE(type);
  if (image.data().size() != expected) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": data has ", image.data().size(),
                                                   " bytes, expected ", expected, " for ",
                                                   image.width_px(), "x", image.height_px()));
  }
  if (borrow) {
    return cv::Mat(image.height_px(), image.width_px(), type,
                   const_cast<char*>(image.data().data()));
  }
  cv::Mat out(image.height_px(), image.width_px(), type);
  std::memcpy(out.data, image.data().data(), expected);
  return out;
}

// Copies the pixels row by row into out.data, reusing its capacity (no fresh buffer to
// fault in when the message is kept across frames).
void SetRaw(const cv::Mat& m, v1::ImageEncoding encoding, v1::Image* out) {
  out->set_width_px(m.cols);
  out->set_height_px(m.rows);
  out->set_encoding(encoding);
  const size_t row_bytes = static_cast<size_t>(m.cols) * m.elemSize();
  std::string* data = out->mutable_data();
  data->resize(row_bytes * m.rows);
  for (int r = 0; r < m.rows; ++r) std::memcpy(data->data() + r * row_bytes, m.ptr(r), row_bytes);
}

// Compresses `image` (BGR or grey, as OpenCV wants) into out.data.
absl::Status SetEncoded(const cv::Mat& image, v1::ImageEncoding encoding, v1::Image* out) {
  std::vector<uchar> buf;
  try {
    if (encoding == v1::IMAGE_ENCODING_JPEG) {
      cv::imencode(".jpg", image, buf, {cv::IMWRITE_JPEG_QUALITY, 90});
    } else {
      // Fast compression: these frames are produced at the control rate.
      cv::imencode(".png", image, buf, {cv::IMWRITE_PNG_COMPRESSION, 1});
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(
        absl::StrCat(v1::ImageEncoding_Name(encoding), " encoding failed: ", e.what()));
  }
  out->set_width_px(image.cols);
  out->set_height_px(image.rows);
  out->set_encoding(encoding);
  out->mutable_data()->assign(reinterpret_cast<const char*>(buf.data()), buf.size());
  return absl::OkStatus();
}

absl::Status UnsupportedEncoding(v1::ImageEncoding encoding, const std::string& field,
                                 const char* allowed) {
  const std::string name = v1::ImageEncoding_IsValid(encoding)
                               ? v1::ImageEncoding_Name(encoding)
                               : absl::StrCat(static_cast<int>(encoding));
  return absl::InvalidArgumentError(
      absl::StrCat(field, ": unsupported encoding ", name, " (", allowed, ")"));
}

absl::Status CheckDeclaredSize(const v1::Image& image, const cv::Mat& decoded,
                               const std::string& field) {
  if ((image.width_px() != 0 && image.width_px() != decoded.cols) ||
      (image.height_px() != 0 && image.height_px() != decoded.rows)) {
    return absl::InvalidArgumentError(absl::StrCat(
        field, ": declared size ", image.width_px(), "x", image.height_px(),
        " does not match the encoded ", decoded.cols, "x", decoded.rows));
  }
  return CheckSize(decoded.cols, decoded.rows, field);
}

v1::Vector2 Vec2(double x, double y) {
  v1::Vector2 v;
  v.set_x(x);
  v.set_y(y);
  return v;
}

bool Finite(double x) { return std::isfinite(x); }

}  // namespace

absl::StatusOr<v1::Image> ToProtoImage(const cv::Mat& image, bool raw) {
  if (image.empty()) return absl::InvalidArgumentError("image is empty");
  if (image.type() != CV_8UC3 && image.type() != CV_8UC1) {
    return absl::InvalidArgumentError("image must be CV_8UC3 (RGB) or CV_8UC1");
  }
  v1::Image out;
  if (raw) {
    SetRaw(image, image.channels() == 3 ? v1::IMAGE_ENCODING_RGB8 : v1::IMAGE_ENCODING_MONO8,
           &out);
    return out;
  }
  cv::Mat bgr;
  if (image.channels() == 3) {
    cv::cvtColor(image, bgr, cv::COLOR_RGB2BGR);
  } else {
    bgr = image;
  }
  std::vector<uchar> buf;
  try {
    // Fast compression: these frames are produced at the control rate.
    cv::imencode(".png", bgr, buf, {cv::IMWRITE_PNG_COMPRESSION, 1});
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("PNG encoding failed: ", e.what()));
  }
  out.set_width_px(image.cols);
  out.set_height_px(image.rows);
  out.set_encoding(v1::IMAGE_ENCODING_PNG);
  out.set_data(reinterpret_cast<const char*>(buf.data()), buf.size());
  return out;
}

absl::StatusOr<cv::Mat> FromProtoColorImage(const v1::Image& image, const std::string& field) {
  switch (image.encoding()) {
    case v1::IMAGE_ENCODING_PNG:
    case v1::IMAGE_ENCODING_JPEG: {
      ASSIGN_OR_RETURN(cv::Mat decoded, Decode(image.data(), cv::IMREAD_COLOR, field));
      RETURN_IF_ERROR(CheckDeclaredSize(image, decoded, field));
      cv::Mat rgb;
      cv::cvtColor(decoded, rgb, cv::COLOR_BGR2RGB);
      return rgb;
    }
    case v1::IMAGE_ENCODING_RGB8:
      return FromRaw(image, CV_8UC3, field);
    case v1::IMAGE_ENCODING_MONO8: {
      ASSIGN_OR_RETURN(cv::Mat grey, FromRaw(image, CV_8UC1, field));
      cv::Mat rgb;
      cv::cvtColor(grey, rgb, cv::COLOR_GRAY2RGB);
      return rgb;
    }
    default:
      return absl::InvalidArgumentError(absl::StrCat(
          field, ": unsupported colour image encoding ", v1::ImageEncoding_Name(image.encoding()),
          " (", static_cast<int>(image.encoding()), ")"));
  }
}

absl::StatusOr<FrameEncoding> FrameEncodingFrom(v1::ImageEncoding rgb, v1::ImageEncoding depth,
                                                const std::string& rgb_field,
                                                const std::string& depth_field) {
  FrameEncoding out;
  switch (rgb) {
    case v1::IMAGE_ENCODING_UNSPECIFIED:
      break;
    case v1::IMAGE_ENCODING_RGB8:
    case v1::IMAGE_ENCODING_PNG:
    case v1::IMAGE_ENCODING_JPEG:
      out.rgb = rgb;
      break;
    default:
      return UnsupportedEncoding(rgb, rgb_field, "RGB8, PNG or JPEG");
  }
  switch (depth) {
    case v1::IMAGE_ENCODING_UNSPECIFIED:
      break;
    case v1::IMAGE_ENCODING_FLOAT32:
    case v1::IMAGE_ENCODING_UINT16:
    case v1::IMAGE_ENCODING_PNG:
      out.depth = depth;
      break;
    default:
      return UnsupportedEncoding(depth, depth_field, "FLOAT32, UINT16 or PNG");
  }
  return out;
}

absl::Status SetProtoColorImage(const cv::Mat& rgb, v1::ImageEncoding encoding, v1::Image* out) {
  if (rgb.empty() || rgb.type() != CV_8UC3) {
    return absl::InvalidArgumentError("rgb image must be a non-empty CV_8UC3 (RGB)");
  }
  if (encoding == v1::IMAGE_ENCODING_RGB8) {
    SetRaw(rgb, encoding, out);
    return absl::OkStatus();
  }
  if (encoding != v1::IMAGE_ENCODING_PNG && encoding != v1::IMAGE_ENCODING_JPEG) {
    return UnsupportedEncoding(encoding, "rgb", "RGB8, PNG or JPEG");
  }
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return SetEncoded(bgr, encoding, out);
}

absl::Status SetProtoDepth(const cv::Mat& depth_m, v1::ImageEncoding encoding, v1::Image* out) {
  if (depth_m.empty() || depth_m.type() != CV_32FC1) {
    return absl::InvalidArgumentError("depth image must be a non-empty CV_32FC1 (metres)");
  }
  if (encoding == v1::IMAGE_ENCODING_FLOAT32) {
    SetRaw(depth_m, encoding, out);
    return absl::OkStatus();
  }
  if (encoding != v1::IMAGE_ENCODING_UINT16 && encoding != v1::IMAGE_ENCODING_PNG) {
    return UnsupportedEncoding(encoding, "depth", "FLOAT32, UINT16 or PNG");
  }
  // Metres to millimetres; NaN and non-positive depths become 0 (= invalid).
  cv::Mat mm(depth_m.size(), CV_16UC1);
  for (int r = 0; r < depth_m.rows; ++r) {
    const float* src = depth_m.ptr<float>(r);
    uint16_t* dst = mm.ptr<uint16_t>(r);
    for (int c = 0; c < depth_m.cols; ++c) {
      const float v = src[c] * 1e3f;
      dst[c] = !(v > 0.5f) ? 0 : v >= 65535.0f ? 65535 : static_cast<uint16_t>(std::lround(v));
    }
  }
  if (encoding == v1::IMAGE_ENCODING_UINT16) {
    SetRaw(mm, encoding, out);
    return absl::OkStatus();
  }
  return SetEncoded(mm, encoding, out);
}

v1::Image ToProtoDepth(const cv::Mat& depth_m) {
  v1::Image out;
  if (!depth_m.empty()) SetRaw(depth_m, v1::IMAGE_ENCODING_FLOAT32, &out);
  return out;
}

absl::StatusOr<cv::Mat> FromProtoDepth(const v1::Image& image, const std::string& field) {
  cv::Mat mm;
  switch (image.encoding()) {
    case v1::IMAGE_ENCODING_FLOAT32:
      return FromRaw(image, CV_32FC1, field);
    case v1::IMAGE_ENCODING_UINT16: {
      ASSIGN_OR_RETURN(mm, FromRaw(image, CV_16UC1, field));
      break;
    }
    case v1::IMAGE_ENCODING_PNG: {
      ASSIGN_OR_RETURN(mm, Decode(image.data(), cv::IMREAD_ANYDEPTH, field));
      RETURN_IF_ERROR(CheckDeclaredSize(image, mm, field));
      if (mm.type() != CV_16UC1) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, ": a PNG depth image must be 16-bit single channel (mm)"));
      }
      break;
    }
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": unsupported depth encoding ",
                       v1::ImageEncoding_Name(image.encoding()), " (FLOAT32, UINT16 or PNG)"));
  }
  // Millimetres to metres, 0 = invalid.
  cv::Mat m(mm.size(), CV_32FC1);
  for (int r = 0; r < mm.rows; ++r) {
    const uint16_t* src = mm.ptr<uint16_t>(r);
    float* dst = m.ptr<float>(r);
    for (int c = 0; c < mm.cols; ++c) {
      dst[c] = src[c] == 0 ? std::numeric_limits<float>::quiet_NaN() : src[c] * 1e-3f;
    }
  }
  return m;
}

v1::Image ToProtoInstanceIds(const cv::Mat& ids) {
  v1::Image out;
  if (!ids.empty()) SetRaw(ids, v1::IMAGE_ENCODING_INT32, &out);
  return out;
}

absl::StatusOr<cv::Mat> FromProtoInstanceIds(const v1::Image& image, const std::string& field) {
  if (image.encoding() != v1::IMAGE_ENCODING_INT32) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": instance ids must be INT32"));
  }
  return FromRaw(image, CV_32SC1, field);
}

v1::Pose ToProtoPose(const Eigen::Isometry3d& X) {
  v1::Pose p;
  p.mutable_position_m()->set_x(X.translation().x());
  p.mutable_position_m()->set_y(X.translation().y());
  p.mutable_position_m()->set_z(X.translation().z());
  const Eigen::Quaterniond q(X.linear());
  p.mutable_orientation()->set_w(q.w());
  p.mutable_orientation()->set_x(q.x());
  p.mutable_orientation()->set_y(q.y());
  p.mutable_orientation()->set_z(q.z());
  return p;
}

absl::StatusOr<Eigen::Isometry3d> FromProtoPose(const v1::Pose& pose, const std::string& field) {
  const auto& t = pose.position_m();
  const auto& o = pose.orientation();
  if (!Finite(t.x()) || !Finite(t.y()) || !Finite(t.z())) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".position_m must be finite"));
  }
  Eigen::Quaterniond q(o.w(), o.x(), o.y(), o.z());
  if (!pose.has_orientation()) q = Eigen::Quaterniond::Identity();
  const double n = q.norm();
  if (!std::isfinite(n) || n < 1e-9) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".orientation must be a finite, non-zero quaternion"));
  }
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = q.normalized().toRotationMatrix();
  X.translation() = Eigen::Vector3d(t.x(), t.y(), t.z());
  return X;
}

v1::CameraInfo ToProtoCamera(const CameraModel& camera) {
  v1::CameraInfo c;
  auto* k = c.mutable_intrinsics();
  k->set_width_px(camera.intrinsics.width_px);
  k->set_height_px(camera.intrinsics.height_px);
  k->set_fx_px(camera.intrinsics.fx_px);
  k->set_fy_px(camera.intrinsics.fy_px);
  k->set_cx_px(camera.intrinsics.cx_px);
  k->set_cy_px(camera.intrinsics.cy_px);
  *c.mutable_x_base_camera() = ToProtoPose(camera.X_BC);
  return c;
}

absl::StatusOr<CameraModel> FromProtoCamera(const v1::CameraInfo& camera,
                                            const std::string& field) {
  if (!camera.has_intrinsics()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".intrinsics is required"));
  }
  CameraModel out;
  const auto& k = camera.intrinsics();
  out.intrinsics = {k.width_px(), k.height_px(), k.fx_px(), k.fy_px(), k.cx_px(), k.cy_px()};
  if (absl::Status s = ValidateIntrinsics(out.intrinsics); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".", s.message()));
  }
  ASSIGN_OR_RETURN(out.X_BC, FromProtoPose(camera.x_base_camera(), field + ".x_base_camera"));
  return out;
}

v1::RleMask ToProtoRle(const cv::Mat& mask) {
  v1::RleMask rle;
  rle.add_size(mask.rows);
  rle.add_size(mask.cols);
  // Column-major runs, starting with a (possibly empty) run of zeros.
  bool current = false;
  int run = 0;
  for (int c = 0; c < mask.cols; ++c) {
    for (int r = 0; r < mask.rows; ++r) {
      const bool on = mask.at<uchar>(r, c) != 0;
      if (on != current) {
        rle.add_counts(run);
        run = 0;
        current = on;
      }
      ++run;
    }
  }
  rle.add_counts(run);
  return rle;
}

absl::StatusOr<cv::Mat> FromProtoRle(const v1::RleMask& rle, const std::string& field) {
  if (rle.size_size() != 2) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".size must be [height, width]"));
  }
  const int h = rle.size(0);
  const int w = rle.size(1);
  RETURN_IF_ERROR(CheckSize(w, h, field));
  cv::Mat mask(h, w, CV_8UC1, cv::Scalar(0));
  int64_t pos = 0;
  const int64_t total = static_cast<int64_t>(h) * w;
  bool on = false;
  for (int count : rle.counts()) {
    if (count < 0 || pos + count > total) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".counts overrun the ", h, "x", w, " mask"));
    }
    if (on) {
      for (int64_t i = pos; i < pos + count; ++i) mask.at<uchar>(i % h, i / h) = 255;
    }
    pos += count;
    on = !on;
  }
  if (pos != total) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".counts cover ", pos, " pixels, expected ", total));
  }
  return mask;
}

v1::Category ToProtoCategory(Category c) { return static_cast<v1::Category>(static_cast<int>(c)); }
Category FromProtoCategory(v1::Category c) {
  const int i = static_cast<int>(c);
  return (i >= 1 && i <= 3) ? static_cast<Category>(i) : Category::kUnknown;
}

v1::Zone ToProtoZone(const Zone& zone) {
  v1::Zone z;
  z.set_name(zone.name);
  z.set_category(ToProtoCategory(zone.category));
  *z.mutable_center_m() = Vec2(zone.center_B.x(), zone.center_B.y());
  *z.mutable_size_m() = Vec2(zone.size_m.x(), zone.size_m.y());
  z.set_yaw_rad(zone.yaw_rad);
  return z;
}

absl::StatusOr<Zone> FromProtoZone(const v1::Zone& zone, const std::string& field) {
  Zone z;
  z.name = zone.name();
  z.category = FromProtoCategory(zone.category());
  if (z.category == Category::kUnknown) z.category = CategoryFromName(z.name);
  z.center_B = {zone.center_m().x(), zone.center_m().y()};
  z.size_m = {zone.size_m().x(), zone.size_m().y()};
  z.yaw_rad = zone.yaw_rad();
  if (!z.center_B.allFinite() || !z.size_m.allFinite() || !std::isfinite(z.yaw_rad)) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": zone values must be finite"));
  }
  if (z.size_m.x() <= 0 || z.size_m.y() <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".size_m must be positive"));
  }
  return z;
}

absl::StatusOr<v1::ObjectDescriptor> ToProtoObject(const ObjectInstance& o) {
  v1::ObjectDescriptor d;
  d.set_id(o.id);
  d.mutable_box()->set_x_px(o.box.x_px);
  d.mutable_box()->set_y_px(o.box.y_px);
  d.mutable_box()->set_width_px(o.box.width_px);
  d.mutable_box()->set_height_px(o.box.height_px);
  if (!o.mask.empty()) *d.mutable_mask() = ToProtoRle(o.mask);
  d.set_area_px(o.area_px);
  *d.mutable_centroid_px() = Vec2(o.centroid_px.x(), o.centroid_px.y());
  d.mutable_centroid_base_m()->set_x(o.p_BCentroid.x());
  d.mutable_centroid_base_m()->set_y(o.p_BCentroid.y());
  d.mutable_centroid_base_m()->set_z(o.p_BCentroid.z());
  d.set_principal_angle_rad(o.principal_angle_rad);
  d.set_length_m(o.length_m);
  d.set_width_m(o.width_m);
  d.set_height_m(o.height_m);
  auto* r = d.mutable_min_area_rect();
  *r->mutable_center_px() = Vec2(o.min_area_rect.center.x, o.min_area_rect.center.y);
  *r->mutable_size_px() = Vec2(o.min_area_rect.size.width, o.min_area_rect.size.height);
  r->set_angle_deg(o.min_area_rect.angle);
  for (const cv::Point& p : o.convex_hull_px) *d.add_convex_hull_px() = Vec2(p.x, p.y);
  for (double w : o.width_profile_m) d.add_width_profile_m(w);
  for (const cv::Vec3b& c : o.dominant_colours_rgb) {
    auto* col = d.add_dominant_colors();
    col->set_r(c[0]);
    col->set_g(c[1]);
    col->set_b(c[2]);
  }
  for (int i = 0; i < kNumObjectClasses; ++i) {
    if (o.class_scores[i] <= 0.0) continue;
    auto* s = d.add_class_scores();
    s->set_label(ObjectClassName(static_cast<ObjectClass>(i + 1)));
    s->set_score(o.class_scores[i]);
  }
  d.set_label(ObjectClassName(o.best_class));
  d.set_label_score(o.best_score);
  d.set_category(ToProtoCategory(CategoryOf(o.best_class)));
  return d;
}

absl::StatusOr<ObjectInstance> FromProtoObject(const v1::ObjectDescriptor& d, int width_px,
                                               int height_px, const std::string& field) {
  ObjectInstance o;
  o.id = d.id();
  if (o.id <= 0) return absl::InvalidArgumentError(absl::StrCat(field, ".id must be > 0"));
  o.box = {d.box().x_px(), d.box().y_px(), d.box().width_px(), d.box().height_px()};
  if (d.has_mask()) {
    ASSIGN_OR_RETURN(o.mask, FromProtoRle(d.mask(), field + ".mask"));
    if (width_px > 0 && (o.mask.cols != width_px || o.mask.rows != height_px)) {
      return absl::InvalidArgumentError(absl::StrCat(field, ".mask is ", o.mask.cols, "x",
                                                     o.mask.rows, ", the frame is ", width_px,
                                                     "x", height_px));
    }
  }
  o.area_px = d.area_px();
  o.centroid_px = {d.centroid_px().x(), d.centroid_px().y()};
  o.p_BCentroid = {d.centroid_base_m().x(), d.centroid_base_m().y(), d.centroid_base_m().z()};
  o.principal_angle_rad = d.principal_angle_rad();
  o.length_m = d.length_m();
  o.width_m = d.width_m();
  o.height_m = d.height_m();
  const auto& r = d.min_area_rect();
  o.min_area_rect = cv::RotatedRect(
      cv::Point2f(static_cast<float>(r.center_px().x()), static_cast<float>(r.center_px().y())),
      cv::Size2f(static_cast<float>(r.size_px().x()), static_cast<float>(r.size_px().y())),
      static_cast<float>(r.angle_deg()));
  for (const auto& p : d.convex_hull_px()) {
    o.convex_hull_px.emplace_back(static_cast<int>(std::lround(p.x())),
                                  static_cast<int>(std::lround(p.y())));
  }
  o.width_profile_m.assign(d.width_profile_m().begin(), d.width_profile_m().end());
  for (const auto& c : d.dominant_colors()) {
    o.dominant_colours_rgb.emplace_back(static_cast<uchar>(c.r()), static_cast<uchar>(c.g()),
                                        static_cast<uchar>(c.b()));
  }
  for (const auto& s : d.class_scores()) {
    const ObjectClass c = ObjectClassFromName(s.label());
    if (c != ObjectClass::kUnknown) o.class_scores[static_cast<int>(c) - 1] = s.score();
  }
  o.best_class = ObjectClassFromName(d.label());
  o.best_score = d.label_score();
  if (!o.centroid_px.allFinite() || !o.p_BCentroid.allFinite() ||
      !std::isfinite(o.principal_angle_rad)) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": descriptor values must be finite"));
  }
  return o;
}

absl::Status SetProtoFrame(const cv::Mat& rgb, const cv::Mat& depth_m, const CameraModel& camera,
                           const FrameEncoding& encoding, v1::Frame* out) {
  if (rgb.type() == CV_8UC1 && !rgb.empty()) {
    // Grey frames travel as MONO8 (raw) or PNG; there is no grey JPEG consumer.
    ASSIGN_OR_RETURN(*out->mutable_rgb(),
                     ToProtoImage(rgb, /*raw=*/encoding.rgb == v1::IMAGE_ENCODING_RGB8));
  } else {
    RETURN_IF_ERROR(SetProtoColorImage(rgb, encoding.rgb, out->mutable_rgb()));
  }
  if (!depth_m.empty()) {
    RETURN_IF_ERROR(SetProtoDepth(depth_m, encoding.depth, out->mutable_depth()));
  } else {
    out->clear_depth();
  }
  *out->mutable_camera() = ToProtoCamera(camera);
  return absl::OkStatus();
}

absl::StatusOr<v1::Frame> ToProtoFrame(const cv::Mat& rgb, const cv::Mat& depth_m,
                                       const CameraModel& camera, const FrameEncoding& encoding) {
  v1::Frame f;
  RETURN_IF_ERROR(SetProtoFrame(rgb, depth_m, camera, encoding, &f));
  return f;
}

absl::StatusOr<Scene> FromProtoFrame(const v1::Frame& frame, const std::string& field,
                                     bool borrow_raw) {
  Scene s;
  if (!frame.has_rgb() || frame.rgb().data().empty()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".rgb is required"));
  }
  if (borrow_raw && frame.rgb().encoding() == v1::IMAGE_ENCODING_RGB8) {
    ASSIGN_OR_RETURN(s.rgb, FromRaw(frame.rgb(), CV_8UC3, field + ".rgb", /*borrow=*/true));
  } else {
    ASSIGN_OR_RETURN(s.rgb, FromProtoColorImage(frame.rgb(), field + ".rgb"));
  }
  if (frame.has_depth() && !frame.depth().data().empty()) {
    if (borrow_raw && frame.depth().encoding() == v1::IMAGE_ENCODING_FLOAT32) {
      ASSIGN_OR_RETURN(s.depth,
                       FromRaw(frame.depth(), CV_32FC1, field + ".depth", /*borrow=*/true));
    } else {
      ASSIGN_OR_RETURN(s.depth, FromProtoDepth(frame.depth(), field + ".depth"));
    }
    if (s.depth.size() != s.rgb.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          field, ".depth is ", s.depth.cols, "x", s.depth.rows, " but ", field, ".rgb is ",
          s.rgb.cols, "x", s.rgb.rows));
    }
  }
  if (!frame.has_camera()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".camera is required"));
  }
  ASSIGN_OR_RETURN(s.camera, FromProtoCamera(frame.camera(), field + ".camera"));
  if (s.camera.intrinsics.width_px != s.rgb.cols || s.camera.intrinsics.height_px != s.rgb.rows) {
    return absl::InvalidArgumentError(absl::StrCat(
        field, ".camera.intrinsics size ", s.camera.intrinsics.width_px, "x",
        s.camera.intrinsics.height_px, " does not match ", field, ".rgb ", s.rgb.cols, "x",
        s.rgb.rows));
  }
  return s;
}

absl::StatusOr<v1::Scene> ToProtoScene(const Scene& scene, const FrameEncoding& encoding,
                                       bool include_frame) {
  v1::Scene out;
  if (include_frame && !scene.rgb.empty()) {
    RETURN_IF_ERROR(
        SetProtoFrame(scene.rgb, scene.depth, scene.camera, encoding, out.mutable_frame()));
  }
  for (const ObjectInstance& o : scene.objects) {
    ASSIGN_OR_RETURN(*out.add_objects(), ToProtoObject(o));
  }
  for (const Zone& z : scene.zones) *out.add_zones() = ToProtoZone(z);
  for (float f : scene.global_descriptor) out.add_global_descriptor(f);
  out.set_summary(scene.summary);
  return out;
}

absl::StatusOr<Scene> FromProtoScene(const v1::Scene& scene, const std::string& field,
                                     bool borrow_raw) {
  ASSIGN_OR_RETURN(Scene s, FromProtoFrame(scene.frame(), field + ".frame", borrow_raw));
  for (int i = 0; i < scene.objects_size(); ++i) {
    ASSIGN_OR_RETURN(ObjectInstance o,
                     FromProtoObject(scene.objects(i), s.rgb.cols, s.rgb.rows,
                                     absl::StrCat(field, ".objects[", i, "]")));
    s.objects.push_back(std::move(o));
  }
  for (int i = 0; i < scene.zones_size(); ++i) {
    ASSIGN_OR_RETURN(Zone z, FromProtoZone(scene.zones(i), absl::StrCat(field, ".zones[", i, "]")));
    s.zones.push_back(std::move(z));
  }
  s.global_descriptor.assign(scene.global_descriptor().begin(), scene.global_descriptor().end());
  s.summary = scene.summary();
  return s;
}

namespace {
v1::ImageGrasp ToProtoGrasp(const ImageGrasp& g) {
  v1::ImageGrasp out;
  out.mutable_p1()->set_u_px(g.p1_px.x());
  out.mutable_p1()->set_v_px(g.p1_px.y());
  out.mutable_p2()->set_u_px(g.p2_px.x());
  out.mutable_p2()->set_v_px(g.p2_px.y());
  return out;
}
ImageGrasp FromProtoGrasp(const v1::ImageGrasp& g) {
  ImageGrasp out;
  out.p1_px = {g.p1().u_px(), g.p1().v_px()};
  out.p2_px = {g.p2().u_px(), g.p2().v_px()};
  return out;
}
}  // namespace

v1::GraspDecision ToProtoDecision(const GraspDecision& d) {
  v1::GraspDecision out;
  out.set_target_id(d.target_id);
  out.set_target_label(ObjectClassName(d.target_class));
  *out.mutable_grasp() = ToProtoGrasp(d.grasp);
  out.mutable_center()->set_u_px(d.grasp.center_px().x());
  out.mutable_center()->set_v_px(d.grasp.center_px().y());
  out.set_angle_rad(d.grasp.angle_rad());
  out.set_width_m(d.width_m);
  out.set_category(ToProtoCategory(d.category));
  out.set_zone(d.zone);
  out.set_energy(d.energy);
  out.set_score(d.score);
  out.set_rationale(d.rationale);
  out.set_source(static_cast<v1::DecisionSource>(static_cast<int>(d.source)));
  for (const ImageGrasp& g : d.alternatives) *out.add_alternatives() = ToProtoGrasp(g);
  return out;
}

absl::StatusOr<GraspDecision> FromProtoDecision(const v1::GraspDecision& d,
                                                const std::string& field) {
  GraspDecision out;
  out.target_id = d.target_id();
  out.target_class = ObjectClassFromName(d.target_label());
  out.grasp = FromProtoGrasp(d.grasp());
  if (!out.grasp.p1_px.allFinite() || !out.grasp.p2_px.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".grasp points must be finite"));
  }
  if (out.grasp.width_px() <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".grasp: p1 and p2 must differ (zero width)"));
  }
  out.width_m = d.width_m();
  if (!std::isfinite(out.width_m) || out.width_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".width_m must be finite and >= 0"));
  }
  out.category = FromProtoCategory(d.category());
  out.zone = d.zone();
  out.energy = d.energy();
  out.score = d.score();
  out.rationale = d.rationale();
  const int src = static_cast<int>(d.source());
  out.source = (src >= 0 && src <= 3) ? static_cast<DecisionSource>(src)
                                      : DecisionSource::kUnspecified;
  for (const auto& g : d.alternatives()) out.alternatives.push_back(FromProtoGrasp(g));
  return out;
}

v1::Judgement ToProtoJudgement(const Judgement& j) {
  v1::Judgement out;
  out.set_verdict(static_cast<v1::Verdict>(static_cast<int>(j.verdict)));
  out.set_rationale(j.rationale);
  auto* c = out.mutable_correction();
  *c->mutable_shift_px() = Vec2(j.correction.shift_px.x(), j.correction.shift_px.y());
  *c->mutable_shift_m() = Vec2(j.correction.shift_m.x(), j.correction.shift_m.y());
  c->set_rotate_rad(j.correction.rotate_rad);
  c->set_width_change_m(j.correction.width_change_m);
  out.set_placed_in_correct_zone(j.placed_in_correct_zone);
  out.set_placement_iou(j.placement_iou);
  out.set_execution_outcome(
      static_cast<v1::ExecutionOutcome>(static_cast<int>(j.execution_outcome)));
  return out;
}

absl::StatusOr<Judgement> FromProtoJudgement(const v1::Judgement& j, const std::string& field) {
  const int v = static_cast<int>(j.verdict());
  if (v < 0 || v > 3) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".verdict: unknown verdict ", v));
  }
  const v1::GraspCorrection& c = j.correction();
  for (const auto& [value, name] :
       {std::pair{c.shift_px().x(), "shift_px.x"}, std::pair{c.shift_px().y(), "shift_px.y"},
        std::pair{c.shift_m().x(), "shift_m.x"}, std::pair{c.shift_m().y(), "shift_m.y"},
        std::pair{c.rotate_rad(), "rotate_rad"}, std::pair{c.width_change_m(), "width_change_m"}}) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".correction.", name, " is not finite"));
    }
  }
  if (!(j.placement_iou() >= 0.0 && j.placement_iou() <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".placement_iou must be in [0, 1], got ", j.placement_iou()));
  }
  Judgement out;
  out.verdict = static_cast<Verdict>(v);
  out.rationale = j.rationale();
  out.correction.shift_px = {c.shift_px().x(), c.shift_px().y()};
  out.correction.shift_m = {c.shift_m().x(), c.shift_m().y()};
  out.correction.rotate_rad = c.rotate_rad();
  out.correction.width_change_m = c.width_change_m();
  out.placed_in_correct_zone = j.placed_in_correct_zone();
  out.placement_iou = j.placement_iou();
  out.execution_outcome = ExecutionOutcomeFromInt(static_cast<int>(j.execution_outcome()));
  return out;
}

absl::StatusOr<robot::JointVector> FromProtoJoints(
    const google::protobuf::RepeatedField<double>& q, const std::string& field) {
  if (q.size() != robot::kNumArmJoints) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must have ", robot::kNumArmJoints, " values, got ", q.size()));
  }
  robot::JointVector out;
  for (int i = 0; i < robot::kNumArmJoints; ++i) {
    if (!std::isfinite(q[i])) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", i, "] is not finite"));
    }
    out[i] = q[i];
  }
  return out;
}

void ToProtoJoints(const robot::JointVector& q, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  for (int i = 0; i < robot::kNumArmJoints; ++i) out->Add(q[i]);
}

}  // namespace clasp
