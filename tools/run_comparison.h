// Two runs side by side (`fleetcal compare`): for each scene both ran and each
// gated metric (ATE, AFE, pairwise point error) of the pretrained and the
// calibrated model, the two values, the change and whether it is within the
// nightly tolerances (RegressionThresholds: B not worse than A by more than
// both the relative and the absolute one).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tools/nightly_report.h"

namespace fleetcal::tools {

struct MetricComparison {
  std::string scene;
  std::string variant;  // "pretrained" or "calibrated"
  std::string metric;   // "ate_m", "afe_pct", "point_err"
  double a = 0, b = 0;
  double delta = 0;     // b - a
  bool passes = true;   // b is not a regression from a
};

struct RunComparison {
  std::string run_a, run_b;
  std::vector<MetricComparison> rows;      // scene, variant, metric order
  std::vector<std::string> only_in_a, only_in_b;
  bool passes() const;
};

RunComparison CompareRuns(const NightlySnapshot& a, const NightlySnapshot& b,
                          const RegressionThresholds& thresholds);

nlohmann::json RunComparisonJson(const RunComparison& c);
// One line per metric, "REGRESSION" marking those that fail, then the
// scenes only one run has.
std::string RunComparisonText(const RunComparison& c);

}  // namespace fleetcal::tools
