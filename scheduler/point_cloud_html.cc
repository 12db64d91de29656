#include "scheduler/point_cloud_html.h"

#include "scheduler/html_text.h"
#include "scheduler/web_artifacts.h"

namespace fleetcal::scheduler::web {

std::string RenderPointCloudSection(const nlohmann::json& link) {
  if (!link.is_object()) return "";
  const std::string job = EscapeHtml(Str(link["job"]));
  const std::string api = Str(link["api"]) + "?max_points=" + std::to_string(kDefaultCloudPoints);
  return "<h2>Point cloud</h2><p>The self-calibrated reconstruction of evaluate job <a href=\"/jobs/" +
         job + "\">" + job + "</a> in the frame of its own alignment, the cameras drawn as frusta "
         "(orange) joined by their path: <span id=\"cloud-count\">the 3D view needs JavaScript and "
         "WebGL</span>. Drag to orbit, shift-drag to pan, scroll to zoom. Download: <a id=\"cloud-ply\" href=\"" +
         EscapeHtml(Str(link["url"])) + "\">" + EscapeHtml(Str(link["name"])) + "</a> (" +
         std::to_string(link.value("bytes", int64_t{0})) + " bytes).</p>"
         "<canvas id=\"cloud\" style=\"width:760px;height:460px;display:block;touch-action:none\" "
         "width=\"760\" height=\"460\" data-api=\"" + EscapeHtml(api) + "\"></canvas>" +
         PointCloudViewerScript();
}

}  // namespace fleetcal::scheduler::web
