#include "jobs/eval/reconstruction.h"

#include <cmath>

#include <nlohmann/json.hpp>

namespace fleetcal::eval {

using nlohmann::json;

std::string FormatReconstruction(const Reconstruction& r) {
  json views = json::array();
  for (const auto& v : r.views) {
    json m = json::array();
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) m.push_back(v.world_from_cam(a, b));
    views.push_back({{"image", v.image_name}, {"t", v.timestamp}, {"focal", v.focal}, {"world_from_cam", m}});
  }
  return json({{"scene", r.scene}, {"width", r.width}, {"height", r.height}, {"views", views}}).dump(1);
}

StatusOr<Reconstruction> ParseReconstruction(const std::string& text) {
  const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return InvalidArgument("reconstruction: not a JSON object");
  Reconstruction r;
  if (!j.contains("width") || !j["width"].is_number_integer() || !j.contains("height") ||
      !j["height"].is_number_integer())
    return InvalidArgument("reconstruction: width and height must be integers");
  r.width = j["width"].get<int>();
  r.height = j["height"].get<int>();
  if (r.width <= 0 || r.height <= 0)
    return InvalidArgument("reconstruction: bad image size " + std::to_string(r.width) + "x" +
                           std::to_string(r.height));
  r.scene = j.value("scene", std::string());
  if (!j.contains("views") || !j["views"].is_array()) return InvalidArgument("reconstruction: no views array");
  for (size_t k = 0; k < j["views"].size(); ++k) {
    const json& v = j["views"][k];
    const std::string where = "reconstruction: view " + std::to_string(k);
    if (!v.is_object()) return InvalidArgument(where + " is not an object");
    ReconstructionView out;
    if (!v.contains("image") || !v["image"].is_string() || v["image"].get<std::string>().empty())
      return InvalidArgument(where + ": 'image' must be a non-empty string");
    out.image_name = v["image"].get<std::string>();
    if (!v.contains("t") || !v["t"].is_number()) return InvalidArgument(where + ": 't' must be a number");
    out.timestamp = v["t"].get<double>();
    if (!v.contains("focal") || !v["focal"].is_number() || !(v["focal"].get<double>() > 0))
      return InvalidArgument(where + ": 'focal' must be a number > 0");
    out.focal = v["focal"].get<double>();
    const json& m = v.value("world_from_cam", json());
    if (!m.is_array() || m.size() != 16) return InvalidArgument(where + ": 'world_from_cam' must be 16 numbers");
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) {
        if (!m[a * 4 + b].is_number()) return InvalidArgument(where + ": 'world_from_cam' must be 16 numbers");
        out.world_from_cam(a, b) = m[a * 4 + b].get<double>();
      }
    if (!out.world_from_cam.allFinite()) return InvalidArgument(where + ": non-finite pose");
    r.views.push_back(std::move(out));
  }
  return r;
}

}  // namespace fleetcal::eval
