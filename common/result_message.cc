#include "common/result_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

using nlohmann::json;

namespace {

using fields::Fields;
using fields::Kind;

StatusOr<ResultMetric> DecodeMetric(const Fields& g, const json& e) {
  RETURN_IF_ERROR(g.Need("name", Kind::kString));
  RETURN_IF_ERROR(g.Need("value", Kind::kNumber));
  RETURN_IF_ERROR(g.May("scene", Kind::kString));
  RETURN_IF_ERROR(g.May("variant", Kind::kString));
  ResultMetric r;
  r.name = e["name"].get<std::string>();
  r.value = e["value"].get<double>();
  if (e.contains("scene")) r.scene = e["scene"].get<std::string>();
  r.variant = e.value("variant", "");
  return r;
}

StatusOr<ResultArtifact> DecodeArtifact(const Fields& g, const json& e, const std::string& w) {
  RETURN_IF_ERROR(g.Need("name", Kind::kString));
  RETURN_IF_ERROR(g.Need("kind", Kind::kString));
  RETURN_IF_ERROR(g.Need("sha256", Kind::kString));
  RETURN_IF_ERROR(g.Need("bytes", Kind::kInt));
  RETURN_IF_ERROR(g.NonNegative("bytes"));
  RETURN_IF_ERROR(g.May("inline", Kind::kBool));
  RETURN_IF_ERROR(g.Strings("scenes", false));
  ResultArtifact a;
  a.sha256 = e["sha256"].get<std::string>();
  if (!fields::IsHex64(a.sha256)) {
    return InvalidArgument(w + ": sha256 must be 64 lowercase hex characters");
  }
  a.name = e["name"].get<std::string>();
  if (a.name.empty() || a.name.find('/') != std::string::npos || a.name == "." || a.name == "..") {
    return InvalidArgument(w + ": artifact name must be a plain file name");
  }
  a.kind = e["kind"].get<std::string>();
  a.bytes = e["bytes"].get<int64_t>();
  a.is_inline = e.value("inline", true);
  a.scenes = e.value("scenes", std::vector<std::string>{});
  return a;
}

// RESULT carries exactly one frame per inline artifact, in order, each as
// long as the artifact says.
Status CheckFrames(const Message& m, const std::vector<ResultArtifact>& artifacts,
                   const std::string& where) {
  std::vector<int64_t> inline_sizes;
  for (const auto& a : artifacts) {
    if (a.is_inline) inline_sizes.push_back(a.bytes);
  }
  if (m.frames.size() != inline_sizes.size()) {
    return InvalidArgument(where + ": " + std::to_string(inline_sizes.size()) +
                           " inline artifacts but " + std::to_string(m.frames.size()) +
                           " binary frames");
  }
  for (size_t i = 0; i < inline_sizes.size(); ++i) {
    if (static_cast<int64_t>(m.frames[i].size()) != inline_sizes[i]) {
      return InvalidArgument(where + ": binary frame " + std::to_string(i) + " has " +
                             std::to_string(m.frames[i].size()) + " bytes, artifact says " +
                             std::to_string(inline_sizes[i]));
    }
  }
  return Status::Ok();
}

}  // namespace

StatusOr<ResultMessage> ResultMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kResult);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kResult));
  const json& b = m.body;
  const Fields f(b, where);
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
  RETURN_IF_ERROR(f.Need("ok", Kind::kBool));
  RETURN_IF_ERROR(f.May("error", Kind::kString));
  RETURN_IF_ERROR(f.May("retryable", Kind::kBool));
  RETURN_IF_ERROR(f.May("metrics", Kind::kArray));
  RETURN_IF_ERROR(f.May("artifacts", Kind::kArray));
  ResultMessage r;
  RETURN_IF_ERROR(fields::EachObject(b, "metrics", where,
                                     [&](const Fields& g, const json& e, const std::string&) -> Status {
    ASSIGN_OR_RETURN(ResultMetric metric, DecodeMetric(g, e));
    r.metrics.push_back(std::move(metric));
    return Status::Ok();
  }));
  RETURN_IF_ERROR(fields::EachObject(b, "artifacts", where,
                                     [&](const Fields& g, const json& e, const std::string& w) -> Status {
    ASSIGN_OR_RETURN(ResultArtifact artifact, DecodeArtifact(g, e, w));
    r.artifacts.push_back(std::move(artifact));
    return Status::Ok();
  }));
  RETURN_IF_ERROR(CheckFrames(m, r.artifacts, where));
  r.job = b["job"].get<std::string>();
  r.attempt = b["attempt"].get<int>();
  r.ok = b["ok"].get<bool>();
  if (b.contains("error")) r.error = b["error"].get<std::string>();
  r.retryable = b.value("retryable", false);
  return r;
}

Message ResultMessage::Encode(std::vector<std::string> frames) const {
  json body = {{"job", job}, {"attempt", attempt}, {"ok", ok}};
  if (!ok) {
    if (error) body["error"] = *error;
    body["retryable"] = retryable;
  } else {
    json ms = json::array();
    for (const auto& m : metrics) {
      json o = {{"name", m.name}, {"value", m.value}};
      if (m.scene) o["scene"] = *m.scene;
      if (!m.variant.empty()) o["variant"] = m.variant;
      ms.push_back(std::move(o));
    }
    json arts = json::array();
    for (const auto& a : artifacts) {
      arts.push_back({{"name", a.name}, {"kind", a.kind}, {"sha256", a.sha256},
                      {"bytes", a.bytes}, {"inline", a.is_inline}, {"scenes", a.scenes}});
    }
    body["metrics"] = std::move(ms);
    body["artifacts"] = std::move(arts);
  }
  return Make(Type::kResult, std::move(body), std::move(frames));
}

}  // namespace fleetcal::protocol
