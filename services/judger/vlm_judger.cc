#include "services/judger/vlm_judger.h"

#include <algorithm>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "nlohmann/json.hpp"
#include "services/common/vlm/chat_client.h"
#include "services/common/vlm/image_data_url.h"
#include "services/common/vlm/markdown_fence.h"

namespace clasp::judger {
namespace {

absl::StatusOr<double> OptionalNumber(const nlohmann::json& j, const char* key) {
  const auto it = j.find(key);
  if (it == j.end()) return 0.0;
  if (!it->is_number() || !std::isfinite(it->get<double>())) {
    return absl::InvalidArgumentError(absl::StrCat("field \"", key, "\" must be a finite number"));
  }
  return it->get<double>();
}

constexpr char kSystemPrompt[] =
    "You judge a robot grasp attempt from two top-down images of a table: BEFORE and AFTER the "
    "attempt. Reply with exactly one JSON object: {\"verdict\": \"SUCCESS\" (the target lies in "
    "its correct zone) | \"ADJUSTMENT_NEEDED\" (still on the table, moved or not, or in a wrong "
    "zone) | \"OBJECT_REMOVED\" (not visible anywhere on the table), \"rationale\": string citing "
    "measured evidence, \"shift_px\": [du, dv] (move the next grasp centre toward the centre of "
    "mass, pixels of BEFORE), \"rotate_rad\": number, \"width_change_m\": number}. The "
    "\"execution outcome\" line is what the arm itself felt (finger gap, squeeze, stall): a slip "
    "or a blocked release is never a success of the motion, whatever the images suggest about "
    "where the object lies.";

}  // namespace

absl::StatusOr<Judgement> VerdictFromJson(const std::string& reply) {
  const std::string text(vlm::StripMarkdownFence(reply));
  if (text.empty()) return absl::InvalidArgumentError("reply is empty: expected a JSON object");
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    return absl::InvalidArgumentError("reply is not a JSON object");
  }
  Judgement out;
  const auto v = j.find("verdict");
  if (v == j.end()) return absl::InvalidArgumentError("field \"verdict\" is missing");
  const std::string name = v->is_string() ? v->get<std::string>() : "";
  if (name == "SUCCESS") {
    out.verdict = Verdict::kSuccess;
  } else if (name == "ADJUSTMENT_NEEDED") {
    out.verdict = Verdict::kAdjustmentNeeded;
  } else if (name == "OBJECT_REMOVED") {
    out.verdict = Verdict::kObjectRemoved;
  } else {
    return absl::InvalidArgumentError(
        "field \"verdict\" must be SUCCESS, ADJUSTMENT_NEEDED or OBJECT_REMOVED");
  }
  const auto r = j.find("rationale");
  if (r == j.end() || !r->is_string()) {
    return absl::InvalidArgumentError("field \"rationale\" must be a string");
  }
  out.rationale = r->get<std::string>();
  if (const auto s = j.find("shift_px"); s != j.end()) {
    if (!s->is_array() || s->size() != 2 || !(*s)[0].is_number() || !(*s)[1].is_number()) {
      return absl::InvalidArgumentError("field \"shift_px\" must be [du, dv]");
    }
    out.correction.shift_px = Eigen::Vector2d((*s)[0].get<double>(), (*s)[1].get<double>());
    if (!out.correction.shift_px.allFinite()) {
      return absl::InvalidArgumentError("field \"shift_px\" must be finite");
    }
  }
  auto rot = OptionalNumber(j, "rotate_rad");
  if (!rot.ok()) return rot.status();
  out.correction.rotate_rad = *rot;
  auto dw = OptionalNumber(j, "width_change_m");
  if (!dw.ok()) return dw.status();
  out.correction.width_change_m = *dw;
  return out;
}

