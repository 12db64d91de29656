// The read-only views of the web page and its JSON API. Each view is built
// from the HTTP thread's own read-only Store and the newest loop Snapshot
// (web_api.cc), and the HTML pages are rendered from exactly those JSON
// objects (web_page.cc), so the page, /api/... and `fleetcal status --json`
// show the same thing.
//
// Shapes (the `fleetcal status --json` ones, plus fields the page needs):
//   /api/runs       {runs:[{run, created, tag, state, counts, jobs_total}], workers:[...],
//                    running:[{id, kind, worker, attempt, stage, progress}], ready}
//   /api/runs/ID    {run, tag, created, state, counts, jobs:[{id, kind, scenes, state,
//                    attempt, worker, error, [stage, progress]}], workers:[...]}
//   /api/jobs/ID    {id, run, kind, scenes, state, attempt, max_attempts, priority, worker,
//                    error, depends_on, timings, [stage, progress], events, artifacts, logs,
//                    [trajectories] (trajectory_view.h, when the job stored them)}
//   /api/scenes/ID  {scene, path, meta, metrics:[...],
//                    compare:[{name, pretrained, calibrated}] (evaluation metrics),
//                    calibration:{job, metrics:[{name, value}]} | null (the newest
//                    calibrate job's diagnostics, variant "calibration"),
//                    other:[{variant, name, value}], trajectories (of the newest
//                    evaluation, trajectory_view.h) | null,
//                    adapter:{id, job, sha256, bytes, url} | null}
//   worker: the lease holder, or once the job ended the worker that ran it last.
//   workers: [{id, host, device, slots, running, draining, last_heartbeat_ms,
//              last_heartbeat_age_s, jobs}]
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <utility>

#include <nlohmann/json.hpp>

#include "common/status.h"
#include "scheduler/snapshot.h"
#include "storage/store.h"

namespace fleetcal::scheduler::web {

using nlohmann::json;

// --- JSON views (web_api.cc) -----------------------------------------------
// Job counts of runs by (kind, state), for the run list and /metrics. A
// succeeded run never changes again (a retry needs a failed or cancelled
// job), so its counts are read once; other runs are read each time. Not
// thread-safe: used under the lock of the store it reads.
class RunCounts {
 public:
  using Counts = std::map<std::pair<std::string, std::string>, int64_t>;  // (kind, state)
  StatusOr<Counts> Get(storage::Store& store, const storage::RunRecord& run);

 private:
  std::map<std::string, Counts> succeeded_;  // run id -> counts
};

json WorkersView(const Snapshot& live);
StatusOr<json> RunsView(storage::Store& store, const Snapshot& live, int limit,
                        RunCounts* counts);
StatusOr<json> RunView(storage::Store& store, const Snapshot& live, const std::string& run);
// Logs: the newest `max_log_lines` lines over all attempts.
StatusOr<json> JobView(storage::Store& store, const Snapshot& live, const std::string& job,
                       int max_log_lines);
StatusOr<json> SceneView(storage::Store& store, const std::string& scene);
// Nightly trends: runs tagged "nightly..." oldest first, each with the mean
// of every (variant, metric) over its scenes: {runs:[{run, created, tag,
// means:{"calibrated/ate_m": v, ...}}]}.
StatusOr<json> TrendsView(storage::Store& store, int limit);
// The counts of one run's jobs by state, all six states present.
json CountsOf(const std::vector<storage::JobRecord>& jobs);

// --- HTML (web_page.cc) ----------------------------------------------------
// refresh_s > 0: the page reloads itself that often.
std::string RenderIndexHtml(const json& runs, const json& trends, const Snapshot& live,
                            int refresh_s);
std::string RenderRunHtml(const json& run, int refresh_s);
std::string RenderJobHtml(const json& job, int refresh_s);
std::string RenderSceneHtml(const json& scene);
std::string RenderErrorHtml(int http_status, const std::string& message);
// An inline SVG line plot of the trend series whose key ends in "/<metric>".
std::string RenderTrendSvg(const json& trends, const std::string& metric);
// The trajectory plot and per-frame error of a TrajectoryView
// (trajectory_svg.cc); empty for null.
std::string RenderTrajectorySection(const json& trajectories);
// The scene page's metric tables (scene_metrics_html.cc): SceneView's
// compare and calibration.
std::string RenderEvaluationTable(const json& compare);
std::string RenderCalibrationTable(const json& calibration);
// The script of the live pages (live_script.cc), with its <script> tags.
std::string LiveScript();

// Shared by the page's parts.
std::string EscapeHtml(const std::string& s);
std::string Str(const json& v);               // a string as is, null as "", else JSON
std::string Fmt(const char* format, double v);  // printf of one number
std::string MetricCell(const json& v);        // "%.4g", or "-" when not a number
std::string JobLink(const std::string& id);

}  // namespace fleetcal::scheduler::web
