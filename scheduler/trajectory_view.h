// The camera trajectories of one evaluate job, as the scene and job pages draw
// them: the job's stored TUM artifacts (trajectory_gt.txt,
// trajectory_pretrained.txt, trajectory_calibrated.txt), each estimate put
// onto the ground truth by the similarity the ATE is measured under, so that
// what the page shows is what the evaluation scored.
//
// {job, frames, gt:[[x,y,z]...], variants:{pretrained|calibrated:
//   {centres:[[x,y,z]...] (aligned), errors:[metres per frame], ate_m} |
//   {error:"why it cannot be drawn"}}}; null when the job stored no ground truth.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "common/status.h"
#include "storage/store.h"

namespace fleetcal::scheduler::web {

// The estimates drawn, in legend order.
inline const char* const kTrajectoryVariants[] = {"pretrained", "calibrated"};

// Camera centres (tx ty tz) of a TUM trajectory ("timestamp tx ty tz qx qy
// qz qw" lines; '#' and blank lines skipped). Errors name the line.
StatusOr<std::vector<Eigen::Vector3d>> ParseTumCentres(const std::string& text);

StatusOr<nlohmann::json> TrajectoryView(storage::Store& store, const std::string& job);

}  // namespace fleetcal::scheduler::web