absl::StatusOr<Judgement> JudgeWithVlm(const JudgeInput& input, const JudgerConfig& config,
                                       const vlm::ChatClient& client,
                                       const vlm::ChatCallOptions& options) {
  JudgeEvidence ev;
  absl::StatusOr<Judgement> analytic = Judge(input, config, &ev);
  if (!analytic.ok()) return analytic;
  auto fallback = [&](const std::string& why) {
    Judgement j = *analytic;
    j.rationale = absl::StrCat("VLM judge fallback (", why, "); ", j.rationale);
    return j;
  };
  if (input.before->rgb.empty() || input.after->rgb.empty()) {
    return fallback("no images to show the VLM");
  }
  const ImageGrasp& g = input.decision.grasp;
  const std::string text = absl::StrFormat(
      "Target: id %d (%s), destination zone \"%s\". Executed grasp p1=(%.1f, %.1f) "
      "p2=(%.1f, %.1f) px, width %.3f m; final finger opening %.3f m. Geometric evidence: %s "
      "(displacement %.3f m, rotation %.2f rad, zone coverage %.2f).\n%s\nImages: BEFORE, then "
      "AFTER.",
      input.decision.target_id, ObjectClassName(input.decision.target_class), input.decision.zone,
      g.p1_px.x(), g.p1_px.y(), g.p2_px.x(), g.p2_px.y(), input.decision.width_m,
      input.final_opening_m, analytic->rationale, ev.displacement_m.norm(), ev.rotation_rad,
      ev.zone_coverage,
      input.execution_outcome == ExecutionOutcome::kUnspecified
          ? std::string("execution outcome: not reported")
          : ExecutionOutcomeLine(input));
  nlohmann::json content = nlohmann::json::array();
  content.push_back({{"type", "text"}, {"text", text}});
  content.push_back(
      {{"type", "image_url"}, {"image_url", {{"url", vlm::PngDataUrl(input.before->rgb)}}}});
  content.push_back(
      {{"type", "image_url"}, {"image_url", {{"url", vlm::PngDataUrl(input.after->rgb)}}}});
  nlohmann::json messages = nlohmann::json::array();
  messages.push_back({{"role", "system"}, {"content", kSystemPrompt}});
  messages.push_back({{"role", "user"}, {"content", content}});

  absl::StatusOr<std::string> reply = client.Complete(messages, options);
  if (!reply.ok()) {
    const absl::StatusCode code = reply.status().code();
    if (code == absl::StatusCode::kDeadlineExceeded || code == absl::StatusCode::kCancelled) {
      return reply.status();
    }
    return fallback(std::string(reply.status().message()));
  }
  absl::StatusOr<Judgement> verdict = VerdictFromJson(*reply);
  if (!verdict.ok()) return fallback(std::string(verdict.status().message()));
  // Geometry stays measured; the correction is bounded like the analytic one.
  verdict->execution_outcome = input.execution_outcome;
  verdict->placed_in_correct_zone = analytic->placed_in_correct_zone;
  verdict->placement_iou = analytic->placement_iou;
  GraspCorrection& c = verdict->correction;
  // Shift bounded in metres on the plane of the target's top, measured in the before image.
  double height_m = 0.0;
  for (const ObjectInstance& o : input.before->objects) {
    if (o.id == input.decision.target_id) height_m = o.height_m;
  }
  const Eigen::Vector2d centre = g.center_px();
  const auto base_shift = [&](const Eigen::Vector2d& shift_px) -> Eigen::Vector2d {
    const auto a0 = PixelRayToBasePlane(input.before->camera, centre, height_m);
    const auto a1 = PixelRayToBasePlane(input.before->camera, centre + shift_px, height_m);
    if (!a0 || !a1) return Eigen::Vector2d::Zero();
    return (*a1 - *a0).head<2>();
  };
  c.shift_m = base_shift(c.shift_px);
  if (c.shift_m.norm() > config.max_shift_m) {
    c.shift_px *= config.max_shift_m / c.shift_m.norm();
    c.shift_m = base_shift(c.shift_px);
  }
  c.rotate_rad = std::clamp(c.rotate_rad, -config.max_rotate_rad, config.max_rotate_rad);
  c.width_change_m = std::clamp(c.width_change_m, -config.widen_step_m, config.widen_step_m);
  return verdict;
}

}  // namespace clasp::judger
