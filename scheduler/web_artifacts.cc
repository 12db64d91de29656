#include "scheduler/web_artifacts.h"

#include <cstdlib>
#include <map>
#include <optional>

#include "scheduler/point_cloud_view.h"
#include "scheduler/trajectory_view.h"

namespace fleetcal::scheduler::web {

using nlohmann::json;

namespace {

// The job's newest artifact of `kind` named `name` (any name when empty).
StatusOr<std::optional<storage::ArtifactRecord>> FindArtifact(storage::Store& store, const std::string& job,
                                                              const std::string& kind,
                                                              const std::string& name = "") {
  ASSIGN_OR_RETURN(auto artifacts, store.ListArtifacts(job));
  std::optional<storage::ArtifactRecord> found;
  for (const auto& a : artifacts) {
    if (a.kind == kind && (name.empty() || a.name == name)) found = a;
  }
  return found;
}

}  // namespace

StatusOr<json> TrajectoryView(storage::Store& store, const std::string& job) {
  ASSIGN_OR_RETURN(auto artifacts, store.ListArtifacts(job));
  std::map<std::string, std::string> texts;
  for (const auto& a : artifacts) {
    if (a.kind != "trajectory") continue;
    auto text = store.ReadBlob(a.sha256);
    if (!text.ok()) return json{{"job", job}, {"error", a.name + ": " + text.status().message()}};
    texts[a.name] = std::move(*text);
  }
  return TrajectoryViewOfTexts(job, texts);
}

StatusOr<json> CloudLink(storage::Store& store, const std::string& job) {
  ASSIGN_OR_RETURN(auto ply, FindArtifact(store, job, "ply"));
  if (!ply) return json(nullptr);
  return json{{"job", job},
              {"name", ply->name},
              {"bytes", ply->bytes},
              {"url", "/artifacts/" + std::to_string(ply->id)},
              {"api", "/api/jobs/" + job + "/cloud"}};
}

StatusOr<int> ParseMaxPoints(const std::string& text) {
  if (text.empty()) return kDefaultCloudPoints;
  char* rest = nullptr;
  const long n = std::strtol(text.c_str(), &rest, 10);
  if (*rest != '\0' || n < 1 || n > kMaxCloudPoints) {
    return InvalidArgument("max_points '" + text + "' is not a whole number from 1 to " +
                           std::to_string(kMaxCloudPoints));
  }
  return static_cast<int>(n);
}

StatusOr<json> PointCloudView(storage::Store& store, const std::string& job, int max_points) {
  RETURN_IF_ERROR(store.GetJob(job).status());
  ASSIGN_OR_RETURN(auto ply, FindArtifact(store, job, "ply"));
  if (!ply) return NotFound("job " + job + " stored no point cloud (PLY artifact)");
  ASSIGN_OR_RETURN(std::string bytes, store.ReadBlob(ply->sha256));
  auto points = ParsePly(bytes);
  if (!points.ok()) return points.status().WithContext("artifact " + std::to_string(ply->id) + " (" + ply->name + ")");
  // The cameras of the alignment the cloud was built in; the cloud is still
  // worth showing without them.
  std::vector<TumPose> cameras;
  std::string cameras_error;
  ASSIGN_OR_RETURN(auto traj, FindArtifact(store, job, "trajectory", "trajectory_calibrated.txt"));
  if (traj) {
    auto text = store.ReadBlob(traj->sha256);
    auto poses = text.ok() ? ParseTumPoses(*text) : StatusOr<std::vector<TumPose>>(text.status());
    if (poses.ok()) {
      cameras = std::move(*poses);
    } else {
      cameras_error = "trajectory_calibrated.txt: " + poses.status().message();
    }
  }
  json view = PointCloudViewOf(job, *points, cameras, max_points);
  if (!cameras_error.empty()) view["cameras_error"] = cameras_error;
  return view;
}

}  // namespace fleetcal::scheduler::web
