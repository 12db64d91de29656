#include "tools/nightly_promotion.h"

#include <map>
#include <sstream>

namespace fleetcal::tools {

std::vector<ScenePromotion> DecidePromotions(const NightlySnapshot& current,
                                             const std::vector<Finding>& findings,
                                             const std::set<std::string>& failed_scenes) {
  std::map<std::string, ScenePromotion> by_scene;
  for (const auto& sc : current.scenes) {
    ScenePromotion& p = by_scene[sc.scene];
    p.scene = sc.scene;
    if (sc.calibrated.empty()) p.reasons.push_back("no calibrated metrics");
  }
  for (const auto& scene : failed_scenes) {
    ScenePromotion& p = by_scene[scene];
    p.scene = scene;
    p.reasons.push_back("a job of the scene did not succeed");
  }
  for (const auto& f : findings) {
    if (by_scene.count(f.scene)) by_scene[f.scene].reasons.push_back(f.ToString());
  }
  std::vector<ScenePromotion> out;
  for (auto& [scene, p] : by_scene) {
    p.promote = p.reasons.empty();
    out.push_back(std::move(p));
  }
  return out;
}

nlohmann::json PromotionJson(const std::vector<ScenePromotion>& decisions) {
  nlohmann::json promoted = nlohmann::json::array(), held = nlohmann::json::array();
  for (const auto& d : decisions) {
    if (d.promote) {
      promoted.push_back(d.scene);
    } else {
      held.push_back({{"scene", d.scene}, {"reasons", d.reasons}});
    }
  }
  return {{"promoted", promoted}, {"held_back", held}};
}

std::string PromotionHtml(const std::vector<ScenePromotion>& decisions) {
  std::ostringstream o;
  o << "<h2>Promotion</h2><ul id='promotion'>";
  for (const auto& d : decisions) {
    o << "<li>" << HtmlEscape(d.scene) << ": ";
    if (d.promote) {
      o << "<span class='ok'>promoted</span> (this nightly's adapter is the champion)";
    } else {
      o << "<b>held back</b> (the champion stays):";
      for (const auto& r : d.reasons) o << " " << HtmlEscape(r) << ";";
    }
    o << "</li>";
  }
  o << "</ul>";
  return o.str();
}

}  // namespace fleetcal::tools
