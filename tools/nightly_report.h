// Nightly regression runs: comparing a run's per-scene metrics with the last
// successful nightly and with the pretrained model, and the HTML report (inline
// SVG plots, no external assets) plus a JSON summary.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fleetcal::tools {

struct SceneResult {
  std::string scene;
  // metric name ("ate_m", "afe_pct", ...) -> value, per variant.
  std::map<std::string, double> pretrained;
  std::map<std::string, double> calibrated;
  // The evaluate job's trajectories as the scene page draws them
  // (scheduler/trajectory_view.h, TrajectoryViewOfTexts); null when not read.
  nlohmann::json trajectories;
};

struct NightlySnapshot {
  std::string run;
  int64_t created_ms = 0;
  std::vector<SceneResult> scenes;
  const SceneResult* Find(const std::string& scene) const;
};

// A metric regresses when it is worse than before by more than BOTH the
// relative and the absolute threshold: small absolute noise on an already tiny
// error is not a regression, nor is a large relative change of a tiny value.
struct RegressionThresholds {
  double relative = 0.10;   // 10 %
  double abs_ate_m = 0.01;  // 1 cm
  double abs_afe_pct = 0.5; // half a percentage point of focal error
  // The pairwise point error (Eq. 11 after Eq. 12: relative to the scene's mean
  // distance) measures the network itself, without global alignment: with a
  // weak base model ATE sits near its ceiling (the spread of the test
  // trajectory, which any estimate reaches by collapsing to a point), where
  // an adapter that got worse no longer moves it, but the point error still does.
  double abs_point_err = 0.02;
  // Whether to also flag a calibrated result worse than the pretrained model
  // by the same thresholds (self-calibration that hurts).
  bool versus_pretrained = true;
};

struct Finding {
  std::string scene;
  std::string metric;     // "ate_m", "afe_pct" or "point_err"
  std::string versus;     // "last_nightly" or "pretrained"
  double before = 0;      // the reference value
  double now = 0;         // this run's calibrated value
  std::string ToString() const;
};

// Whether `metric` ("ate_m", "afe_pct", "point_err") got worse from `before`
// to `now` by more than both thresholds (false when either is not finite).
bool IsRegression(const std::string& metric, double before, double now,
                  const RegressionThresholds& thresholds);

std::vector<Finding> FindRegressions(const NightlySnapshot& current, const NightlySnapshot* previous,
                                     const RegressionThresholds& thresholds);

// The reference for the next nightly among earlier ones (`runs`, oldest
// first): the newest that passed, where a nightly passes when it shows no
// finding against its own reference (the oldest one in `runs` has none and
// passes). A nightly that regressed is never the reference, so a regression
// keeps failing until it is fixed instead of becoming the new normal the next
// night. Returns an index into `runs`, or -1 when `runs` is empty.
int ReferenceNightly(const std::vector<NightlySnapshot>& runs, const RegressionThresholds& thresholds);

// The per-scene metrics of a STATUS reply asked with metrics (pretrained and
// calibrated variants; scenes with neither are left out). No trajectories.
NightlySnapshot SnapshotFromStatus(const nlohmann::json& status);

// Text made safe inside HTML elements and attributes (scheduler/html_text.h).
std::string HtmlEscape(const std::string& text);

// history: earlier nightlies, oldest first (the trend plots); may be empty.
// Each scene with a finding gets its trajectory view (SceneResult::trajectories).
// extra_html: a section put after the verdict (e.g. PromotionHtml).
std::string RenderNightlyHtml(const NightlySnapshot& current, const NightlySnapshot* previous,
                              const std::vector<NightlySnapshot>& history,
                              const std::vector<Finding>& findings,
                              const std::string& extra_html = "");

nlohmann::json NightlySummaryJson(const NightlySnapshot& current, const NightlySnapshot* previous,
                                  const std::vector<Finding>& findings);

}  // namespace fleetcal::tools
