// Client requests about a scene's adapters: which one PULL by scene serves
// (champion, candidate, or a run's), ADAPTERS (the history of a scene) and
// PROMOTE (moving champions, a batch in one store transaction).
#include <map>

#include <spdlog/spdlog.h>

#include "scheduler/scheduler_impl.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Message;
using protocol::Type;

namespace {

// The evaluation metrics of `scene` in `run`: {variant: {name: value}}, the
// pretrained and calibrated variants (what the nightly gate compares).
json SceneEvaluation(const std::vector<storage::MetricRecord>& run_metrics,
                     const std::string& scene) {
  json out = json::object();
  for (const auto& m : run_metrics) {
    if (m.scene != scene || (m.variant != "pretrained" && m.variant != "calibrated")) continue;
    out[m.variant][m.name] = m.value;
  }
  return out;
}

json AdapterJson(const storage::AdapterRecord& a, const json& metrics) {
  return {{"artifact", a.artifact},       {"job", a.job},
          {"run", a.run},                 {"base_sha256", a.base_sha256},
          {"config_sha256", a.config_sha256}, {"sha256", a.sha256},
          {"bytes", a.bytes},             {"created", a.created_ms},
          {"aliases", a.aliases},         {"promoted", a.promoted_ms},
          {"promoted_by", a.promoted_by}, {"metrics", metrics}};
}

}  // namespace

StatusOr<storage::ArtifactRecord> Scheduler::Impl::SceneAdapter(const json& body) {
  const std::string scene = body["scene"].get<std::string>();
  if (body.contains("run")) return store->LatestAdapterForScene(scene, body["run"]);
  return store->AliasedAdapter(scene, body.value("alias", std::string(storage::kChampion)),
                               body.value("base", std::string("*")));
}

void Scheduler::Impl::HandleAdapters(const Message& m) {
  const std::string scene = m.body["scene"].get<std::string>();
  auto adapters = store->ListAdapters(scene);
  if (!adapters.ok()) {
    return ReplyError(m, ErrorCodeFor(adapters.status()), adapters.status().message());
  }
  std::map<std::string, std::vector<storage::MetricRecord>> metrics_of_run;
  json list = json::array();
  for (const auto& a : *adapters) {
    auto it = metrics_of_run.find(a.run);
    if (it == metrics_of_run.end()) {
      auto metrics = store->ListMetrics(a.run);
      if (!metrics.ok()) {
        return ReplyError(m, ErrorCodeFor(metrics.status()), metrics.status().message());
      }
      it = metrics_of_run.emplace(a.run, std::move(*metrics)).first;
    }
    list.push_back(AdapterJson(a, SceneEvaluation(it->second, scene)));
  }
  Reply(m, protocol::Make(Type::kAdapters, {{"scene", scene}, {"adapters", list}}));
}

void Scheduler::Impl::HandlePromote(const Message& m) {
  // Every promotion is resolved to an artifact before anything is written,
  // and the store checks and writes them in one transaction: a bad one
  // anywhere in the list changes no champion.
  std::vector<storage::Promotion> promotions;
  const json& list = m.body["promotions"];
  for (size_t i = 0; i < list.size(); ++i) {
    const json& p = list[i];
    const std::string scene = p["scene"].get<std::string>();
    if (p.contains("artifact")) {
      promotions.push_back({scene, p["artifact"].get<int64_t>()});
      continue;
    }
    const std::string run = p["run"].get<std::string>();
    auto adapter = store->LatestAdapterForScene(scene, run);
    if (!adapter.ok()) {
      return ReplyError(m, ErrorCodeFor(adapter.status()),
                        "promote: promotions[" + std::to_string(i) + "]: " +
                            adapter.status().message());
    }
    promotions.push_back({scene, adapter->id});
  }
  const std::string by = m.body.value("by", std::string("fleetcal promote"));
  if (Status st = store->Promote(promotions, by); !st.ok()) {
    return ReplyError(m, ErrorCodeFor(st), "promote: " + st.message());
  }
  json done = json::array();
  for (const auto& p : promotions) done.push_back({{"scene", p.scene}, {"artifact", p.artifact}});
  spdlog::info("scheduler: promoted {} champion(s), by {}", promotions.size(), by);
  Reply(m, protocol::Make(Type::kPromote, {{"promoted", done}, {"by", by}}));
}

}  // namespace fleetcal::scheduler
