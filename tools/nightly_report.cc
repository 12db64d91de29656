#include "tools/nightly_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "scheduler/html_text.h"
#include "scheduler/trajectory_view.h"

namespace fleetcal::tools {

std::string HtmlEscape(const std::string& s) { return scheduler::web::EscapeHtml(s); }

namespace {

std::string Num(double v, int digits = 3) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

const double* Get(const std::map<std::string, double>& m, const std::string& k) {
  auto it = m.find(k);
  return it == m.end() ? nullptr : &it->second;
}

double AbsThreshold(const RegressionThresholds& t, const std::string& metric) {
  if (metric == "ate_m") return t.abs_ate_m;
  if (metric == "point_err") return t.abs_point_err;
  return t.abs_afe_pct;
}

bool Worse(double before, double now, double rel, double abs) {
  double d = now - before;
  return std::isfinite(before) && std::isfinite(now) && d > abs && d > rel * std::fabs(before);
}

// A bar chart of one metric per scene, pretrained next to calibrated.
std::string BarChart(const NightlySnapshot& s, const std::string& metric, const std::string& title) {
  const int w = 640, h = 220, left = 50, bottom = 40, top = 24;
  double vmax = 0;
  for (const auto& sc : s.scenes) {
    for (const auto* m : {Get(sc.pretrained, metric), Get(sc.calibrated, metric)})
      if (m && std::isfinite(*m)) vmax = std::max(vmax, *m);
  }
  if (vmax <= 0) vmax = 1;
  std::ostringstream o;
  o << "<svg xmlns='http://www.w3.org/2000/svg' width='" << w << "' height='" << h << "' role='img' aria-label='"
    << HtmlEscape(title) << "'>";
  o << "<text x='" << left << "' y='16' font-size='13'>" << HtmlEscape(title) << "</text>";
  o << "<line x1='" << left << "' y1='" << h - bottom << "' x2='" << w - 10 << "' y2='" << h - bottom
    << "' stroke='#444'/>";
  o << "<text x='4' y='" << top + 10 << "' font-size='10'>" << Num(vmax) << "</text>";
  size_t n = std::max<size_t>(1, s.scenes.size());
  double slot = double(w - left - 20) / n;
  for (size_t i = 0; i < s.scenes.size(); ++i) {
    const auto& sc = s.scenes[i];
    double x0 = left + i * slot + slot * 0.1;
    double bw = slot * 0.38;
    int k = 0;
    for (const auto* m : {Get(sc.pretrained, metric), Get(sc.calibrated, metric)}) {
      if (m && std::isfinite(*m)) {
        double bh = (*m / vmax) * (h - bottom - top);
        o << "<rect x='" << Num(x0 + k * bw, 1) << "' y='" << Num(h - bottom - bh, 1) << "' width='" << Num(bw, 1)
          << "' height='" << Num(bh, 1) << "' fill='" << (k ? "#2a7" : "#aaa") << "'><title>"
          << HtmlEscape(sc.scene) << (k ? " calibrated " : " pretrained ") << Num(*m, 4) << "</title></rect>";
      }
      ++k;
    }
    o << "<text x='" << Num(x0, 1) << "' y='" << h - bottom + 14 << "' font-size='10'>" << HtmlEscape(sc.scene.substr(0, 14))
      << "</text>";
  }
  o << "<text x='" << w - 200 << "' y='16' font-size='11' fill='#888'>grey: pretrained</text>";
  o << "<text x='" << w - 100 << "' y='16' font-size='11' fill='#2a7'>green: calibrated</text>";
  o << "</svg>";
  return o.str();
}

// Median calibrated ATE over the nightlies, oldest first.
std::string TrendChart(const std::vector<NightlySnapshot>& runs) {
  const int w = 640, h = 200, left = 50, bottom = 30, top = 24;
  std::vector<double> ys;
  for (const auto& r : runs) {
    std::vector<double> v;
    for (const auto& sc : r.scenes)
      if (auto* m = Get(sc.calibrated, "ate_m")) v.push_back(*m);
    if (v.empty()) {
      ys.push_back(NAN);
      continue;
    }
    std::sort(v.begin(), v.end());
    ys.push_back(v[v.size() / 2]);
  }
  double vmax = 0;
  for (double y : ys)
    if (std::isfinite(y)) vmax = std::max(vmax, y);
  if (vmax <= 0) vmax = 1;
  std::ostringstream o;
  o << "<svg xmlns='http://www.w3.org/2000/svg' width='" << w << "' height='" << h
    << "' role='img' aria-label='trend'><text x='" << left
    << "' y='16' font-size='13'>Median calibrated ATE (m) over nightlies</text>";
  o << "<text x='4' y='" << top + 10 << "' font-size='10'>" << Num(vmax) << "</text>";
  std::string pts;
  for (size_t i = 0; i < ys.size(); ++i) {
    if (!std::isfinite(ys[i])) continue;
    double x = left + (ys.size() == 1 ? 0.5 : double(i) / (ys.size() - 1)) * (w - left - 20);
    double y = h - bottom - ys[i] / vmax * (h - bottom - top);
    pts += Num(x, 1) + "," + Num(y, 1) + " ";
    o << "<circle cx='" << Num(x, 1) << "' cy='" << Num(y, 1) << "' r='3' fill='#27a'><title>" << HtmlEscape(runs[i].run)
      << " " << Num(ys[i], 4) << "</title></circle>";
  }
  o << "<polyline fill='none' stroke='#27a' points='" << pts << "'/></svg>";
  return o.str();
}

// The scene page's trajectory view of each scene with a finding: what the
// regressed self-calibration did to the camera path.
std::string RegressedTrajectories(const NightlySnapshot& current, const std::vector<Finding>& findings) {
  std::set<std::string> regressed;
  for (const auto& f : findings) regressed.insert(f.scene);
  if (regressed.empty()) return "";
  std::ostringstream o;
  o << "<h2>Trajectories of the regressed scenes</h2>";
  for (const auto& sc : current.scenes) {
    if (!regressed.count(sc.scene)) continue;
    o << "<section class='regressed-trajectory' data-scene='" << HtmlEscape(sc.scene) << "'><h3>"
      << HtmlEscape(sc.scene) << "</h3>";
    if (sc.trajectories.is_object()) {
      o << scheduler::web::RenderTrajectorySection(sc.trajectories, /*job_link=*/false);
    } else {
      o << "<p>No trajectories: the scene's evaluate job stored none, or they could not be read.</p>";
    }
    o << "</section>";
  }
  return o.str();
}

}  // namespace

bool IsRegression(const std::string& metric, double before, double now,
                  const RegressionThresholds& t) {
  return Worse(before, now, t.relative, AbsThreshold(t, metric));
}

NightlySnapshot SnapshotFromStatus(const nlohmann::json& status) {
  NightlySnapshot s;
  s.run = status.value("run", std::string());
  s.created_ms = status.value("created", int64_t{0});
  std::map<std::string, SceneResult> by_scene;
  for (const auto& m : status.value("metrics", nlohmann::json::array())) {
    std::string scene = m.value("scene", std::string());
    std::string variant = m.value("variant", std::string());
    auto& sr = by_scene[scene];
    sr.scene = scene;
    if (variant == "pretrained") sr.pretrained[m["name"]] = m["value"].get<double>();
    if (variant == "calibrated") sr.calibrated[m["name"]] = m["value"].get<double>();
  }
  for (auto& [k, v] : by_scene)
    if (!v.pretrained.empty() || !v.calibrated.empty()) s.scenes.push_back(v);
  return s;
}

const SceneResult* NightlySnapshot::Find(const std::string& scene) const {
  for (const auto& s : scenes)
    if (s.scene == scene) return &s;
  return nullptr;
}

std::string Finding::ToString() const {
  return scene + ": " + metric + " " + Num(before, 4) + " -> " + Num(now, 4) + " (worse than " +
         (versus == "pretrained" ? "the pretrained model" : "the last nightly") + ")";
}

std::vector<Finding> FindRegressions(const NightlySnapshot& current, const NightlySnapshot* previous,
                                     const RegressionThresholds& t) {
  std::vector<Finding> out;
  for (const auto& sc : current.scenes) {
    for (const std::string metric : {"ate_m", "afe_pct", "point_err"}) {
      const double* now = Get(sc.calibrated, metric);
      if (!now) continue;
      if (previous) {
        if (const SceneResult* prev = previous->Find(sc.scene)) {
          if (const double* before = Get(prev->calibrated, metric);
              before && IsRegression(metric, *before, *now, t))
            out.push_back({sc.scene, metric, "last_nightly", *before, *now});
        }
      }
      if (t.versus_pretrained) {
        if (const double* pre = Get(sc.pretrained, metric);
            pre && IsRegression(metric, *pre, *now, t))
          out.push_back({sc.scene, metric, "pretrained", *pre, *now});
      }
    }
  }
  return out;
}

int ReferenceNightly(const std::vector<NightlySnapshot>& runs, const RegressionThresholds& thresholds) {
  int reference = -1;
  for (size_t i = 0; i < runs.size(); ++i) {
    const NightlySnapshot* ref = reference >= 0 ? &runs[size_t(reference)] : nullptr;
    if (FindRegressions(runs[i], ref, thresholds).empty()) reference = static_cast<int>(i);
  }
  return reference;
}

nlohmann::json NightlySummaryJson(const NightlySnapshot& current, const NightlySnapshot* previous,
                                  const std::vector<Finding>& findings) {
  nlohmann::json j;
  j["run"] = current.run;
  j["previous_run"] = previous ? nlohmann::json(previous->run) : nlohmann::json(nullptr);
  j["regression"] = !findings.empty();
  j["findings"] = nlohmann::json::array();
  for (const auto& f : findings)
    j["findings"].push_back({{"scene", f.scene}, {"metric", f.metric}, {"versus", f.versus},
                             {"before", f.before}, {"now", f.now}});
  j["scenes"] = nlohmann::json::array();
  for (const auto& sc : current.scenes)
    j["scenes"].push_back({{"scene", sc.scene}, {"pretrained", sc.pretrained}, {"calibrated", sc.calibrated}});
  return j;
}

std::string RenderNightlyHtml(const NightlySnapshot& current, const NightlySnapshot* previous,
                              const std::vector<NightlySnapshot>& history,
                              const std::vector<Finding>& findings, const std::string& extra_html) {
  std::ostringstream o;
  o << "<!DOCTYPE html><html><head><meta charset='utf-8'><title>fleetcal nightly " << HtmlEscape(current.run)
    << "</title><style>body{font-family:sans-serif;margin:24px}table{border-collapse:collapse}"
       "td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}td:first-child{text-align:left}"
       ".bad{background:#fdd}.ok{color:#2a7}</style></head><body>";
  o << "<h1>fleetcal nightly " << HtmlEscape(current.run) << "</h1>";
  o << "<p>Compared with " << (previous ? "nightly " + HtmlEscape(previous->run) : std::string("no earlier nightly"))
    << " and with the pretrained model.</p>";
  if (findings.empty()) {
    o << "<p class='ok' id='verdict'>No regression.</p>";
  } else {
    o << "<p id='verdict'><b>" << findings.size() << " regression(s):</b></p><ul>";
    for (const auto& f : findings) o << "<li>" << HtmlEscape(f.ToString()) << "</li>";
    o << "</ul>";
  }
  o << extra_html;
  o << "<table><tr><th>scene</th><th>ATE pretrained (m)</th><th>ATE calibrated (m)</th><th>ATE last nightly (m)</th>"
       "<th>AFE pretrained (%)</th><th>AFE calibrated (%)</th><th>point error pretrained</th>"
       "<th>point error calibrated</th></tr>";
  for (const auto& sc : current.scenes) {
    bool bad = std::any_of(findings.begin(), findings.end(), [&](const Finding& f) { return f.scene == sc.scene; });
    const SceneResult* prev = previous ? previous->Find(sc.scene) : nullptr;
    auto cell = [](const std::map<std::string, double>* m, const char* k) {
      if (!m) return std::string("—");
      const double* v = Get(*m, k);
      return v ? Num(*v, 4) : std::string("—");
    };
    o << "<tr" << (bad ? " class='bad'" : "") << "><td>" << HtmlEscape(sc.scene) << "</td><td>" << cell(&sc.pretrained, "ate_m")
      << "</td><td>" << cell(&sc.calibrated, "ate_m") << "</td><td>" << cell(prev ? &prev->calibrated : nullptr, "ate_m")
      << "</td><td>" << cell(&sc.pretrained, "afe_pct") << "</td><td>" << cell(&sc.calibrated, "afe_pct")
      << "</td><td>" << cell(&sc.pretrained, "point_err") << "</td><td>" << cell(&sc.calibrated, "point_err")
      << "</td></tr>";
  }
  o << "</table>";
  o << "<h2>Metrics per scene</h2>" << BarChart(current, "ate_m", "ATE (m) per scene") << "<br>"
    << BarChart(current, "afe_pct", "AFE (%) per scene") << "<br>"
    << BarChart(current, "point_err", "Pairwise point error per scene");
  std::vector<NightlySnapshot> trend = history;
  trend.push_back(current);
  o << "<h2>Trend</h2>" << TrendChart(trend);
  o << RegressedTrajectories(current, findings) << "</body></html>\n";
  return o.str();
}

}  // namespace fleetcal::tools
