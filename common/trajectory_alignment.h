// The similarity that puts an estimated camera trajectory onto the ground
// truth: least squares over the camera centres (Umeyama with scale), the
// alignment under which the ATE is measured. Torch-free so that the
// scheduler's web page draws trajectories exactly as the evaluation scored them.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "common/geometry.h"
#include "common/status.h"

namespace fleetcal {

// gt_from_est minimising sum |s R est_k + t - gt_k|^2. A straight trajectory
// leaves the roll about its line free (any roll is optimal, the centres do not
// move), so collinear centres map line onto line; coincident estimated
// centres get the translation only. InvalidArgument on size mismatch, fewer
// than 2 cameras or non-finite centres.
StatusOr<Sim3d> AlignTrajectorySim3(const std::vector<Eigen::Vector3d>& est,
                                    const std::vector<Eigen::Vector3d>& gt);

}  // namespace fleetcal
