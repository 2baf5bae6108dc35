#include "services/simulator/placement_scoring.h"

#include <algorithm>
#include <cmath>

#include "opencv2/imgproc.hpp"

namespace clasp::sim {
namespace {

// Footprint rasterisation for scoring: 0.5 mm cells.
constexpr double kScoreCell_m = 0.0005;

std::vector<std::vector<Eigen::Vector2d>> FootprintPolygons(const ObjectModel& model,
                                                            const Eigen::Isometry3d& X_BO) {
  std::vector<std::vector<Eigen::Vector2d>> polys;
  for (const PartSpec& part : model.parts) {
    std::vector<cv::Point2f> pts;
    for (const Eigen::Vector3d& p : PartOutlinePoints(part, X_BO * part.X_OP)) {
      pts.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
    }
    std::vector<cv::Point2f> hull;
    cv::convexHull(pts, hull);
    std::vector<Eigen::Vector2d> poly;
    for (const auto& h : hull) poly.emplace_back(h.x, h.y);
    polys.push_back(poly);
  }
  return polys;
}

// Marks the cells whose centres lie inside a convex polygon given in cell units (cell (c, r)
// has its centre at (c + 0.5, r + 0.5)): an unbiased sampling of the area.
void FillConvexCentres(cv::Mat& mask, const std::vector<Eigen::Vector2d>& poly) {
  if (poly.size() < 3) return;
  double ymin = 1e18, ymax = -1e18;
  for (const auto& p : poly) {
    ymin = std::min(ymin, p.y());
    ymax = std::max(ymax, p.y());
  }
  const int r0 = std::max(0, static_cast<int>(std::ceil(ymin - 0.5)));
  const int r1 = std::min(mask.rows - 1, static_cast<int>(std::floor(ymax - 0.5)));
  for (int r = r0; r <= r1; ++r) {
    const double y = r + 0.5;
    double x0 = 1e18, x1 = -1e18;
    for (size_t i = 0; i < poly.size(); ++i) {
      const Eigen::Vector2d& a = poly[i];
      const Eigen::Vector2d& b = poly[(i + 1) % poly.size()];
      if ((a.y() <= y && b.y() >= y) || (b.y() <= y && a.y() >= y)) {
        if (a.y() == b.y()) {
          x0 = std::min({x0, a.x(), b.x()});
          x1 = std::max({x1, a.x(), b.x()});
        } else {
          const double x = a.x() + (y - a.y()) / (b.y() - a.y()) * (b.x() - a.x());
          x0 = std::min(x0, x);
          x1 = std::max(x1, x);
        }
      }
    }
    const int c0 = std::max(0, static_cast<int>(std::ceil(x0 - 0.5)));
    const int c1 = std::min(mask.cols - 1, static_cast<int>(std::floor(x1 - 0.5)));
    if (c1 >= c0) mask.row(r).colRange(c0, c1 + 1).setTo(255);
  }
}

std::vector<Eigen::Vector2d> ZoneCorners(const Zone& z) {
  const Eigen::Matrix2d R = Eigen::Rotation2Dd(z.yaw_rad).toRotationMatrix();
  std::vector<Eigen::Vector2d> c;
  for (const auto& s : {Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, -1), Eigen::Vector2d(1, 1),
                        Eigen::Vector2d(-1, 1)}) {
    c.push_back(z.center_B + R * s.cwiseProduct(z.size_m / 2));
  }
  return c;
}

using Polygons = std::vector<std::vector<Eigen::Vector2d>>;

// The grid's corners [lo, hi] around `sets` (2 mm margin), clipped to the table plus a rim
// for an object hanging over its edge.
void GridBox(const Polygons& sets, const TableLayout& table, Eigen::Vector2d& lo,
             Eigen::Vector2d& hi) {
  lo = Eigen::Vector2d::Constant(1e9);
  hi = Eigen::Vector2d::Constant(-1e9);
  for (const auto& poly : sets) {
    for (const auto& p : poly) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  const Eigen::Vector2d rim = Eigen::Vector2d::Constant(0.3);
  lo = (lo - Eigen::Vector2d::Constant(0.002)).cwiseMax(table.table_min - rim);
  hi = (hi + Eigen::Vector2d::Constant(0.002)).cwiseMin(table.table_max + rim);
  hi = hi.cwiseMax(lo + Eigen::Vector2d::Constant(kScoreCell_m));
}

// `sets` rasterised on the grid from `lo` (CV_8UC1, 255 inside).
cv::Mat Raster(const Polygons& sets, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi) {
  const int cols = static_cast<int>(std::ceil((hi.x() - lo.x()) / kScoreCell_m));
  const int rows = static_cast<int>(std::ceil((hi.y() - lo.y()) / kScoreCell_m));
  cv::Mat mask = cv::Mat::zeros(rows, cols, CV_8UC1);
  for (const auto& poly : sets) {
    std::vector<Eigen::Vector2d> cells;
    for (const auto& p : poly) cells.push_back((p - lo) / kScoreCell_m);
    FillConvexCentres(mask, cells);
  }
  return mask;
}

}  // namespace

void ScoreFootprintInZones(const ObjectModel& model, const Eigen::Isometry3d& X_BO,
                           const std::vector<Zone>& zones, const TableLayout& table,
                           PlacementScore* score) {
  const Polygons polys = FootprintPolygons(model, X_BO);
  {
    Eigen::Vector2d lo, hi;
    GridBox(polys, table, lo, hi);
    const cv::Moments mom = cv::moments(Raster(polys, lo, hi), true);
    score->footprint_area_m2 = mom.m00 * kScoreCell_m * kScoreCell_m;
    if (mom.m00 > 0) {
      score->footprint_center_B =
          lo + kScoreCell_m * Eigen::Vector2d(mom.m10 / mom.m00 + 0.5, mom.m01 / mom.m00 + 0.5);
    }
  }
  // zone_iou has a slot per default zone; a longer list is scored up to its size.
  for (size_t i = 0; i < zones.size() && i < score->zone_iou.size(); ++i) {
    const Polygons zone_poly = {ZoneCorners(zones[i])};
    Polygons both = polys;
    both.push_back(zone_poly.front());
    Eigen::Vector2d lo, hi;
    GridBox(both, table, lo, hi);
    const cv::Mat footprint = Raster(polys, lo, hi);
    const cv::Mat zone = Raster(zone_poly, lo, hi);
    cv::Mat inter, uni;
    cv::bitwise_and(zone, footprint, inter);
    cv::bitwise_or(zone, footprint, uni);
    const int u = cv::countNonZero(uni);
    score->zone_iou[i] =
        (u > 0 && !score->removed) ? cv::countNonZero(inter) / static_cast<double>(u) : 0.0;
    if (zones[i].category == score->category) {
      score->correct_zone_iou = score->zone_iou[i];
      const Eigen::Vector2d local =
          Eigen::Rotation2Dd(-zones[i].yaw_rad) * (score->footprint_center_B - zones[i].center_B);
      const bool inside = std::abs(local.x()) <= zones[i].size_m.x() / 2 &&
                          std::abs(local.y()) <= zones[i].size_m.y() / 2;
      score->placed_in_correct_zone = inside && !score->removed && !score->held;
    }
  }
}

}  // namespace clasp::sim
