#include "services/reasoner/decision_json.h"

#include <cmath>
#include <numbers>
#include <regex>

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "services/common/status_macros.h"
#include "services/common/vlm/markdown_fence.h"

namespace clasp::reasoner {
namespace {

using Json = nlohmann::ordered_json;

// Consistency tolerances between the redundant fields and the contacts.
constexpr double kCenterTolPx = 2.0;
constexpr double kAngleTolRad = 5.0 * std::numbers::pi / 180.0;

Json Number(double x) { return std::isfinite(x) ? Json(x) : Json(nullptr); }

Json Point(const Eigen::Vector2d& p) { return Json::array({Number(p.x()), Number(p.y())}); }

absl::Status FieldError(absl::string_view field, absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat("field \"", field, "\" ", what));
}

absl::StatusOr<const Json*> Require(const Json& obj, const char* field, absl::string_view path) {
  auto it = obj.find(field);
  if (it == obj.end()) return FieldError(absl::StrCat(path, field), "is missing");
  return &*it;
}

absl::StatusOr<double> ReadNumber(const Json& v, absl::string_view field) {
  if (v.is_null()) return FieldError(field, "is null (NaN or infinity are not allowed)");
  if (!v.is_number())
    return FieldError(field, absl::StrCat("must be a number, got ", v.type_name()));
  const double x = v.get<double>();
  if (!std::isfinite(x)) return FieldError(field, "must be finite");
  return x;
}

absl::StatusOr<Eigen::Vector2d> ReadPoint(const Json& v, absl::string_view field) {
  if (!v.is_array() || v.size() != 2) {
    return FieldError(field, "must be an array [u, v] of two numbers");
  }
  ASSIGN_OR_RETURN(const double u, ReadNumber(v[0], absl::StrCat(field, "[0]")));
  ASSIGN_OR_RETURN(const double w, ReadNumber(v[1], absl::StrCat(field, "[1]")));
  return Eigen::Vector2d(u, w);
}

absl::StatusOr<std::string> ReadString(const Json& v, absl::string_view field) {
  if (!v.is_string())
    return FieldError(field, absl::StrCat("must be a string, got ", v.type_name()));
  return v.get<std::string>();
}

absl::StatusOr<ImageGrasp> ReadGrasp(const Json& obj, absl::string_view path) {
  if (!obj.is_object()) return FieldError(path, "must be an object");
  ImageGrasp g;
  ASSIGN_OR_RETURN(const Json* p1, Require(obj, "p1_px", path));
  ASSIGN_OR_RETURN(g.p1_px, ReadPoint(*p1, absl::StrCat(path, "p1_px")));
  ASSIGN_OR_RETURN(const Json* p2, Require(obj, "p2_px", path));
  ASSIGN_OR_RETURN(g.p2_px, ReadPoint(*p2, absl::StrCat(path, "p2_px")));
  return g;
}

double AngleDiff(double a, double b) {
  // Difference of two undirected angles, in [0, pi/2].
  double d = std::fmod(std::abs(a - b), std::numbers::pi);
  return std::min(d, std::numbers::pi - d);
}

// Names the field holding a literal NaN/Infinity so the rejection message is useful: the JSON
// grammar has no such tokens, so the parser alone can only report a byte offset.
std::string FieldWithNonFinite(const std::string& text) {
  static const std::regex kRe(
      R"re("([A-Za-z_0-9]+)"\s*:\s*\[?\s*(?:[-+0-9.eE]+\s*,\s*)?[-+]?(NaN|nan|Infinity|inf|Inf|[0-9.]+[eE]\+?[0-9]{3,}))re");
  std::smatch m;
  if (std::regex_search(text, m, kRe)) return m[1].str();
  return "";
}

}  // namespace

const char* DecisionSourceName(DecisionSource source) {
  switch (source) {
    case DecisionSource::kAnalytic:
      return "analytic";
    case DecisionSource::kVlm:
      return "vlm";
    case DecisionSource::kVlmFallbackAnalytic:
      return "vlm_fallback_analytic";
    case DecisionSource::kUnspecified:
      break;
  }
  return "unspecified";
}

DecisionSource DecisionSourceFromName(absl::string_view name) {
  if (name == "analytic") return DecisionSource::kAnalytic;
  if (name == "vlm") return DecisionSource::kVlm;
  if (name == "vlm_fallback_analytic") return DecisionSource::kVlmFallbackAnalytic;
  return DecisionSource::kUnspecified;
}

std::string DecisionToJson(const GraspDecision& d) {
  Json j;
  j["target_id"] = d.target_id;
  j["target_class"] = ObjectClassName(d.target_class);
  j["center_px"] = Point(d.grasp.center_px());
  j["angle_rad"] = Number(d.grasp.angle_rad());
  j["width_m"] = Number(d.width_m);
  j["p1_px"] = Point(d.grasp.p1_px);
  j["p2_px"] = Point(d.grasp.p2_px);
  j["category"] = CategoryName(d.category);
  j["zone"] = d.zone;
  j["score"] = Number(d.score);
  j["energy"] = Number(d.energy);
  j["rationale"] = d.rationale;
  j["source"] = DecisionSourceName(d.source);
  Json alts = Json::array();
  for (const ImageGrasp& g : d.alternatives) {
    Json a;
    a["p1_px"] = Point(g.p1_px);
    a["p2_px"] = Point(g.p2_px);
    alts.push_back(std::move(a));
  }
  j["alternatives"] = std::move(alts);
  return j.dump();
}

