#pragma once
// Touching objects against parts of one object (issue 11). Colour and depth cut the foreground
// into segments; some of them are parts of one object (a hammer's wooden handle and its steel
// head, a banana's green tip, a duck's head over its body), others are objects lying against
// each other (a lego brick against a banana, two blocks of one height side by side) and the
// geometry alone cannot tell them apart: both are different colours meeting without a depth
// step. LabelInstances lists such weak joins (WeakJoin); JoinPartsByClassifier makes each one
// unless the classifier recognises the two sides apart better than together.

#include <vector>

#include "absl/status/status.h"
#include "opencv2/core.hpp"
#include "services/perception/geometric_pathway.h"
#include "services/perception/object_classifier.h"

namespace clasp::perception {

// Joins the instances of `labels` (CV_32SC1, 1..*num_labels) that `weak_joins` links, one join
// at a time, and renumbers them consecutively (order kept). A side smaller than
// options.min_part_area_m2 is a fragment and joins its neighbour whose union scores best.
// Other clusters A and B are joined when their union's best class score is at least
// min(score A, score B) (the union explains the weaker side at least as well), and for a
// stepped link also at least max(score A, score B) - options.stepped_join_score_drop; the
// join that lifts the weaker side most goes first. Anything else stays apart: two objects.
// Instances with a pixel in `always_join_region` (optional CV_8UC1, e.g. ArmBaseRegion) are
// joined with every instance weakly linked to them, as LabelInstances without weak_joins
// would. Scores are the classifier's vote shares on DescribeInstance + ExtractFeatures of the
// cluster's mask. Errors: FAILED_PRECONDITION for an untrained classifier; the classifier's.
absl::Status JoinPartsByClassifier(const std::vector<WeakJoin>& weak_joins, const cv::Mat& rgb,
                                   const FrameGeometry& geometry,
                                   const SegmentationOptions& options,
                                   const ObjectClassifier& classifier,
                                   const cv::Mat& always_join_region, cv::Mat* labels,
                                   int* num_labels);

}  // namespace clasp::perception
