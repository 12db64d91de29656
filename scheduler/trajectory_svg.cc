// The trajectory plot of the scene and evaluate-job pages: a top-down view
// (the x-z plane; cameras look and drive along +z, OpenCV axes) of the ground
// truth and the aligned estimates, and beneath it each estimate's position
// error per frame. Server-rendered SVG, so it shows without scripts.
//
// The polylines carry metres: they sit in a group whose transform maps
// metres to pixels (z to the right, x down, which is the view from above with
// y pointing down), so a reader, or a test, reads the aligned centres
// straight from the points attribute.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "scheduler/trajectory_view.h"
#include "scheduler/html_text.h"

namespace fleetcal::scheduler::web {

using nlohmann::json;

namespace {

struct Series {
  const char* key;    // data-series
  const char* label;  // legend
  const char* color;
};
const Series kGt = {"gt", "ground truth", "#222"};
const Series kEstimates[] = {{"pretrained", "pretrained", "#d33"},
                             {"calibrated", "self-calibrated", "#2e9d4a"}};

// A round tick step (1, 2 or 5 times a power of ten) giving about 5 ticks.
double TickStep(double range) {
  const double raw = std::max(range, 1e-9) / 5;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0}) {
    if (m * p >= raw) return m * p;
  }
  return 10 * p;
}

// Bounds of every drawn centre in the plane (z, x).
struct Bounds {
  double z0 = HUGE_VAL, z1 = -HUGE_VAL, x0 = HUGE_VAL, x1 = -HUGE_VAL;
  void Add(const json& p) {
    z0 = std::min(z0, p[2].get<double>()), z1 = std::max(z1, p[2].get<double>());
    x0 = std::min(x0, p[0].get<double>()), x1 = std::max(x1, p[0].get<double>());
  }
};

std::string PolylineMetres(const json& centres, const Series& s) {
  std::string pts;
  for (const auto& p : centres) {
    if (!pts.empty()) pts += ' ';
    pts += Fmt("%.4f", p[2].get<double>()) + "," + Fmt("%.4f", p[0].get<double>());
  }
  return "<polyline class=\"trajectory\" data-series=\"" + std::string(s.key) +
         "\" fill=\"none\" stroke=\"" + s.color + "\" stroke-width=\"2\" "
         "vector-effect=\"non-scaling-stroke\" points=\"" + pts + "\"/>";
}

// Ticks and labels in metres along both axes of the plan view.
std::string PlanAxes(const Bounds& b, double scale, int pad, int w, int h) {
  std::string out;
  const double step = TickStep(std::max(b.z1 - b.z0, b.x1 - b.x0));
  for (double z = std::ceil(b.z0 / step) * step; z <= b.z1 + 1e-9; z += step) {
    const double px = pad + (z - b.z0) * scale;
    out += "<line x1=\"" + Fmt("%.1f", px) + "\" y1=\"" + std::to_string(pad) + "\" x2=\"" +
           Fmt("%.1f", px) + "\" y2=\"" + std::to_string(h - pad) + "\" stroke=\"#eee\"/>"
           "<text x=\"" + Fmt("%.1f", px) + "\" y=\"" + std::to_string(h - pad + 14) +
           "\" font-size=\"10\" text-anchor=\"middle\">" + Fmt("%g", z) + "</text>";
  }
  for (double x = std::ceil(b.x0 / step) * step; x <= b.x1 + 1e-9; x += step) {
    const double py = pad + (x - b.x0) * scale;
    out += "<line x1=\"" + std::to_string(pad) + "\" y1=\"" + Fmt("%.1f", py) + "\" x2=\"" +
           std::to_string(w - pad) + "\" y2=\"" + Fmt("%.1f", py) + "\" stroke=\"#eee\"/>"
           "<text x=\"" + std::to_string(pad - 4) + "\" y=\"" + Fmt("%.1f", py + 3) +
           "\" font-size=\"10\" text-anchor=\"end\">" + Fmt("%g", x) + "</text>";
  }
  out += "<text x=\"" + std::to_string(w - pad) + "\" y=\"" + std::to_string(h - 4) +
         "\" font-size=\"11\" text-anchor=\"end\">z (m), direction of travel &#8594;</text>"
         "<text x=\"4\" y=\"12\" font-size=\"11\">x (m) &#8595;</text>";
  return out;
}

std::string Legend(const json& variants, int x, int y) {
  std::string out;
  auto item = [&](const Series& s, const std::string& text) {
    out += "<line x1=\"" + std::to_string(x) + "\" y1=\"" + std::to_string(y) + "\" x2=\"" +
           std::to_string(x + 18) + "\" y2=\"" + std::to_string(y) + "\" stroke=\"" + s.color +
           "\" stroke-width=\"2\"/><text class=\"legend\" x=\"" + std::to_string(x + 24) +
           "\" y=\"" + std::to_string(y + 4) + "\" font-size=\"11\">" + EscapeHtml(text) + "</text>";
    y += 15;
  };
  item(kGt, kGt.label);
  for (const Series& s : kEstimates) {
    if (!variants.contains(s.key)) continue;
    const json& v = variants[s.key];
    item(s, v.contains("ate_m") ? std::string(s.label) + Fmt(", ATE %.3f m", v["ate_m"].get<double>())
                                : std::string(s.label) + ": " + v.value("error", std::string("-")));
  }
  return out;
}

