// The annotated before/after images of a stored attempt (masks, jaws, pads, verdict text).

#include "services/coordinator/artifacts.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <tuple>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "nlohmann/json.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace clasp::coordinator {

namespace {

// Colours, RGB order.
const cv::Scalar kMaskBefore(40, 220, 60);
const cv::Scalar kMaskAfter(40, 200, 230);
const cv::Scalar kJaw(255, 220, 0);
const cv::Scalar kPad(255, 255, 255);
const cv::Scalar kP1(255, 40, 40);
const cv::Scalar kP2(40, 90, 255);
const cv::Scalar kText(255, 255, 255);
const cv::Scalar kGood(60, 220, 60);
const cv::Scalar kWarn(255, 170, 0);
const cv::Scalar kBad(255, 60, 60);

// Sizes grow with the image so that 128 px and 1024 px frames both stay legible.
struct Scale {
  explicit Scale(const cv::Mat& image)
      : unit(std::max(1.0, std::min(image.cols, image.rows) / 256.0)),
        font(std::clamp(0.23 * unit, 0.33, 0.9)),
        thickness(std::max(1, static_cast<int>(std::lround(unit)))),
        text_thickness(font >= 0.8 ? 2 : 1),
        line_px(static_cast<int>(std::lround(44 * font))) {}
  double unit;
  double font;
  int thickness;  // lines and contours
  int text_thickness;
  int line_px;
};

// Hershey fonts draw ASCII only.
std::string Printable(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (unsigned char c : s) out.push_back(c >= 32 && c < 127 ? static_cast<char>(c) : '?');
  return out;
}

void TintMask(cv::Mat& image, const cv::Mat& mask, const cv::Scalar& colour, int thickness) {
  if (mask.empty() || mask.size() != image.size()) return;
  cv::Mat binary = mask > 127;
  cv::Mat tinted(image.size(), image.type(), colour);
  cv::Mat blended;
  cv::addWeighted(image, 0.55, tinted, 0.45, 0.0, blended);
  blended.copyTo(image, binary);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(binary, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  cv::drawContours(image, contours, -1, colour, thickness, cv::LINE_AA);
}

// A dark translucent band across the image from row y0 to y1.
void Band(cv::Mat& image, int y0, int y1) {
  y0 = std::clamp(y0, 0, image.rows);
  y1 = std::clamp(y1, 0, image.rows);
  if (y1 <= y0) return;
  cv::Mat roi = image.rowRange(y0, y1);
  cv::Mat dark(roi.size(), roi.type(), cv::Scalar(0, 0, 0));
  cv::addWeighted(roi, 0.35, dark, 0.65, 0.0, roi);
}

// Greedy word wrap to `width_px`; at most `max_lines`, the last one ending in "..." if cut.
std::vector<std::string> Wrap(const std::string& text, int width_px, double font, int thickness,
                              int max_lines) {
  std::vector<std::string> lines;
  std::string line;
  const auto fits = [&](const std::string& s) {
    int base = 0;
    return cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, font, thickness, &base).width <= width_px;
  };
  bool cut = false;
  for (absl::string_view word : absl::StrSplit(text, ' ', absl::SkipEmpty())) {
    std::string candidate = line.empty() ? std::string(word) : absl::StrCat(line, " ", word);
    if (fits(candidate) || line.empty()) {
      line = std::move(candidate);
      continue;
    }
    lines.push_back(line);
    line = std::string(word);
    if (static_cast<int>(lines.size()) == max_lines) {
      cut = true;
      break;
    }
  }
  if (!cut && !line.empty()) lines.push_back(line);
  if (static_cast<int>(lines.size()) > max_lines) {
    lines.resize(max_lines);
    cut = true;
  }
  if (cut && !lines.empty()) {
    std::string& last = lines.back();
    while (!last.empty() && !fits(last + "...")) last.pop_back();
    last += "...";
  }
  return lines;
}

void Text(cv::Mat& image, const std::string& s, cv::Point origin, const Scale& sc,
          const cv::Scalar& colour) {
  cv::putText(image, Printable(s), origin, cv::FONT_HERSHEY_SIMPLEX, sc.font, colour,
              sc.text_thickness, cv::LINE_AA);
}

cv::Point Px(const Eigen::Vector2d& p) {
  return {static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y()))};
}

}  // namespace

