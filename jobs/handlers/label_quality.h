// How good the pseudo-labels are, measured against ground truth: for each view
// of a pair (view 1, the reference image's own points; view 2, the other
// image's points in view 1's frame, i.e. the pair's motion), the Eq. 11-12
// point error of the labels beside that of the model's own predictions on the
// same pixels. Self-training can only teach the model what its labels get
// right and its predictions do not: a label error at or above the prediction
// error means fine-tuning on those labels pulls the model nowhere better.
// A research diagnostic of the calibrate job; it needs the segment's depth,
// poses and intrinsics and is skipped without them.
#pragma once

#include <cstdint>
#include <vector>

#include "jobs/align/align.h"
#include "jobs/handlers/pipeline.h"

namespace fleetcal::jobs {

struct LabelQuality {
  // [view][mask]: view 0 = view 1, 1 = view 2; mask 0 = every pixel with
  // ground truth, 1 = the selected pseudo-label pixels among them. NaN where
  // no pixel counts.
  double label_error[2][2];
  double prediction_error[2][2];
};

// Per pair, the labels (aligned geometry, camera i's frame), the predictions
// (the pair's own frame and scale) and the ground truth are each normalized by
// their mean distance to the origin over the ground-truth pixels of both views
// (Eq. 12), so that scale does not count; the errors are pixel means over all
// pairs. `selected_i/j` are the pairs' pseudo-label masks ([H*W] each, one per
// edge). Views must carry ground truth.
LabelQuality MeasureLabelQuality(const ViewSet& views, const align::AlignProblem& problem,
                                 const align::AlignResult& aligned,
                                 const std::vector<std::vector<uint8_t>>& selected_i,
                                 const std::vector<std::vector<uint8_t>>& selected_j);

}  // namespace fleetcal::jobs
