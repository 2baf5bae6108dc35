#include "services/common/grasp.h"

#include <cmath>
#include <numbers>

namespace clasp {

double ImageGrasp::angle_rad() const {
  const Eigen::Vector2d d = p2_px - p1_px;
  double a = std::atan2(d.y(), d.x());
  // Fold into (-pi/2, pi/2]: a jaw direction and its opposite are the same grasp.
  if (a <= -std::numbers::pi / 2) a += std::numbers::pi;
  if (a > std::numbers::pi / 2) a -= std::numbers::pi;
  return a;
}

const char* VerdictName(Verdict v) {
  switch (v) {
    case Verdict::kSuccess: return "SUCCESS";
    case Verdict::kAdjustmentNeeded: return "ADJUSTMENT_NEEDED";
    case Verdict::kObjectRemoved: return "OBJECT_REMOVED";
    default: return "UNSPECIFIED";
  }
}

}  // namespace clasp
