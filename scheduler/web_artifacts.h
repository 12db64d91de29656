// The views the web pages draw from a job's stored artifacts: its aligned
// trajectories (trajectory_view.h) and its point cloud (point_cloud_view.h).
// Each artifact is read through the store, which checks its SHA-256; a
// damaged one is reported in the view and the rest of the page still renders.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"
#include "storage/store.h"

namespace fleetcal::scheduler::web {

// trajectory_view.h's view of the job; null when it stored no ground truth.
StatusOr<nlohmann::json> TrajectoryView(storage::Store& store, const std::string& job);

// The job's point-cloud artifact, for the page to link and fetch:
// {job, name, bytes, url (the PLY), api (/api/jobs/JOB/cloud)}; null when the
// job stored none.
StatusOr<nlohmann::json> CloudLink(storage::Store& store, const std::string& job);

// The most points a cloud request may ask for, and what it gets when it
// asks for no number: a few MB of JSON, which software GL still draws.
inline constexpr int kMaxCloudPoints = 200000;
inline constexpr int kDefaultCloudPoints = 60000;

// The "max_points" query value: a whole number in [1, kMaxCloudPoints];
// empty for kDefaultCloudPoints. Errors name the parameter.
StatusOr<int> ParseMaxPoints(const std::string& text);

// point_cloud_view.h's view of the job's PLY; NotFound naming the job when it
// stored none, InvalidArgument naming the artifact when it cannot be read.
StatusOr<nlohmann::json> PointCloudView(storage::Store& store, const std::string& job, int max_points);

}  // namespace fleetcal::scheduler::web
