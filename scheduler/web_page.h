// The read-only views of the web page and its JSON API. Each view is built
// from the HTTP thread's own read-only Store and the newest loop Snapshot
// (web_api.cc), and the HTML pages are rendered from exactly those JSON
// objects (web_page.cc), so the page, /api/... and `fleetcal status --json`
// show the same thing.
//
// Shapes (the `fleetcal status --json` ones, plus fields the page needs):
//   /api/runs       {runs:[{run, created, tag, state, counts, jobs_total}], workers:[...],
//                    running:[{id, kind, worker, attempt, stage, progress}], ready}
//   /api/runs/ID    {run, tag, created, state, counts, jobs_total, jobs:[{id, kind, scenes,
//                    state, attempt, worker, error, [stage, progress]}] (one page:
//                    ?state=S1,S2&scene=ID&page=N&per_page=M, job_page.h), page:{number,
//                    per_page, matched, has_next, states, scene}, workers:[...]}
//   /api/jobs/ID    {id, run, kind, scenes, state, attempt, max_attempts, priority, worker,
//                    error, depends_on, timings, [stage, progress], events, artifacts, logs,
//                    [trajectories] (trajectory_view.h, when the job stored them)}
//   /api/scenes/ID  {scene, path, meta, metrics:[{run, job, scene, variant, name, value}],
//                    compare:[{name, pretrained, calibrated}] (evaluation metrics),
//                    calibration:{job, metrics:[{name, value}]} | null (the newest
//                    calibrate job's diagnostics, variant "calibration"),
//                    other:[{variant, name, value}], trajectories (of the newest
//                    evaluation, trajectory_view.h) | null,
//                    adapter:{id, job, sha256, bytes, url} | null}
//   /api/jobs/ID/cloud  point_cloud_view.h; the job's {cloud:{job, name, bytes, url, api}}
//                    and the scene's cloud (of its newest evaluation) link to it
//   /api/compare?a=RUN_A&b=RUN_B  tools::RunComparisonJson ({run_a, run_b, passes,
//                    metrics:[{scene, variant, metric, a, b, delta, passes}], only_in_a,
//                    only_in_b}) plus tag_a, tag_b and the tolerances applied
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
#include "scheduler/html_text.h"
#include "scheduler/job_page.h"
#include "scheduler/snapshot.h"
#include "storage/store.h"

namespace fleetcal::scheduler::web {

using nlohmann::json;

// --- JSON views (web_api.cc) -----------------------------------------------
// Job counts of runs by (kind, state), for the run list and /metrics. An
// active run the loop holds in memory is counted by the loop's counters (the
// snapshot's tally: no read of its jobs). A finished run is counted from the
// store, even while a snapshot older than its end still holds its tally; it
// changes only once a RETRY loads it back, which moves the snapshot's
// table_loads: its store count is kept until then. Not thread-safe: used
// under the lock of the store it reads.
class RunCounts {
 public:
  using Counts = std::map<std::pair<std::string, std::string>, int64_t>;  // (kind, state)
  StatusOr<Counts> Get(storage::Store& store, const Snapshot& live, const storage::RunRecord& run);

 private:
  int64_t loads_ = -1;                      // the table_loads the kept counts are of
  std::map<std::string, Counts> finished_;  // run id -> counts
};

json WorkersView(const Snapshot& live);
StatusOr<json> RunsView(storage::Store& store, const Snapshot& live, int limit,
                        RunCounts* counts);
// One page of the run's jobs (job_page.h) with the counts of all of them.
StatusOr<json> RunView(storage::Store& store, const Snapshot& live, const std::string& run,
                       const JobPageQuery& page);
// Logs: the newest `max_log_lines` lines over all attempts.
StatusOr<json> JobView(storage::Store& store, const Snapshot& live, const std::string& job,
                       int max_log_lines);
StatusOr<json> SceneView(storage::Store& store, const std::string& scene);
// Two runs' per-scene metrics against the nightly tolerances (compare_view.cc).
StatusOr<json> CompareView(storage::Store& store, const std::string& run_a, const std::string& run_b);
// Nightly trends: runs tagged "nightly..." oldest first, each with the mean
// of every (variant, metric) over its scenes: {runs:[{run, created, tag,
// means:{"calibrated/ate_m": v, ...}}]}.
StatusOr<json> TrendsView(storage::Store& store, int limit);
// Metric rows as the API lists them: {run, job, scene, variant, name, value}.
json MetricsJson(const std::vector<storage::MetricRecord>& metrics);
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
// The compare page of a CompareView, and the index's form that opens it for
// two of `runs` (RunsView's list; empty with fewer than two) (compare_html.cc).
std::string RenderCompareHtml(const json& comparison);
std::string RenderCompareForm(const json& runs);
// An inline SVG line plot of the trend series whose key ends in "/<metric>".
std::string RenderTrendSvg(const json& trends, const std::string& metric);
// The scene page's metric tables (scene_metrics_html.cc): SceneView's
// compare and calibration.
std::string RenderEvaluationTable(const json& compare);
std::string RenderCalibrationTable(const json& calibration);
// The script of the live pages (live_script.cc), with its <script> tags.
std::string LiveScript();

// Shared by the page's parts.
std::string PageHead(const std::string& title);  // doctype, style, navigation; the body opened
std::string MetricCell(const json& v);        // "%.4g", or "-" when not a number
std::string JobLink(const std::string& id);

}  // namespace fleetcal::scheduler::web
