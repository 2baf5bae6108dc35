#include "services/perception/target_resolver.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"

namespace clasp::perception {
namespace {

// The score of `o` for the noun of `r`, or nullopt if it does not match.
std::optional<double> NounScore(const ObjectReference& r, const ObjectInstance& o,
                                const ResolverOptions& options) {
  switch (r.kind) {
    case TargetKind::kAny:
      return 1.0;
    case TargetKind::kClass: {
      const double s = o.class_scores[static_cast<int>(r.object_class) - 1];
      if (o.best_class == r.object_class || s >= options.min_class_score) return s;
      return std::nullopt;
    }
    case TargetKind::kCategory: {
      double s = 0.0;
      for (int i = 1; i <= kNumObjectClasses; ++i) {
        if (CategoryOf(static_cast<ObjectClass>(i)) == r.category) s += o.class_scores[i - 1];
      }
      if (CategoryOf(o.best_class) == r.category || s >= options.min_class_score) return s;
      return std::nullopt;
    }
  }
  return std::nullopt;
}

bool ColourMatches(ColourName want, const ObjectInstance& o) {
  if (want == ColourName::kNone) return true;
  // The first two dominant colours count (a duck is yellow with an orange beak).
  for (size_t i = 0; i < o.dominant_colours_rgb.size() && i < 2; ++i) {
    if (ColourOf(o.dominant_colours_rgb[i]) == want) return true;
  }
  return false;
}

double Footprint(const ObjectInstance& o) { return o.length_m * o.width_m; }

// Sort key for a superlative: the candidate with the largest key is the pick.
std::function<double(const ObjectInstance&)> SuperlativeKey(Superlative s) {
  switch (s) {
    case Superlative::kLargest:
      return [](const ObjectInstance& o) { return Footprint(o); };
    case Superlative::kSmallest:
      return [](const ObjectInstance& o) { return -Footprint(o); };
    case Superlative::kLongest:
      return [](const ObjectInstance& o) { return o.length_m; };
    case Superlative::kShortest:
      return [](const ObjectInstance& o) { return -o.length_m; };
    case Superlative::kTallest:
      return [](const ObjectInstance& o) { return o.height_m; };
    case Superlative::kLowest:
      return [](const ObjectInstance& o) { return -o.height_m; };
    case Superlative::kLeftmost:
      return [](const ObjectInstance& o) { return o.p_BCentroid.y(); };
    case Superlative::kRightmost:
      return [](const ObjectInstance& o) { return -o.p_BCentroid.y(); };
    case Superlative::kNearest:
      return [](const ObjectInstance& o) { return -o.p_BCentroid.head<2>().norm(); };
    case Superlative::kFarthest:
      return [](const ObjectInstance& o) { return o.p_BCentroid.head<2>().norm(); };
    case Superlative::kNone:
      break;
  }
  return nullptr;
}

Superlative SizeAsSuperlative(SizeAttribute s) {
  switch (s) {
    case SizeAttribute::kLarge:
      return Superlative::kLargest;
    case SizeAttribute::kSmall:
      return Superlative::kSmallest;
    case SizeAttribute::kLong:
      return Superlative::kLongest;
    case SizeAttribute::kShort:
      return Superlative::kShortest;
    case SizeAttribute::kTall:
      return Superlative::kTallest;
    case SizeAttribute::kFlat:
      return Superlative::kLowest;
    case SizeAttribute::kNone:
      break;
  }
  return Superlative::kNone;
}

std::string DescribeRef(const ObjectReference& r) {
  std::string s;
  if (r.colour != ColourName::kNone) absl::StrAppend(&s, ColourNameString(r.colour), " ");
  switch (r.kind) {
    case TargetKind::kAny:
      absl::StrAppend(&s, "object");
      break;
    case TargetKind::kClass:
      absl::StrAppend(&s, ObjectClassName(r.object_class));
      break;
    case TargetKind::kCategory:
      absl::StrAppend(&s, "object of category ", CategoryName(r.category));
      break;
  }
  return s;
}

struct Match {
  const ObjectInstance* object;
  double score;
  std::string reason;
};

// Matches one reference; ranked best first. Empty when nothing matches.
absl::StatusOr<std::vector<Match>> MatchReference(const ObjectReference& r, const Scene& scene,
                                                  const ResolverOptions& options, int exclude_id) {
  std::vector<Match> matches;
  for (const auto& o : scene.objects) {
    if (o.id == exclude_id) continue;
    const auto s = NounScore(r, o, options);
    if (!s || !ColourMatches(r.colour, o)) continue;
    std::string reason = r.kind == TargetKind::kAny
                             ? std::string("any object")
                             : absl::StrFormat("%s p=%.2f", DescribeRef(r), *s);
    matches.push_back({&o, *s, reason});
  }
  std::stable_sort(matches.begin(), matches.end(),
                   [](const Match& a, const Match& b) { return a.score > b.score; });
  // Superlative (or a size adjective acting as a soft one), then the ordinal.
  Superlative sup = r.superlative;
  if (sup == Superlative::kNone) sup = SizeAsSuperlative(r.size);
  if (sup == Superlative::kNone && r.ordinal > 0) sup = Superlative::kLeftmost;
  if (const auto key = SuperlativeKey(sup); key && !matches.empty()) {
    std::stable_sort(matches.begin(), matches.end(), [&](const Match& a, const Match& b) {
      return key(*a.object) > key(*b.object);
    });
    for (size_t i = 0; i < matches.size(); ++i) {
      absl::StrAppend(&matches[i].reason, "; ", SuperlativeString(sup), " rank ", i + 1, "/",
                      matches.size());
    }
    if (r.ordinal > 0) {
      if (static_cast<size_t>(r.ordinal) > matches.size()) {
        return absl::NotFoundError(absl::StrCat("asked for number ", r.ordinal, " ", DescribeRef(r),
                                                " but only ", matches.size(),
                                                " seen; seen: ", DescribeSeen(scene)));
      }
      std::rotate(matches.begin(), matches.begin() + (r.ordinal - 1), matches.begin() + r.ordinal);
    }
  }
  return matches;
}

}  // namespace

ColourName ColourOf(const cv::Vec3b& rgb) {
  cv::Mat3b px(1, 1, rgb);
  cv::Mat3b hsv;
  cv::cvtColor(px, hsv, cv::COLOR_RGB2HSV_FULL);
  const double h = hsv(0, 0)[0] * 360.0 / 256.0;
  const double s = hsv(0, 0)[1] / 255.0;
  const double v = hsv(0, 0)[2] / 255.0;
  if (v < 0.2) return ColourName::kBlack;
  if (s < 0.18) return v > 0.75 ? ColourName::kWhite : ColourName::kGrey;
  if (h < 15 || h >= 340) {
    if (s < 0.5 && v > 0.7) return ColourName::kPink;
    return v < 0.5 ? ColourName::kBrown : ColourName::kRed;
  }
  if (h < 40) return v < 0.6 ? ColourName::kBrown : ColourName::kOrange;
  if (h < 70) return v < 0.5 ? ColourName::kBrown : ColourName::kYellow;
  if (h < 165) return ColourName::kGreen;
  if (h < 255) return ColourName::kBlue;
  if (h < 300) return ColourName::kPurple;
  return ColourName::kPink;
}

std::string DescribeSeen(const Scene& scene) {
  if (scene.objects.empty()) return "nothing";
  std::string s;
  for (const auto& o : scene.objects) {
    if (!s.empty()) s += "; ";
    absl::StrAppendFormat(&s, "%d:%s(%.2f)", o.id, ObjectClassName(o.best_class), o.best_score);
    if (!o.dominant_colours_rgb.empty()) {
      absl::StrAppend(&s, " ", ColourNameString(ColourOf(o.dominant_colours_rgb[0])));
    }
    absl::StrAppendFormat(&s, " at (%.1f, %.1f) cm", 100.0 * o.p_BCentroid.x(),
                          100.0 * o.p_BCentroid.y());
  }
  return s;
}

absl::StatusOr<std::vector<TargetCandidate>> ResolveTarget(const TargetSpec& spec,
                                                           const Scene& scene,
                                                           const ResolverOptions& options) {
  std::vector<Match> matches;
  if (spec.relation == SpatialRelation::kNone || !spec.anchor) {
    auto m = MatchReference(spec.object, scene, options, /*exclude_id=*/-1);
    if (!m.ok()) return m.status();
    matches = *std::move(m);
  } else {
    // Anchor first: its best match.
    auto anchors = MatchReference(*spec.anchor, scene, options, -1);
    if (!anchors.ok()) return anchors.status();
    if (anchors->empty()) {
      return absl::NotFoundError(
          absl::StrCat("no ", DescribeRef(*spec.anchor),
                       " (the relation's anchor) in the scene; seen: ", DescribeSeen(scene)));
    }
    const ObjectInstance& anchor = *anchors->front().object;
    auto m = MatchReference(spec.object, scene, options, anchor.id);
    if (!m.ok()) return m.status();
    const Eigen::Vector2d a = anchor.p_BCentroid.head<2>();
    std::vector<Match> kept;
    for (auto& match : *m) {
      const Eigen::Vector2d p = match.object->p_BCentroid.head<2>();
      bool ok = true;
      switch (spec.relation) {
        case SpatialRelation::kLeftOf:
          ok = p.y() > a.y();
          break;
        case SpatialRelation::kRightOf:
          ok = p.y() < a.y();
          break;
        case SpatialRelation::kBehind:
          ok = p.x() > a.x();
          break;
        case SpatialRelation::kInFrontOf:
          ok = p.x() < a.x();
          break;
        default:
          break;
      }
      if (!ok) continue;
      absl::StrAppendFormat(&match.reason, "; %s %d:%s, %.1f cm away",
                            SpatialRelationString(spec.relation), anchor.id,
                            ObjectClassName(anchor.best_class), 100.0 * (p - a).norm());
      kept.push_back(match);
    }
    // Nearest to the anchor first (farthest first for "farthest from").
    const bool far = spec.relation == SpatialRelation::kFarthestFrom;
    std::stable_sort(kept.begin(), kept.end(), [&](const Match& x, const Match& y) {
      const double dx = (x.object->p_BCentroid.head<2>() - a).norm();
      const double dy = (y.object->p_BCentroid.head<2>() - a).norm();
      return far ? dx > dy : dx < dy;
    });
    matches = std::move(kept);
  }
  if (matches.empty()) {
    std::string what = DescribeRef(spec.object);
    if (spec.relation != SpatialRelation::kNone && spec.anchor) {
      absl::StrAppend(&what, " ", SpatialRelationString(spec.relation), " ",
                      DescribeRef(*spec.anchor));
    }
    return absl::NotFoundError(
        absl::StrCat("no ", what, " in the scene; seen: ", DescribeSeen(scene)));
  }
  // Every match for an all-objects spec: nearest to the robot first.
  if (spec.object.all) {
    std::stable_sort(matches.begin(), matches.end(), [](const Match& x, const Match& y) {
      return x.object->p_BCentroid.head<2>().norm() < y.object->p_BCentroid.head<2>().norm();
    });
  }
  std::vector<TargetCandidate> out;
  for (const auto& m : matches) out.push_back({m.object->id, m.score, m.reason});
  return out;
}

absl::StatusOr<Zone> ResolveDestination(const std::optional<Destination>& destination,
                                        ObjectClass target_class, const std::vector<Zone>& zones) {
  auto list = [&] {
    std::string s;
    for (const auto& z : zones) {
      if (!s.empty()) s += ", ";
      absl::StrAppendFormat(&s, "%s at (%.1f, %.1f) cm", z.name, 100 * z.center_B.x(),
                            100 * z.center_B.y());
    }
    return s.empty() ? std::string("none") : s;
  };
  Category category = Category::kUnknown;
  if (destination && destination->category != Category::kUnknown) {
    category = destination->category;
  } else if (destination && destination->side != ZoneSide::kNone) {
    if (zones.empty()) return absl::NotFoundError("no zones in the scene");
    std::vector<const Zone*> sorted;
    for (const auto& z : zones) sorted.push_back(&z);
    const ZoneSide side = destination->side;
    const bool by_x = side == ZoneSide::kFront || side == ZoneSide::kBack;
    std::sort(sorted.begin(), sorted.end(), [&](const Zone* a, const Zone* b) {
      return by_x ? a->center_B.x() < b->center_B.x() : a->center_B.y() > b->center_B.y();
    });
    // Sorted: by_x front → back; else left → right.
    switch (side) {
      case ZoneSide::kLeft:
      case ZoneSide::kFront:
        return *sorted.front();
      case ZoneSide::kRight:
      case ZoneSide::kBack:
        return *sorted.back();
      default:
        return *sorted[sorted.size() / 2];
    }
  } else {
    category = CategoryOf(target_class);
    if (category == Category::kUnknown) {
      return absl::FailedPreconditionError(
          "no destination given and the target's class is unknown");
    }
  }
  for (const auto& z : zones) {
    if (z.category == category) return z;
  }
  return absl::NotFoundError(
      absl::StrCat("no ", CategoryName(category), " zone in the scene; zones: ", list()));
}

}  // namespace clasp::perception
