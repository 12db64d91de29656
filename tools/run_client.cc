#include "tools/run_client.h"

#include <chrono>
#include <thread>

#include "common/ids.h"
#include "common/sha256.h"
#include "jobs/run_config.h"

namespace fleetcal::tools {

using nlohmann::json;
using protocol::Type;

StatusOr<std::string> SubmitRun(scheduler::Client& client, const SubmitRequest& r) {
  if (r.segments.empty()) return InvalidArgument("submit: the segment list is empty");
  if (r.group_size < 1) return InvalidArgument("submit: --group-size must be at least 1");
  ASSIGN_OR_RETURN(jobs::RunConfig cfg, jobs::RunConfig::FromJson(r.config));
  json body = {{"segments", json::array()}, {"tag", r.tag}, {"priority", r.priority},
               {"group_size", r.group_size}, {"config", cfg.ToJson()}};
  for (const auto& s : r.segments) body["segments"].push_back({{"scene", s.scene}, {"path", s.path}});
  ASSIGN_OR_RETURN(auto reply, SendSubmit(client, std::move(body)));
  if (!reply.body.contains("run") || !reply.body["run"].is_string())
    return Internal("submit: the scheduler's reply has no run id");
  return reply.body["run"].get<std::string>();
}

StatusOr<json> RunStatus(scheduler::Client& client, const std::string& run, bool with_metrics) {
  // A page at a time (a reply lists at most 10,000 jobs), the metrics with
  // the first one.
  constexpr int64_t kPage = 10'000;
  json req = {{"run", run}, {"jobs_limit", kPage}, {"jobs_offset", 0}};
  if (with_metrics) req["metrics"] = true;
  ASSIGN_OR_RETURN(auto first, client.Request(protocol::Make(Type::kStatus, req)));
  json body = std::move(first.body);
  req.erase("metrics");
  while (body.contains("next_offset") && body["next_offset"].is_number_integer()) {
    req["jobs_offset"] = body["next_offset"];
    ASSIGN_OR_RETURN(auto next, client.Request(protocol::Make(Type::kStatus, req)));
    for (auto& j : next.body["jobs"]) body["jobs"].push_back(std::move(j));
    body["next_offset"] = next.body.value("next_offset", json(nullptr));
  }
  return body;
}

StatusOr<json> RunProgressStatus(scheduler::Client& client, const std::string& run) {
  json req = {{"run", run}, {"jobs_limit", 100}, {"states", json::array({"running"})}};
  ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(Type::kStatus, req)));
  return reply.body;
}

StatusOr<json> WaitForRun(scheduler::Client& client, const std::string& run, double timeout_s,
                          const std::function<void(const json&)>& on_update) {
  auto start = std::chrono::steady_clock::now();
  for (;;) {
    auto st = RunProgressStatus(client, run);
    // The scheduler may be restarting; keep asking until the deadline.
    if (st.ok()) {
      if (on_update) on_update(*st);
      const json& c = (*st)["counts"];
      int open = c.value("pending", 0) + c.value("queued", 0) + c.value("running", 0);
      if (open == 0) return RunStatus(client, run, true);
    } else if (st.status().code() != StatusCode::kUnavailable) {
      return st.status();
    }
    double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (elapsed > timeout_s)
      return DeadlineExceeded("run " + run + " did not finish within " + std::to_string(int(timeout_s)) + " s");
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  }
}

StatusOr<std::vector<json>> ListRuns(scheduler::Client& client, const std::string& tag, int limit) {
  json req = {{"limit", limit}};
  if (!tag.empty()) req["tag"] = tag;
  ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(Type::kStatus, req)));
  std::vector<json> out;
  for (const auto& r : reply.body.value("runs", json::array())) out.push_back(r);
  return out;
}

StatusOr<std::string> PullBytes(scheduler::Client& client, json req, json* artifact_out) {
  std::string bytes;
  json art;
  for (;;) {
    req["offset"] = static_cast<int64_t>(bytes.size());
    ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(Type::kPull, req)));
    if (reply.frames.size() != 1 || !reply.body.contains("artifact"))
      return Internal("pull: unexpected reply from the scheduler");
    art = reply.body["artifact"];
    if (reply.body.value("offset", int64_t{-1}) != static_cast<int64_t>(bytes.size()))
      return Internal("pull: reply out of order");
    bytes += reply.frames[0];
    req["artifact"] = art["id"];  // the same artifact even if a newer one lands
    if (reply.body.value("done", true)) break;
  }
  if (Sha256Hex(bytes) != art.value("sha256", std::string()))
    return DataLoss("artifact " + art.value("name", std::string("?")) + " (id " + art["id"].dump() +
                    ") does not match its checksum");
  if (artifact_out) *artifact_out = art;
  return bytes;
}

StatusOr<std::vector<json>> ListJobArtifacts(scheduler::Client& client, const std::string& job) {
  ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(Type::kPull, {{"job", job}})));
  std::vector<json> out;
  for (const auto& a : reply.body.value("artifacts", json::array())) out.push_back(a);
  return out;
}

StatusOr<json> PromoteAdapters(scheduler::Client& client, const json& promotions, const std::string& by) {
  ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(Type::kPromote, {{"promotions", promotions}, {"by", by}})));
  return reply.body.value("promoted", json::array());
}

}  // namespace fleetcal::tools
