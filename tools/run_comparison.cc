#include "tools/run_comparison.h"

#include <cstdio>

namespace fleetcal::tools {

bool RunComparison::passes() const {
  for (const auto& r : rows)
    if (!r.passes) return false;
  return true;
}

RunComparison CompareRuns(const NightlySnapshot& a, const NightlySnapshot& b,
                          const RegressionThresholds& thresholds) {
  RunComparison c;
  c.run_a = a.run;
  c.run_b = b.run;
  for (const auto& sa : a.scenes) {
    const SceneResult* sb = b.Find(sa.scene);
    if (!sb) {
      c.only_in_a.push_back(sa.scene);
      continue;
    }
    for (const char* variant : {"pretrained", "calibrated"}) {
      const auto& va = std::string(variant) == "pretrained" ? sa.pretrained : sa.calibrated;
      const auto& vb = std::string(variant) == "pretrained" ? sb->pretrained : sb->calibrated;
      for (const char* metric : {"ate_m", "afe_pct", "point_err"}) {
        auto ia = va.find(metric), ib = vb.find(metric);
        if (ia == va.end() || ib == vb.end()) continue;
        c.rows.push_back({sa.scene, variant, metric, ia->second, ib->second, ib->second - ia->second,
                          !IsRegression(metric, ia->second, ib->second, thresholds)});
      }
    }
  }
  for (const auto& sb : b.scenes)
    if (!a.Find(sb.scene)) c.only_in_b.push_back(sb.scene);
  return c;
}

nlohmann::json RunComparisonJson(const RunComparison& c) {
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& r : c.rows)
    rows.push_back({{"scene", r.scene}, {"variant", r.variant}, {"metric", r.metric}, {"a", r.a},
                    {"b", r.b}, {"delta", r.delta}, {"passes", r.passes}});
  return {{"run_a", c.run_a},         {"run_b", c.run_b},         {"passes", c.passes()},
          {"metrics", rows},          {"only_in_a", c.only_in_a}, {"only_in_b", c.only_in_b}};
}

std::string RunComparisonText(const RunComparison& c) {
  std::string out = "compare " + c.run_a + " (A) with " + c.run_b + " (B)\n";
  char line[256];
  for (const auto& r : c.rows) {
    std::snprintf(line, sizeof line, "%-10s %-18s %-10s %-10s A %-10.4g B %-10.4g delta %+.4g\n",
                  r.passes ? "ok" : "REGRESSION", r.scene.c_str(), r.variant.c_str(),
                  r.metric.c_str(), r.a, r.b, r.delta);
    out += line;
  }
  auto list = [](const std::vector<std::string>& scenes) {
    std::string s;
    for (const auto& x : scenes) s += " " + x;
    return s;
  };
  if (!c.only_in_a.empty()) out += "only in A:" + list(c.only_in_a) + "\n";
  if (!c.only_in_b.empty()) out += "only in B:" + list(c.only_in_b) + "\n";
  out += c.passes() ? "B passes the tolerances\n" : "B regresses from A\n";
  return out;
}

}  // namespace fleetcal::tools