cv::Mat AnnotateBefore(const StoredAttempt& a) {
  if (a.before_rgb.empty()) return {};
  cv::Mat image = a.before_rgb.clone();
  const Scale sc(image);
  TintMask(image, a.before_mask, kMaskBefore, sc.thickness);

  // The jaw line through both contacts, and each jaw pad across it.
  const Eigen::Vector2d d = a.p2_px - a.p1_px;
  const Eigen::Vector2d along =
      d.norm() > 1e-9 ? Eigen::Vector2d(d / d.norm())
                      : Eigen::Vector2d(std::cos(a.jaw_angle_rad), std::sin(a.jaw_angle_rad));
  const Eigen::Vector2d across(-along.y(), along.x());
  const double pad_half_px = 6.0 * sc.unit;
  const double overshoot_px = 8.0 * sc.unit;  // the open jaws reach past the contacts
  cv::line(image, Px(a.p1_px - overshoot_px * along), Px(a.p2_px + overshoot_px * along), kJaw,
           sc.thickness, cv::LINE_AA);
  for (const Eigen::Vector2d& p : {a.p1_px, a.p2_px}) {
    cv::line(image, Px(p - pad_half_px * across), Px(p + pad_half_px * across), kPad,
             sc.thickness + 1, cv::LINE_AA);
  }
  const int r = static_cast<int>(std::lround(3.0 * sc.unit));
  cv::circle(image, Px(a.p1_px), r, kP1, cv::FILLED, cv::LINE_AA);
  cv::circle(image, Px(a.p2_px), r, kP2, cv::FILLED, cv::LINE_AA);
  // Labels beside the pads, centred on the line across the jaw, clear of the pad and the dot.
  int base = 0;
  const cv::Size label =
      cv::getTextSize("p1", cv::FONT_HERSHEY_SIMPLEX, sc.font, sc.text_thickness, &base);
  const double reach = pad_half_px + 3.0 * sc.unit +
                       0.5 * std::hypot(label.width * across.x(), label.height * across.y());
  for (const auto& [p, name, colour] :
       {std::tuple{a.p1_px, "p1", kP1}, std::tuple{a.p2_px, "p2", kP2}}) {
    const Eigen::Vector2d c = p + reach * across;
    Text(
        image, name,
        {static_cast<int>(c.x() - label.width / 2.0), static_cast<int>(c.y() + label.height / 2.0)},
        sc, colour);
  }

  // Caption: which attempt, and the decision.
  const std::string line1 = absl::StrFormat(
      "object %d attempt %d: %s -> %s%s", a.object_index, a.attempt,
      ObjectClassName(a.target_class), a.zone.empty() ? "no zone" : a.zone,
      a.reason_only ? absl::StrFormat(" (re-reasoned, memory %d)", a.memory_size) : "");
  const std::string line2 = absl::StrFormat(
      "jaw %.1f deg, width %.1f mm, p1 (%.0f,%.0f) p2 (%.0f,%.0f)", a.jaw_angle_rad * 180 / M_PI,
      a.width_m * 1e3, a.p1_px.x(), a.p1_px.y(), a.p2_px.x(), a.p2_px.y());
  std::vector<std::pair<std::string, cv::Scalar>> caption;
  for (const std::string& l : Wrap(line1, image.cols - 8, sc.font, sc.text_thickness, 2)) {
    caption.emplace_back(l, kText);
  }
  for (const std::string& l : Wrap(line2, image.cols - 8, sc.font, sc.text_thickness, 2)) {
    caption.emplace_back(l, kJaw);
  }
  Band(image, 0, static_cast<int>(caption.size()) * sc.line_px + sc.line_px / 2);
  for (size_t i = 0; i < caption.size(); ++i) {
    Text(image, caption[i].first, {4, static_cast<int>(i + 1) * sc.line_px}, sc, caption[i].second);
  }
  return image;
}

cv::Mat AnnotateAfter(const StoredAttempt& a) {
  if (a.after_rgb.empty()) return {};
  cv::Mat image = a.after_rgb.clone();
  const Scale sc(image);
  if (a.target_seen) TintMask(image, a.after_mask, kMaskAfter, sc.thickness);

  // The outcome: PlacementOK first (then no judgement is needed), else the verdict.
  std::string outcome;
  cv::Scalar colour = kWarn;
  if (a.placement_ok) {
    outcome = absl::StrCat("PLACED in ", a.zone.empty() ? "the zone" : a.zone);
    colour = kGood;
  } else if (!a.target_seen) {
    outcome = "TARGET NOT SEEN after the attempt";
    colour = kBad;
  } else if (a.judged) {
    outcome = absl::StrCat("verdict ", VerdictName(a.verdict));
    colour = a.verdict == Verdict::kSuccess         ? kGood
             : a.verdict == Verdict::kObjectRemoved ? kBad
                                                    : kWarn;
  } else {
    outcome = "not placed, not judged";
  }
  outcome = absl::StrFormat("object %d attempt %d: %s (finger opening %.1f mm)", a.object_index,
                            a.attempt, outcome, a.final_finger_opening_m * 1e3);
  const std::vector<std::string> heading =
      Wrap(outcome, image.cols - 8, sc.font, sc.text_thickness, 2);
  const std::vector<std::string> lines =
      a.judged && !a.verdict_rationale.empty()
          ? Wrap(Printable(a.verdict_rationale), image.cols - 8, sc.font, sc.text_thickness,
                 std::clamp(image.rows / 3 / sc.line_px - 1, 2, 8))
          : std::vector<std::string>{};
  const int band_h = static_cast<int>(heading.size() + lines.size()) * sc.line_px + sc.line_px / 2;
  const int y0 = image.rows - band_h;
  Band(image, y0, image.rows);
  int row = 1;
  for (const std::string& l : heading) Text(image, l, {4, y0 + row++ * sc.line_px}, sc, colour);
  for (const std::string& l : lines) Text(image, l, {4, y0 + row++ * sc.line_px}, sc, kText);
  return image;
}

}  // namespace clasp::coordinator
