#include "common/running_entry.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

using nlohmann::json;

StatusOr<std::vector<RunningEntry>> DecodeRunning(const json& body, const std::string& where,
                                                  bool required) {
  std::vector<RunningEntry> out;
  auto it = body.find("running");
  if (it == body.end()) {
    if (required) return InvalidArgument(where + ": missing field 'running'");
    return out;
  }
  if (!it->is_array()) return InvalidArgument(where + ": field 'running' must be an array");
  using fields::Kind;
  RETURN_IF_ERROR(fields::EachObject(body, "running", where,
                                     [&](const fields::Fields& f, const json& e, const std::string&) {
    RETURN_IF_ERROR(f.Need("job", Kind::kString));
    RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
    RETURN_IF_ERROR(f.May("stage", Kind::kString));
    RETURN_IF_ERROR(f.May("queued", Kind::kBool));
    RETURN_IF_ERROR(f.May("progress", Kind::kNumber));
    out.push_back({e["job"].get<std::string>(), e["attempt"].get<int>(), e.value("stage", ""),
                   e.value("progress", 0.0), e.value("queued", false)});
    return Status::Ok();
  }));
  return out;
}

json EncodeRunning(const std::vector<RunningEntry>& running) {
  json out = json::array();
  for (const auto& r : running) {
    json entry = {{"job", r.job}, {"attempt", r.attempt}, {"stage", r.stage}, {"progress", r.progress}};
    if (r.queued) entry["queued"] = true;
    out.push_back(std::move(entry));
  }
  return out;
}

}  // namespace fleetcal::protocol