std::string PlanSvg(const json& view) {
  Bounds b;
  for (const auto& p : view["gt"]) b.Add(p);
  for (const auto& [name, v] : view["variants"].items()) {
    if (v.contains("centres")) {
      for (const auto& p : v["centres"]) b.Add(p);
    }
  }
  const int w = 760, pad = 36, legend_w = 190;
  const double span_z = std::max(b.z1 - b.z0, 1e-6), span_x = std::max(b.x1 - b.x0, 1e-6);
  const double scale = std::min((w - 2 * pad - legend_w) / span_z, 360.0 / span_x);
  const int h = static_cast<int>(std::max(span_x * scale, 120.0)) + 2 * pad;
  std::string svg = "<svg class=\"trajectory-plan plan\" xmlns=\"http://www.w3.org/2000/svg\" "
                    "width=\"" + std::to_string(w) + "\" height=\"" + std::to_string(h) +
                    "\" viewBox=\"0 0 " + std::to_string(w) + " " + std::to_string(h) + "\">";
  svg += PlanAxes(b, scale, pad, w - legend_w, h);
  svg += "<g transform=\"translate(" + Fmt("%.3f", pad - b.z0 * scale) + " " +
         Fmt("%.3f", pad - b.x0 * scale) + ") scale(" + Fmt("%.6f", scale) + ")\">";
  svg += PolylineMetres(view["gt"], kGt);
  for (const Series& s : kEstimates) {
    if (view["variants"].contains(s.key) && view["variants"][s.key].contains("centres")) {
      svg += PolylineMetres(view["variants"][s.key]["centres"], s);
    }
  }
  svg += "</g>" + Legend(view["variants"], w - legend_w + 10, pad);
  return svg + "</svg>";
}

// Position error per frame, metres, one line per estimate.
std::string ErrorSvg(const json& view) {
  double hi = 0;
  for (const auto& [name, v] : view["variants"].items()) {
    if (v.contains("errors")) {
      for (const auto& e : v["errors"]) hi = std::max(hi, e.get<double>());
    }
  }
  hi = hi > 0 ? hi * 1.1 : 1;
  const int w = 760, h = 150, pad = 36;
  const int n = std::max<int>(view.value("frames", 0) - 1, 1);
  auto X = [&](size_t k) { return pad + (w - 2 * pad - 154) * static_cast<double>(k) / n; };
  auto Y = [&](double e) { return h - pad - (h - 2 * pad) * e / hi; };
  std::string svg = "<svg class=\"position-error\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" +
                    std::to_string(w) + "\" height=\"" + std::to_string(h) + "\">";
  svg += "<text x=\"4\" y=\"14\" font-size=\"11\">position error after alignment (m) per frame</text>"
         "<line x1=\"" + std::to_string(pad) + "\" y1=\"" + Fmt("%.1f", Y(0)) + "\" x2=\"" +
         Fmt("%.1f", X(n)) + "\" y2=\"" + Fmt("%.1f", Y(0)) + "\" stroke=\"#999\"/>"
         "<text x=\"" + std::to_string(pad - 4) + "\" y=\"" + Fmt("%.1f", Y(0) + 3) +
         "\" font-size=\"10\" text-anchor=\"end\">0</text><text x=\"" + std::to_string(pad - 4) +
         "\" y=\"" + Fmt("%.1f", Y(hi) + 3) + "\" font-size=\"10\" text-anchor=\"end\">" +
         Fmt("%.3g", hi) + "</text><text x=\"" + Fmt("%.1f", X(n)) + "\" y=\"" +
         std::to_string(h - pad + 14) + "\" font-size=\"10\" text-anchor=\"end\">frame " +
         std::to_string(n) + "</text>";
  int row = 0;
  for (const Series& s : kEstimates) {
    if (!view["variants"].contains(s.key) || !view["variants"][s.key].contains("errors")) continue;
    std::string pts;
    const json& errors = view["variants"][s.key]["errors"];
    for (size_t k = 0; k < errors.size(); ++k) {
      pts += (pts.empty() ? "" : " ") + Fmt("%.1f", X(k)) + "," + Fmt("%.1f", Y(errors[k].get<double>()));
    }
    svg += "<polyline class=\"error\" data-series=\"" + std::string(s.key) + "\" fill=\"none\" stroke=\"" +
           s.color + "\" stroke-width=\"1.5\" points=\"" + pts + "\"/><text x=\"" +
           Fmt("%.1f", X(n) + 10) + "\" y=\"" + std::to_string(pad + 4 + 14 * row++) +
           "\" font-size=\"11\" fill=\"" + s.color + "\">" + s.label + "</text>";
  }
  return svg + "</svg>";
}

}  // namespace

std::string RenderTrajectorySection(const json& view, bool job_link) {
  if (!view.is_object()) return "";
  std::string h = "<h2>Trajectory</h2>";
  if (view.contains("error")) return h + "<p>" + EscapeHtml(Str(view["error"])) + "</p>";
  const std::string job = EscapeHtml(Str(view["job"]));
  h += "<p>Camera centres seen from above, " + std::to_string(view.value("frames", 0)) +
       " frames of evaluate job " +
       (job_link ? "<a href=\"/jobs/" + job + "\">" + job + "</a>" : "<code>" + job + "</code>") +
       "; each estimate is put onto the ground truth by the similarity (Umeyama, with scale) that the ATE is measured under.</p>";
  return h + "<div>" + PlanSvg(view) + "</div><div>" + ErrorSvg(view) + "</div>";
}

}  // namespace fleetcal::scheduler::web
