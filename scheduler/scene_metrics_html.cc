// The scene page's two metric tables. Evaluation metrics compare the
// pretrained with the self-calibrated model (lower is better for all of
// them, hence the signed change); calibration diagnostics describe one
// calibrate job and have nothing to compare against, so they get a table of
// their own, each with what it measures.
#include <map>

#include "scheduler/web_page.h"

namespace fleetcal::scheduler::web {

namespace {

// What each metric measures, for readers who do not know the names.
const std::map<std::string, std::string>& Descriptions() {
  static const auto* d = new std::map<std::string, std::string>{
      {"ate_m", "absolute trajectory error after similarity alignment (m)"},
      {"afe_pct", "mean relative focal length error (%)"},
      {"rre_deg", "mean relative rotation error (degrees)"},
      {"ate_along_m", "ATE along the direction of travel (m): the speed profile"},
      {"ate_cross_m", "ATE across the direction of travel (m): the heading"},
      {"step_err", "mean relative error of the distance between neighbouring test frames"},
      {"point_err", "normalized pairwise point error"},
      {"align_loss", "final global alignment loss"},
      {"pseudo_coverage", "pixels kept as pseudo-labels, both views (fraction)"},
      {"pseudo_coverage_view1", "pseudo-label coverage, view 1 (fraction)"},
      {"pseudo_coverage_view2", "pseudo-label coverage, view 2 (fraction)"},
      {"pseudo_cutoff", "confidence cutoff for pseudo-labels, view 1"},
      {"pseudo_cutoff_view2", "confidence cutoff for pseudo-labels, view 2"},
      {"conf_mean_before", "mean confidence of the pretrained predictions"},
      {"weight_mean_after", "mean pseudo-label weight after the cutoff"},
      {"align_ate_m", "ATE of the alignment that made the pseudo-labels (m)"},
      {"align_ate_collapsed_m", "ATE of a trajectory collapsed to one point (m), for scale"},
      {"seconds_predict", "stage time: pretrained prediction (s)"},
      {"seconds_align", "stage time: global alignment (s)"},
      {"seconds_train", "stage time: LoRA training (s)"},
      {"train_loss_last", "training loss, last epoch"},
      {"label_err_view1_all", "pseudo-label point error vs ground truth, view 1, every pixel"},
      {"label_err_view1_selected", "pseudo-label point error vs ground truth, view 1, selected pixels"},
      {"label_err_view2_all", "pseudo-label point error vs ground truth, view 2, every pixel"},
      {"label_err_view2_selected", "pseudo-label point error vs ground truth, view 2, selected pixels"},
      {"pred_err_view1_all", "pretrained prediction's point error, view 1, every pixel (compare label_err)"},
      {"pred_err_view1_selected", "pretrained prediction's point error, view 1, selected pixels"},
      {"pred_err_view2_all", "pretrained prediction's point error, view 2, every pixel"},
      {"pred_err_view2_selected", "pretrained prediction's point error, view 2, selected pixels"},
      {"align_iterations", "global alignment iterations"},
  };
  return *d;
}

std::string Described(const std::string& name) {
  auto it = Descriptions().find(name);
  return "<td><code>" + EscapeHtml(name) + "</code></td><td>" +
         (it == Descriptions().end() ? "" : EscapeHtml(it->second)) + "</td>";
}

}  // namespace

std::string MetricCell(const json& v) { return v.is_number() ? Fmt("%.4g", v.get<double>()) : "-"; }

std::string RenderEvaluationTable(const json& compare) {
  std::string h = "<h2>Evaluation</h2>";
  if (!compare.is_array() || compare.empty()) return h + "<p>Not evaluated yet.</p>";
  h += "<table id=\"compare\"><tr><th>metric</th><th></th><th>pretrained</th>"
       "<th>calibrated</th><th>change</th></tr>";
  for (const auto& r : compare) {
    std::string change;
    if (r["pretrained"].is_number() && r["calibrated"].is_number() &&
        r["pretrained"].get<double>() != 0) {
      change = Fmt("%+.1f%%", 100 * (r["calibrated"].get<double>() / r["pretrained"].get<double>() - 1));
    }
    h += "<tr data-metric=\"" + EscapeHtml(Str(r["name"])) + "\">" + Described(Str(r["name"])) +
         "<td>" + MetricCell(r["pretrained"]) + "</td><td>" + MetricCell(r["calibrated"]) +
         "</td><td class=\"change\">" + change + "</td></tr>";
  }
  return h + "</table>";
}

std::string RenderCalibrationTable(const json& calibration) {
  std::string h = "<h2>Calibration</h2>";
  if (!calibration.is_object()) return h + "<p>No calibrate job has reported diagnostics.</p>";
  h += "<p>Diagnostics of calibrate job " + JobLink(Str(calibration["job"])) +
       ".</p><table id=\"calibration\"><tr><th>metric</th><th></th><th>value</th></tr>";
  for (const auto& m : calibration["metrics"]) {
    h += "<tr data-metric=\"" + EscapeHtml(Str(m["name"])) + "\">" + Described(Str(m["name"])) +
         "<td>" + MetricCell(m["value"]) + "</td></tr>";
  }
  return h + "</table>";
}

}  // namespace fleetcal::scheduler::web
