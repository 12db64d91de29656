// The compare page: per scene and metric the two runs' values, the change
// and the verdict of the nightly tolerances, and per metric a bar per scene
// and variant showing the change (left: better, right: worse; red where it
// exceeds the tolerances). Plus the index page's form that opens it.
#include <algorithm>
#include <cmath>

#include "scheduler/web_page.h"

namespace fleetcal::scheduler::web {

namespace {

struct MetricLabel {
  const char* key;
  const char* title;
};
const MetricLabel kMetrics[] = {{"ate_m", "ATE (m)"},
                                {"afe_pct", "AFE (%)"},
                                {"point_err", "pairwise point error"}};

// One chart per metric: a bar from the zero line to each delta (B - A).
std::string DeltaBars(const json& rows, const MetricLabel& metric) {
  std::vector<const json*> mine;
  double reach = 0;
  for (const auto& r : rows) {
    if (r["metric"] != metric.key) continue;
    mine.push_back(&r);
    reach = std::max(reach, std::fabs(r["delta"].get<double>()));
  }
  if (mine.empty()) return "";
  if (reach <= 0) reach = 1;
  const int w = 760, label_w = 230, value_w = 90, row_h = 18, top = 22;
  const int h = top + row_h * static_cast<int>(mine.size()) + 8;
  const double zero = label_w + (w - label_w - value_w) / 2.0, half = (w - label_w - value_w) / 2.0 - 4;
  std::string svg = "<svg class=\"delta-bars\" data-metric=\"" + std::string(metric.key) +
                    "\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" + std::to_string(w) +
                    "\" height=\"" + std::to_string(h) + "\"><text x=\"4\" y=\"14\" font-size=\"12\">" +
                    EscapeHtml(metric.title) + ": B - A (left of the line: B better)</text>"
                    "<line x1=\"" + Fmt("%.1f", zero) + "\" y1=\"" + std::to_string(top - 4) + "\" x2=\"" +
                    Fmt("%.1f", zero) + "\" y2=\"" + std::to_string(h - 4) + "\" stroke=\"#666\"/>";
  int k = 0;
  for (const json* r : mine) {
    const double d = (*r)["delta"].get<double>(), y = top + row_h * k++;
    const double len = half * std::fabs(d) / reach;
    const bool passes = (*r)["passes"].get<bool>();
    const char* color = !passes ? "#d33" : d < 0 ? "#2e9d4a" : "#aaa";
    const std::string label = Str((*r)["scene"]) + " " + Str((*r)["variant"]);
    svg += "<text x=\"4\" y=\"" + Fmt("%.1f", y + 12) + "\" font-size=\"11\">" + EscapeHtml(label) +
           "</text><rect class=\"delta\" data-scene=\"" + EscapeHtml(Str((*r)["scene"])) +
           "\" data-variant=\"" + EscapeHtml(Str((*r)["variant"])) + "\" data-passes=\"" +
           (passes ? "true" : "false") + "\" x=\"" + Fmt("%.2f", d < 0 ? zero - len : zero) + "\" y=\"" +
           Fmt("%.1f", y + 2) + "\" width=\"" + Fmt("%.2f", std::max(len, 0.5)) + "\" height=\"" +
           std::to_string(row_h - 5) + "\" fill=\"" + color + "\"><title>" + EscapeHtml(label) +
           Fmt(": %+.4g", d) + "</title></rect><text x=\"" + std::to_string(w - value_w + 6) + "\" y=\"" +
           Fmt("%.1f", y + 12) + "\" font-size=\"11\">" + Fmt("%+.4g", d) + "</text>";
  }
  return svg + "</svg>";
}

std::string SceneList(const json& scenes) {
  std::string out;
  for (const auto& s : scenes) {
    out += (out.empty() ? "" : ", ") + std::string("<a href=\"/scenes/") + EscapeHtml(Str(s)) + "\">" +
           EscapeHtml(Str(s)) + "</a>";
  }
  return out;
}

}  // namespace

std::string RenderCompareHtml(const json& c) {
  const std::string a = EscapeHtml(Str(c["run_a"])), b = EscapeHtml(Str(c["run_b"]));
  std::string h = PageHead("compare " + Str(c["run_a"]) + " " + Str(c["run_b"]));
  const json& t = c["thresholds"];
  h += "<h1>compare runs</h1><p>A: <a href=\"/runs/" + a + "\">" + a + "</a> (tag '" +
       EscapeHtml(Str(c["tag_a"])) + "'), B: <a href=\"/runs/" + b + "\">" + b + "</a> (tag '" +
       EscapeHtml(Str(c["tag_b"])) + "') &middot; <a href=\"/api/compare?a=" + a + "&amp;b=" + b +
       "\">JSON</a></p><p>B regresses on a metric when it is worse than A by more than " +
       Fmt("%g%%", 100 * t.value("relative", 0.0)) + " and by more than the absolute tolerance (ATE " +
       Fmt("%g m", t.value("abs_ate_m", 0.0)) + ", AFE " + Fmt("%g points", t.value("abs_afe_pct", 0.0)) +
       ", point error " + Fmt("%g", t.value("abs_point_err", 0.0)) + "), the nightly's gate.</p>";
  int failing = 0;
  for (const auto& r : c["metrics"]) failing += r["passes"].get<bool>() ? 0 : 1;
  h += std::string("<p id=\"verdict\" class=\"") + (failing ? "regression" : "ok") + "\"><b>" +
       (c["metrics"].empty() ? std::string("No scene and metric in both runs.")
        : failing ? std::to_string(failing) + " metric(s) regress from A to B."
                  : std::string("B passes the tolerances on every metric.")) +
       "</b></p>";
  if (!c["metrics"].empty()) {
    h += "<table id=\"comparison\"><tr><th>scene</th><th>variant</th><th>metric</th><th>A</th>"
         "<th>B</th><th>B - A</th><th>change</th><th>verdict</th></tr>";
    for (const auto& r : c["metrics"]) {
      const double va = r["a"].get<double>(), d = r["delta"].get<double>();
      const bool passes = r["passes"].get<bool>();
      h += "<tr class=\"metric" + std::string(passes ? "" : " regression") + "\" data-scene=\"" +
           EscapeHtml(Str(r["scene"])) + "\" data-variant=\"" + EscapeHtml(Str(r["variant"])) +
           "\" data-metric=\"" + EscapeHtml(Str(r["metric"])) + "\"><td><a href=\"/scenes/" +
           EscapeHtml(Str(r["scene"])) + "\">" + EscapeHtml(Str(r["scene"])) + "</a></td><td>" +
           EscapeHtml(Str(r["variant"])) + "</td><td><code>" + EscapeHtml(Str(r["metric"])) +
           "</code></td><td>" + MetricCell(r["a"]) + "</td><td>" + MetricCell(r["b"]) + "</td><td>" +
           Fmt("%+.4g", d) + "</td><td>" + (va != 0 ? Fmt("%+.1f%%", 100 * d / std::fabs(va)) : "-") +
           "</td><td class=\"verdict\">" +
           (passes ? "<span class=\"st succeeded\">ok</span>" : "<span class=\"st failed\">REGRESSION</span>") +
           "</td></tr>";
    }
    h += "</table><h2>Change per scene</h2>";
    for (const auto& m : kMetrics) h += "<div>" + DeltaBars(c["metrics"], m) + "</div>";
  }
  if (!c["only_in_a"].empty()) h += "<p id=\"only-in-a\">Only in A: " + SceneList(c["only_in_a"]) + "</p>";
  if (!c["only_in_b"].empty()) h += "<p id=\"only-in-b\">Only in B: " + SceneList(c["only_in_b"]) + "</p>";
  return h + "</body></html>\n";
}

std::string RenderCompareForm(const json& runs) {
  if (runs.size() < 2) return "";
  auto select = [&](const char* name, size_t preselect) {
    std::string s = "<select name=\"" + std::string(name) + "\">";
    for (size_t i = 0; i < runs.size(); ++i) {
      const std::string id = EscapeHtml(Str(runs[i]["run"]));
      s += "<option value=\"" + id + "\"" + (i == preselect ? " selected" : "") + ">" + id + " (" +
           EscapeHtml(Str(runs[i]["tag"])) + ")</option>";
    }
    return s + "</select>";
  };
  // Newest first: B the newest run, A the one before it.
  return "<form id=\"compare-form\" action=\"/compare\" method=\"get\">Compare run A " + select("a", 1) +
         " with run B " + select("b", 0) + " <button type=\"submit\">compare</button></form>";
}

}  // namespace fleetcal::scheduler::web
