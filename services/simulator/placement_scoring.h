#pragma once
// Placement scoring (the ground truth of "is it in its zone"): an object's footprint, the
// convex hulls of its parts projected on the table, rasterised on a 0.5 mm grid against
// each zone rectangle.

#include <vector>

#include "Eigen/Geometry"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"

namespace clasp::sim {

// Fills `score`'s footprint_area_m2, footprint_center_B, zone_iou (one per zone, in the order
// of `zones`), correct_zone_iou and placed_in_correct_zone for `model` at X_BO, given its
// category, removed and held flags already set. Grids are clipped to `table` plus a 0.3 m
// rim, so their size is bounded whatever the pose.
void ScoreFootprintInZones(const ObjectModel& model, const Eigen::Isometry3d& X_BO,
                           const std::vector<Zone>& zones, const TableLayout& table,
                           PlacementScore* score);

}  // namespace clasp::sim
