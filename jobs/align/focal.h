// Focal from a point map in its own camera frame (paper Eq. 2).
#pragma once

#include <vector>

#include "common/status.h"

namespace fleetcal::align {

// f* = argmin_f sum_p w_p |(u'_p, v'_p) - f (x_p, y_p) / z_p|  (Eq. 2), with
// (u', v') = (u - W/2, v - H/2), by Weiszfeld's algorithm (IRLS with weights
// w_p / distance) started from the closed-form least-squares focal, as the
// official estimate_focal_knowing_depth. `points` is [H, W, 3] in the camera's
// own frame, `weights` [H, W] (empty = all 1; the paper weights by C^{i,i}).
// Pixels behind the camera or non-finite are skipped. Fails when no pixel is
// usable or the focal comes out non-positive.
StatusOr<double> EstimateFocalWeiszfeld(const std::vector<float>& points,
                                        const std::vector<float>& weights, int height, int width,
                                        int iterations = 10);

}  // namespace fleetcal::align
