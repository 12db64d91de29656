// The HTML of the scheduler's web page: server-rendered from the JSON views (no
// external assets), so it works in any browser, in a terminal browser and in
// a headless DOM dump alike. The index and run pages keep themselves current
// with a small inline script over the same JSON (live_script.cc) and fall back
// to <meta http-equiv="refresh"> with scripts off; the job page, whose log
// grows, reloads itself.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <set>

#include "scheduler/point_cloud_html.h"
#include "scheduler/trajectory_view.h"
#include "scheduler/web_page.h"

namespace fleetcal::scheduler::web {

namespace {

const char* const kStates[] = {"pending", "queued", "running", "succeeded", "failed",
                               "cancelled"};

std::string Time(int64_t ms) {
  if (ms <= 0) return "";
  std::time_t t = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%d %H:%M:%S", &tm);
  return std::string(buf) + " UTC";
}

// The attributes of a live page's body: which JSON LiveScript() polls, and
// how often.
std::string LiveAttrs(const std::string& page, const std::string& api, int refresh_s) {
  return " data-page=\"" + page + "\" data-api=\"" + EscapeHtml(api) + "\" data-refresh=\"" +
         std::to_string(refresh_s) + "\"";
}

// live_attrs (LiveAttrs) non-empty: the page updates itself with
// LiveScript(), so the reload is only the fallback for scripts off.
std::string Head(const std::string& title, int refresh_s, const std::string& live_attrs = "") {
  const bool live = !live_attrs.empty();
  std::string h = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">";
  if (refresh_s > 0) {
    const std::string meta =
        "<meta http-equiv=\"refresh\" content=\"" + std::to_string(refresh_s) + "\">";
    h += live ? "<noscript>" + meta + "</noscript>" : meta;
  }
  h += "<title>" + EscapeHtml(title) + "</title><style>"
       "body{font:14px system-ui,sans-serif;margin:1.5em;color:#222}"
       "table{border-collapse:collapse;margin:.5em 0 1.5em}"
       "th,td{border-bottom:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}"
       "th{background:#f4f4f4}code{font-size:12px}"
       ".bar{display:flex;width:220px;height:12px;background:#eee;border-radius:3px;"
       "overflow:hidden}.bar span{display:block;height:100%}"
       ".succeeded{background:#2e9d4a}.failed{background:#d33}.cancelled{background:#999}"
       ".running{background:#2f7bd8}.queued{background:#e0b030}.pending{background:#ccc}"
       ".st{padding:1px 6px;border-radius:3px;color:#fff;font-size:12px}"
       ".st.pending{color:#333}pre{background:#f7f7f7;padding:.5em;overflow:auto;max-height:40em}"
       "nav a{margin-right:1em}</style></head>";
  h += "<body" + live_attrs + ">"
       "<nav><a href=\"/\">fleetcal</a><a href=\"/metrics\">/metrics</a>"
       "<a href=\"/api/runs\">/api/runs</a></nav>\n";
  return h;
}

const char* kTail = "</body></html>\n";

std::string StateBadge(const std::string& state) {
  return "<span class=\"st " + EscapeHtml(state) + "\">" + EscapeHtml(state) + "</span>";
}

// A bar with one segment per state, in proportion to the counts.
std::string CountsBar(const json& counts) {
  int total = 0;
  for (const char* s : kStates) total += counts.value(s, 0);
  std::string out = "<div class=\"bar\" title=\"";
  for (const char* s : kStates) {
    if (counts.value(s, 0) > 0) out += std::string(s) + " " + std::to_string(counts.value(s, 0)) + " ";
  }
  out += "\">";
  if (total > 0) {
    for (const char* s : {"succeeded", "failed", "cancelled", "running", "queued", "pending"}) {
      int n = counts.value(s, 0);
      if (n == 0) continue;
      out += "<span class=\"" + std::string(s) + "\" style=\"width:" +
             Fmt("%.2f", 100.0 * n / total) + "%\"></span>";
    }
  }
  return out + "</div>";
}

std::string ProgressBar(double fraction, const std::string& cls) {
  fraction = std::clamp(fraction, 0.0, 1.0);
  return "<div class=\"bar\"><span class=\"" + cls + "\" style=\"width:" +
         Fmt("%.1f", 100 * fraction) + "%\"></span></div>";
}

std::string CountsText(const json& counts) {
  std::string out;
  for (const char* s : kStates) {
    int n = counts.value(s, 0);
    if (n == 0) continue;
    if (!out.empty()) out += " ";
    out += "<span class=\"count-" + std::string(s) + "\">" + s + "=" + std::to_string(n) +
           "</span>";
  }
  return out.empty() ? "-" : out;
}

std::string WorkersTable(const json& workers) {
  std::string h = "<h2>Workers (" + std::to_string(workers.size()) + ")</h2>";
  if (workers.empty()) return h + "<p>No worker is connected.</p>";
  h += "<table id=\"workers\"><tr><th>worker</th><th>host</th><th>device</th><th>slots</th>"
       "<th>running</th><th>last heartbeat</th></tr>";
  for (const auto& w : workers) {
    h += "<tr class=\"worker\" data-worker=\"" + EscapeHtml(Str(w["id"])) + "\"><td>" +
         EscapeHtml(Str(w["id"])) + (w.value("draining", false) ? " (draining)" : "") +
         "</td><td>" + EscapeHtml(Str(w["host"])) + "</td><td>" + EscapeHtml(Str(w["device"])) +
         "</td><td>" + std::to_string(w.value("slots", 0)) + "</td><td>" +
         std::to_string(w.value("running", 0)) + "</td><td>" +
         Fmt("%.1f s ago", w.value("last_heartbeat_age_s", 0.0)) + "</td></tr>";
  }
  return h + "</table>";
}

std::string SceneLinks(const json& scenes) {
  std::string out;
  for (const auto& s : scenes) {
    if (!out.empty()) out += ", ";
    out += "<a href=\"/scenes/" + EscapeHtml(Str(s)) + "\">" + EscapeHtml(Str(s)) + "</a>";
  }
  return out;
}

// The stage column: "align 40%" with a bar while running, the error after.
std::string StageCell(const json& j) {
  if (j.contains("stage")) {
    double p = j.value("progress", 0.0);
    return EscapeHtml(Str(j["stage"])) + " " + Fmt("%.0f%%", 100 * p) + ProgressBar(p, "running");
  }
  if (j.contains("error") && j["error"].is_string()) {
    std::string e = Str(j["error"]);
    if (e.size() > 120) e = e.substr(0, 120) + "...";
    return "<small>" + EscapeHtml(e) + "</small>";
  }
  return "";
}

}  // namespace

std::string PageHead(const std::string& title) { return Head(title, 0); }

std::string JobLink(const std::string& id) {
  return "<a href=\"/jobs/" + EscapeHtml(id) + "\">" + EscapeHtml(id) + "</a>";
}

std::string RenderTrendSvg(const json& trends, const std::string& metric) {
  // series name ("calibrated") -> points (run index, mean value)
  std::map<std::string, std::vector<std::pair<int, double>>> series;
  const json& runs = trends["runs"];
  for (size_t i = 0; i < runs.size(); ++i) {
    for (const auto& [key, v] : runs[i]["means"].items()) {
      const std::string suffix = "/" + metric;
      if (key.size() > suffix.size() &&
          key.compare(key.size() - suffix.size(), suffix.size(), suffix) == 0 &&
          v.is_number() && std::isfinite(v.get<double>())) {
        series[key.substr(0, key.size() - suffix.size())].push_back(
            {static_cast<int>(i), v.get<double>()});
      }
    }
  }
  const int w = 420, h = 160, pad = 36;
  std::string svg = "<svg class=\"trend\" data-metric=\"" + EscapeHtml(metric) +
                    "\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" + std::to_string(w) +
                    "\" height=\"" + std::to_string(h) + "\" viewBox=\"0 0 " + std::to_string(w) +
                    " " + std::to_string(h) + "\">";
  svg += "<text x=\"4\" y=\"14\" font-size=\"12\">" + EscapeHtml(metric) + " (mean over scenes)</text>";
  double lo = HUGE_VAL, hi = -HUGE_VAL;
  for (const auto& [name, pts] : series) {
    for (const auto& p : pts) lo = std::min(lo, p.second), hi = std::max(hi, p.second);
  }
  if (series.empty()) {
    return svg + "<text x=\"4\" y=\"40\" font-size=\"12\">no nightly runs yet</text></svg>";
  }
  if (hi - lo < 1e-12) hi = lo + 1, lo = lo - 1;
  const int n = std::max<int>(static_cast<int>(runs.size()) - 1, 1);
  auto X = [&](int i) { return pad + (w - 2 * pad) * static_cast<double>(i) / n; };
  auto Y = [&](double v) { return h - pad + (2 * pad - h) * (v - lo) / (hi - lo) * 1.0; };
  svg += "<line x1=\"" + std::to_string(pad) + "\" y1=\"" + std::to_string(h - pad) + "\" x2=\"" +
         std::to_string(w - pad) + "\" y2=\"" + std::to_string(h - pad) + "\" stroke=\"#999\"/>";
  svg += "<text x=\"2\" y=\"" + Fmt("%.0f", Y(hi) + 4) + "\" font-size=\"10\">" + Fmt("%.3g", hi) +
         "</text><text x=\"2\" y=\"" + Fmt("%.0f", Y(lo) + 4) + "\" font-size=\"10\">" +
         Fmt("%.3g", lo) + "</text>";
  const char* colors[] = {"#2e9d4a", "#2f7bd8", "#d33", "#e0b030"};
  int c = 0;
  for (const auto& [name, pts] : series) {
    const char* color = colors[c % 4];
    std::string path;
    for (const auto& p : pts) {
      path += (path.empty() ? "" : " ") + Fmt("%.1f", X(p.first)) + "," + Fmt("%.1f", Y(p.second));
    }
    svg += "<polyline class=\"series\" data-series=\"" + EscapeHtml(name) +
           "\" fill=\"none\" stroke=\"" + color + "\" stroke-width=\"2\" points=\"" + path + "\"/>";
    for (const auto& p : pts) {
      svg += "<circle cx=\"" + Fmt("%.1f", X(p.first)) + "\" cy=\"" + Fmt("%.1f", Y(p.second)) +
             "\" r=\"2.5\" fill=\"" + color + "\"/>";
    }
    svg += "<text x=\"" + std::to_string(w - pad - 90) + "\" y=\"" + std::to_string(14 + 12 * c) +
           "\" font-size=\"11\" fill=\"" + color + "\">" + EscapeHtml(name) + "</text>";
    ++c;
  }
  return svg + "</svg>";
}

std::string RenderIndexHtml(const json& runs, const json& trends, const Snapshot& live,
                            int refresh_s) {
  std::string h = Head("fleetcal", refresh_s, LiveAttrs("index", "/api/runs", refresh_s));
  h += "<h1>fleetcal scheduler</h1><p>workers connect to <code>" + EscapeHtml(live.endpoint) +
       "</code>; <span id=\"live-summary\">" + std::to_string(runs["running"].size()) +
       " jobs running, " + std::to_string(runs.value("ready", int64_t{0})) +
       " ready to dispatch</span></p>";
  // The table is always there (the script adds the rows of new runs to it).
  h += "<h2>Runs</h2><p id=\"no-runs\"" + std::string(runs["runs"].empty() ? "" : " hidden") +
       ">No runs yet: <code>fleetcal submit segments.txt</code>.</p>"
       "<table id=\"runs\"><thead><tr><th>run</th><th>tag</th><th>created</th><th>state</th>"
       "<th>progress</th><th>jobs by state</th></tr></thead><tbody id=\"run-rows\">";
  for (const auto& r : runs["runs"]) {
    const std::string id = Str(r["run"]);
    const json& counts = r["counts"];
    int done = counts.value("succeeded", 0) + counts.value("failed", 0) + counts.value("cancelled", 0);
    int total = r.value("jobs_total", 0);
    h += "<tr class=\"run\" data-run=\"" + EscapeHtml(id) + "\"><td><a href=\"/runs/" +
         EscapeHtml(id) + "\">" + EscapeHtml(id) + "</a></td><td>" + EscapeHtml(Str(r["tag"])) +
         "</td><td>" + Time(r.value("created", int64_t{0})) + "</td><td class=\"state\">" +
         StateBadge(Str(r["state"])) + "</td><td class=\"progress\">" + CountsBar(counts) +
         "<small>" + std::to_string(done) + "/" + std::to_string(total) +
         "</small></td><td class=\"counts\">" + CountsText(counts) + "</td></tr>";
  }
  h += "</tbody></table>" + RenderCompareForm(runs["runs"]);
  // Always present, so that the script can fill it when jobs start.
  h += "<h2>Running jobs</h2><table id=\"running\"><thead><tr><th>job</th><th>kind</th>"
       "<th>worker</th><th>attempt</th><th>stage</th></tr></thead><tbody id=\"running-jobs\">";
  for (const auto& j : runs["running"]) {
    const std::string id = Str(j["id"]);
    h += "<tr class=\"job\" data-job=\"" + EscapeHtml(id) + "\"><td>" + JobLink(id) + "</td><td>" +
         EscapeHtml(Str(j["kind"])) + "</td><td>" + EscapeHtml(Str(j["worker"])) + "</td><td>" +
         std::to_string(j.value("attempt", 0)) + "</td><td>" + StageCell(j) + "</td></tr>";
  }
  h += "</tbody></table>";
  h += WorkersTable(runs["workers"]);
  h += "<h2>Nightly trends</h2><div id=\"trends\">" + RenderTrendSvg(trends, "ate_m") +
       RenderTrendSvg(trends, "afe_pct") + "</div>";
  return h + LiveScript() + kTail;
}

std::string RenderRunHtml(const json& run, int refresh_s) {
  const std::string id = Str(run["run"]);
  const bool active = Str(run["state"]) == "active";
  // The live script polls this very page of the API (same filter and page).
  const JobPageQuery page = JobPageQueryOf(run.value("page", json::object()));
  const std::string query = page.QueryString(page.page);
  std::string h = active ? Head("run " + id, refresh_s,
                                LiveAttrs("run", "/api/runs/" + id + query, refresh_s))
                         : Head("run " + id, 0);
  h += "<h1>run <span id=\"run-id\">" + EscapeHtml(id) + "</span> <span id=\"run-state\">" +
       StateBadge(Str(run["state"])) + "</span></h1><p>tag '" + EscapeHtml(Str(run["tag"])) +
       "', created " + Time(run.value("created", int64_t{0})) + " &middot; <a href=\"/api/runs/" +
       EscapeHtml(id) + "\">JSON</a></p><div id=\"counts-bar\">" + CountsBar(run["counts"]) +
       "</div><p id=\"counts-text\">" + CountsText(run["counts"]) + "</p>";
  h += "<h2>Jobs (" + std::to_string(run.value("jobs_total", int64_t{0})) + ")</h2>" +
       RenderJobPageControls(id, run) + "<table id=\"jobs\"><tr><th>job</th><th>kind</th><th>scenes</th><th>state</th>"
       "<th>attempt</th><th>worker</th><th>stage / error</th></tr>";
  for (const auto& j : run["jobs"]) {
    const std::string jid = Str(j["id"]);
    h += "<tr class=\"job\" data-job=\"" + EscapeHtml(jid) + "\" data-state=\"" +
         EscapeHtml(Str(j["state"])) + "\"><td>" + JobLink(jid) + "</td><td>" +
         EscapeHtml(Str(j["kind"])) + "</td><td>" + SceneLinks(j["scenes"]) +
         "</td><td class=\"state\">" + StateBadge(Str(j["state"])) + "</td><td class=\"attempt\">" +
         std::to_string(j.value("attempt", 0)) + "</td><td class=\"worker\">" +
         EscapeHtml(Str(j["worker"])) + "</td><td class=\"stage\">" + StageCell(j) + "</td></tr>";
  }
  h += "</table>";
  h += WorkersTable(run["workers"]);
  return h + (active ? LiveScript() : std::string()) + kTail;
}

std::string RenderJobHtml(const json& j, int refresh_s) {
  const std::string id = Str(j["id"]);
  const std::string state = Str(j["state"]);
  const bool live = state == "pending" || state == "queued" || state == "running";
  std::string h = Head("job " + id, live ? refresh_s : 0);
  h += "<h1>job " + EscapeHtml(id) + " " + StateBadge(state) + "</h1><p>run <a href=\"/runs/" +
       EscapeHtml(Str(j["run"])) + "\">" + EscapeHtml(Str(j["run"])) + "</a>, kind " +
       EscapeHtml(Str(j["kind"])) + ", scenes " + SceneLinks(j["scenes"]) + ", attempt " +
       std::to_string(j.value("attempt", 0)) + " of " + std::to_string(j.value("max_attempts", 0)) +
       (j["worker"].is_string() ? ", on " + EscapeHtml(Str(j["worker"])) : std::string()) +
       " &middot; <a href=\"/api/jobs/" + EscapeHtml(id) + "\">JSON</a></p>";
  const std::string stage = StageCell(j);
  if (!stage.empty()) h += "<p>" + stage + "</p>";
  if (!j["artifacts"].empty()) {
    h += "<h2>Artifacts</h2><table id=\"artifacts\"><tr><th>name</th><th>kind</th><th>bytes</th>"
         "<th>sha256</th></tr>";
    for (const auto& a : j["artifacts"]) {
      h += "<tr><td><a href=\"" + EscapeHtml(Str(a["url"])) + "\">" + EscapeHtml(Str(a["name"])) +
           "</a></td><td>" + EscapeHtml(Str(a["kind"])) + "</td><td>" +
           std::to_string(a.value("bytes", int64_t{0})) + "</td><td><code>" +
           EscapeHtml(Str(a["sha256"])) + "</code></td></tr>";
    }
    h += "</table>";
  }
  if (j.contains("trajectories")) h += RenderTrajectorySection(j["trajectories"]);
  if (j.contains("cloud")) h += RenderPointCloudSection(j["cloud"]);
  h += "<h2>Events</h2><table id=\"events\">";
  for (const auto& e : j["events"]) {
    h += "<tr><td>" + Time(e.value("time", int64_t{0})) + "</td><td>" + EscapeHtml(Str(e["what"])) +
         "</td></tr>";
  }
  h += "</table><h2>Log</h2>";
  if (j.value("logs_omitted", 0) > 0) {
    h += "<p>" + std::to_string(j.value("logs_omitted", 0)) +
         " earlier lines omitted: <code>fleetcal logs " + EscapeHtml(id) + "</code></p>";
  }
  h += "<pre id=\"log\">";
  for (const auto& l : j["logs"]) {
    h += "[" + std::to_string(l.value("attempt", 0)) + "] " + EscapeHtml(Str(l["line"])) + "\n";
  }
  return h + "</pre>" + kTail;
}

std::string RenderSceneHtml(const json& s) {
  const std::string id = Str(s["scene"]);
  std::string h = Head("scene " + id, 0);
  h += "<h1>scene " + EscapeHtml(id) + "</h1><p><code>" + EscapeHtml(Str(s["path"])) +
       "</code> &middot; <a href=\"/api/scenes/" + EscapeHtml(id) + "\">JSON</a></p>";
  h += RenderEvaluationTable(s["compare"]);
  h += RenderTrajectorySection(s["trajectories"]);
  h += RenderPointCloudSection(s["cloud"]);
  h += RenderCalibrationTable(s["calibration"]);
  if (s.contains("other") && !s["other"].empty()) {
    h += "<h2>Other metrics</h2><table id=\"other-metrics\"><tr><th>variant</th><th>metric</th>"
         "<th>value</th></tr>";
    for (const auto& m : s["other"]) {
      h += "<tr><td>" + EscapeHtml(Str(m["variant"])) + "</td><td>" + EscapeHtml(Str(m["name"])) +
           "</td><td>" + MetricCell(m["value"]) + "</td></tr>";
    }
    h += "</table>";
  }
  h += "<h2>Adapter</h2>";
  if (s["adapter"].is_object()) {
    const json& a = s["adapter"];
    h += "<p><a id=\"adapter\" href=\"" + EscapeHtml(Str(a["url"])) + "\">download " +
         EscapeHtml(Str(a["name"])) + "</a> (" + std::to_string(a.value("bytes", int64_t{0})) +
         " bytes, from job " + JobLink(Str(a["job"])) + "; SHA-256 <code>" +
         EscapeHtml(Str(a["sha256"])) + "</code>, verified before it is sent)</p>";
  } else {
    h += "<p>No adapter yet.</p>";
  }
  return h + kTail;
}

std::string RenderErrorHtml(int http_status, const std::string& message) {
  return Head("error " + std::to_string(http_status), 0) + "<h1>" + std::to_string(http_status) +
         "</h1><p>" + EscapeHtml(message) + "</p>" + kTail;
}

}  // namespace fleetcal::scheduler::web