absl::StatusOr<GraspDecision> DecisionFromJson(absl::string_view reply) {
  const std::string text(vlm::StripMarkdownFence(reply));
  if (text.empty()) return absl::InvalidArgumentError("reply is empty: expected a JSON object");
  Json j = Json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) {
    const std::string field = FieldWithNonFinite(text);
    if (!field.empty())
      return FieldError(field, "is NaN, infinite or out of range (not valid JSON)");
    return absl::InvalidArgumentError("reply is not valid JSON");
  }
  if (!j.is_object()) return absl::InvalidArgumentError("reply must be a JSON object");

  GraspDecision d;
  ASSIGN_OR_RETURN(const Json* id, Require(j, "target_id", ""));
  if (!id->is_number_integer()) return FieldError("target_id", "must be an integer");
  d.target_id = id->get<int>();

  if (auto it = j.find("target_class"); it != j.end()) {
    ASSIGN_OR_RETURN(const std::string name, ReadString(*it, "target_class"));
    d.target_class = ObjectClassFromName(name);
    if (d.target_class == ObjectClass::kUnknown && name != "unknown") {
      return FieldError("target_class", absl::StrCat("is not a known class: \"", name, "\""));
    }
  }

  ASSIGN_OR_RETURN(d.grasp, ReadGrasp(j, ""));
  if (d.grasp.width_px() < 1e-9) return FieldError("p2_px", "must differ from p1_px");
  ASSIGN_OR_RETURN(const Json* c, Require(j, "center_px", ""));
  ASSIGN_OR_RETURN(const Eigen::Vector2d center, ReadPoint(*c, "center_px"));
  if ((center - d.grasp.center_px()).norm() > kCenterTolPx) {
    return FieldError("center_px", absl::StrCat("(", center.x(), ", ", center.y(),
                                                ") is not the midpoint of p1_px and p2_px"));
  }
  ASSIGN_OR_RETURN(const Json* a, Require(j, "angle_rad", ""));
  ASSIGN_OR_RETURN(const double angle, ReadNumber(*a, "angle_rad"));
  if (AngleDiff(angle, d.grasp.angle_rad()) > kAngleTolRad) {
    return FieldError("angle_rad",
                      absl::StrCat(angle, " disagrees with the direction p1_px->p2_px (",
                                   d.grasp.angle_rad(), ")"));
  }
  ASSIGN_OR_RETURN(const Json* w, Require(j, "width_m", ""));
  ASSIGN_OR_RETURN(d.width_m, ReadNumber(*w, "width_m"));
  if (d.width_m <= 0.0)
    return FieldError("width_m", absl::StrCat("must be positive, got ", d.width_m));

  ASSIGN_OR_RETURN(const Json* cat, Require(j, "category", ""));
  ASSIGN_OR_RETURN(const std::string cat_name, ReadString(*cat, "category"));
  d.category = CategoryFromName(cat_name);
  if (d.category == Category::kUnknown && cat_name != "unknown") {
    return FieldError("category", absl::StrCat("is not toys, blocks or tools: \"", cat_name, "\""));
  }
  ASSIGN_OR_RETURN(const Json* zone, Require(j, "zone", ""));
  ASSIGN_OR_RETURN(d.zone, ReadString(*zone, "zone"));
  ASSIGN_OR_RETURN(const Json* rationale, Require(j, "rationale", ""));
  ASSIGN_OR_RETURN(d.rationale, ReadString(*rationale, "rationale"));

  if (auto it = j.find("score"); it != j.end()) {
    ASSIGN_OR_RETURN(d.score, ReadNumber(*it, "score"));
    if (d.score < 0.0 || d.score > 1.0) return FieldError("score", "must be in [0, 1]");
  }
  if (auto it = j.find("energy"); it != j.end()) {
    ASSIGN_OR_RETURN(d.energy, ReadNumber(*it, "energy"));
  }
  if (auto it = j.find("source"); it != j.end()) {
    ASSIGN_OR_RETURN(const std::string src, ReadString(*it, "source"));
    d.source = DecisionSourceFromName(src);
  }
  if (auto it = j.find("alternatives"); it != j.end()) {
    if (!it->is_array()) return FieldError("alternatives", "must be an array");
    for (size_t i = 0; i < it->size(); ++i) {
      ASSIGN_OR_RETURN(ImageGrasp g, ReadGrasp((*it)[i], absl::StrCat("alternatives[", i, "].")));
      d.alternatives.push_back(g);
    }
  }
  return d;
}

}  // namespace clasp::reasoner
