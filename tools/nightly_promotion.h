// The promotion gate of `fleetcal nightly --promote`: which scenes' new
// adapters become champion. A scene passes when its calibrated metrics are
// not worse than the reference nightly's nor than the pretrained model's
// beyond the tolerances (RegressionThresholds), and it was evaluated at all;
// a scene that fails keeps its champion.
#pragma once

#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tools/nightly_report.h"

namespace fleetcal::tools {

struct ScenePromotion {
  std::string scene;
  bool promote = false;
  std::vector<std::string> reasons;  // why it is held back (empty when promoted)
};

// findings: this nightly's, against the reference nightly and against the
// pretrained model (both count, whatever fails the nightly's exit code).
// failed_scenes: scenes with a job that did not succeed. One entry per scene
// of `current` or `failed_scenes`, in scene order.
std::vector<ScenePromotion> DecidePromotions(const NightlySnapshot& current,
                                             const std::vector<Finding>& findings,
                                             const std::set<std::string>& failed_scenes);

// {"promoted": [scene...], "held_back": [{scene, reasons}]}
nlohmann::json PromotionJson(const std::vector<ScenePromotion>& decisions);

// The report's section: what was promoted and what was held back, and why.
std::string PromotionHtml(const std::vector<ScenePromotion>& decisions);

}  // namespace fleetcal::tools
