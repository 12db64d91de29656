#include "scheduler/trajectory_view.h"

#include <cmath>
#include <map>
#include <sstream>

#include "common/trajectory_alignment.h"

namespace fleetcal::scheduler::web {

namespace {

using nlohmann::json;

json PointsJson(const std::vector<Eigen::Vector3d>& points) {
  json out = json::array();
  for (const auto& p : points) out.push_back({p.x(), p.y(), p.z()});
  return out;
}

// One estimate aligned onto the truth, with its per-frame position error.
json AlignedVariant(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt) {
  auto sim = AlignTrajectorySim3(est, gt);
  if (!sim.ok()) return {{"error", sim.status().message()}};
  std::vector<Eigen::Vector3d> aligned;
  json errors = json::array();
  double sq = 0;
  for (size_t k = 0; k < est.size(); ++k) {
    aligned.push_back((*sim) * est[k]);
    const double e = (aligned.back() - gt[k]).norm();
    errors.push_back(e);
    sq += e * e;
  }
  return {{"centres", PointsJson(aligned)}, {"errors", errors},
          {"ate_m", std::sqrt(sq / static_cast<double>(est.size()))}};
}

}  // namespace

StatusOr<std::vector<TumPose>> ParseTumPoses(const std::string& text) {
  std::vector<TumPose> poses;
  std::istringstream in(text);
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream fields(line);
    double v[8];
    for (double& x : v) {
      if (!(fields >> x) || !std::isfinite(x)) {
        return InvalidArgument("TUM trajectory line " + std::to_string(number) +
                               ": expected 8 finite numbers 'timestamp tx ty tz qx qy qz qw'");
      }
    }
    poses.push_back({Eigen::Vector3d(v[1], v[2], v[3]), Eigen::Quaterniond(v[7], v[4], v[5], v[6])});
  }
  return poses;
}

StatusOr<std::vector<Eigen::Vector3d>> ParseTumCentres(const std::string& text) {
  ASSIGN_OR_RETURN(auto poses, ParseTumPoses(text));
  std::vector<Eigen::Vector3d> centres;
  for (const auto& p : poses) centres.push_back(p.centre);
  return centres;
}

json TrajectoryViewOfTexts(const std::string& job, const std::map<std::string, std::string>& texts) {
  auto gt_text = texts.find("trajectory_gt.txt");
  if (gt_text == texts.end()) return json(nullptr);
  auto gt = ParseTumCentres(gt_text->second);
  if (!gt.ok()) return json{{"job", job}, {"error", "trajectory_gt.txt: " + gt.status().message()}};
  json variants = json::object();
  for (const char* variant : kTrajectoryVariants) {
    const std::string name = std::string("trajectory_") + variant + ".txt";
    auto text = texts.find(name);
    if (text == texts.end()) continue;
    auto est = ParseTumCentres(text->second);
    variants[variant] = est.ok() ? AlignedVariant(*est, *gt)
                                 : json{{"error", name + ": " + est.status().message()}};
  }
  return json{{"job", job}, {"frames", gt->size()}, {"gt", PointsJson(*gt)}, {"variants", variants}};
}

}  // namespace fleetcal::scheduler::web
