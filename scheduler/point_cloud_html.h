// The point-cloud section of the scene and evaluate-job pages: a WebGL
// canvas filled by PointCloudViewerScript() from /api/jobs/JOB/cloud, the
// point count, and the PLY download link, which is all the section is with
// scripts off.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace fleetcal::scheduler::web {

// `link`: web_artifacts.h's CloudLink; empty for null.
std::string RenderPointCloudSection(const nlohmann::json& link);
// The viewer (point_cloud_script.cc), with its <script> tags.
std::string PointCloudViewerScript();

}  // namespace fleetcal::scheduler::web
