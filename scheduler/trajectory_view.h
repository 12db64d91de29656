// The camera trajectories of one evaluate job, as the scene and job pages and
// the nightly report draw them: the job's TUM artifacts (trajectory_gt.txt,
// trajectory_pretrained.txt, trajectory_calibrated.txt), each estimate put
// onto the ground truth by the similarity the ATE is measured under, so that
// what the page shows is what the evaluation scored.
//
// {job, frames, gt:[[x,y,z]...], variants:{pretrained|calibrated:
//   {centres:[[x,y,z]...] (aligned), errors:[metres per frame], ate_m} |
//   {error:"why it cannot be drawn"}}}; null when the job stored no ground truth.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "common/status.h"

namespace fleetcal::scheduler::web {

// The estimates drawn, in legend order.
inline const char* const kTrajectoryVariants[] = {"pretrained", "calibrated"};

// One line of a TUM trajectory: camera-to-world. The quaternion is as
// written (not normalized): the trajectory plot needs only the centres, and
// the users of the rotation check it themselves.
struct TumPose {
  Eigen::Vector3d centre;
  Eigen::Quaterniond world_from_cam;
};

// The poses of a TUM trajectory ("timestamp tx ty tz qx qy qz qw" lines; '#'
// and blank lines skipped). Errors name the line.
StatusOr<std::vector<TumPose>> ParseTumPoses(const std::string& text);
// Their camera centres (tx ty tz) only.
StatusOr<std::vector<Eigen::Vector3d>> ParseTumCentres(const std::string& text);

// The view of a job's trajectory artifacts `texts` (name -> text):
// trajectory_gt.txt and the estimates present; null without a ground truth.
nlohmann::json TrajectoryViewOfTexts(const std::string& job,
                                     const std::map<std::string, std::string>& texts);

// The trajectory plot and per-frame error of a view (trajectory_svg.cc);
// empty for null. `job_link`: the evaluate job is named as a link to its page
// (the scheduler's pages) or as plain text (a report file).
std::string RenderTrajectorySection(const nlohmann::json& view, bool job_link = true);

}  // namespace fleetcal::scheduler::web
