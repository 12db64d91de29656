#include "scheduler/run_graph.h"

#include <cstdio>
#include <unordered_map>

#include "jobs/run_config.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using storage::JobRecord;
using storage::JobState;

namespace {

// The product kinds (jobs/handlers): their handlers read a job's config as a
// run config. Any other kind (the tests', the benchmarks', chaos's) takes a
// config of its own, which the scheduler passes through unread.
constexpr char kCalibrateKind[] = "calibrate";
constexpr char kEvaluateKind[] = "evaluate";

}  // namespace

StatusOr<RunGraph> BuildRunGraph(const json& submit, const std::string& run_id, int64_t now_ms,
                                 int default_max_attempts) {
  RunGraph g;
  g.run.id = run_id;
  g.run.created_ms = now_ms;
  g.run.tag = submit.value("tag", "");
  g.run.status = "active";
  g.run.config = submit.value("config", json::object());
  const int group = static_cast<int>(submit.value("group_size", 1));
  const int priority = static_cast<int>(submit.value("priority", 0));
  const int max_attempts = static_cast<int>(submit.value("max_attempts", default_max_attempts));
  std::string cal_kind = kCalibrateKind, eval_kind = kEvaluateKind;
  if (submit.contains("kinds")) {
    cal_kind = submit["kinds"].value("calibrate", cal_kind);
    eval_kind = submit["kinds"].value("evaluate", eval_kind);
  }
  if (cal_kind.empty()) return InvalidArgument("submit: the calibrate kind must not be empty");
  // A bad run config is refused here, naming the field, rather than stored
  // and failing every job of the run on a worker. The run keeps the canonical
  // form (every field, defaults filled), as `fleetcal submit` sends it.
  if (cal_kind == kCalibrateKind || eval_kind == kEvaluateKind) {
    auto config = jobs::RunConfig::FromJson(g.run.config);
    if (!config.ok()) return InvalidArgument("submit: " + config.status().message());
    g.run.config = config->ToJson();
  }

  std::unordered_map<std::string, size_t> seen;  // scene -> its index in segments
  seen.reserve(submit["segments"].size());
  for (const auto& s : submit["segments"]) {
    storage::SceneRecord scene;
    scene.id = s["scene"].get<std::string>();
    scene.path = s["path"].get<std::string>();
    auto [it, fresh] = seen.emplace(scene.id, g.scenes.size());
    if (!fresh) {
      return InvalidArgument("submit: scene '" + scene.id + "' appears twice: segments[" +
                             std::to_string(it->second) + "] and segments[" +
                             std::to_string(g.scenes.size()) + "]");
    }
    g.scenes.push_back(std::move(scene));
  }
  auto make = [&](const std::string& kind, const std::string& id) {
    JobRecord j;
    j.id = id;
    j.run = run_id;
    j.kind = kind;
    j.priority = priority;
    j.max_attempts = max_attempts;
    j.timings = {{"created", now_ms}};
    return j;
  };
  char buf[32];
  for (size_t first = 0, n = 0; first < g.scenes.size(); first += group, ++n) {
    size_t last = std::min(g.scenes.size(), first + static_cast<size_t>(group));
    std::snprintf(buf, sizeof(buf), ".c%04zu", n);
    JobRecord cal = make(cal_kind, run_id + buf);
    json segments = json::array();
    for (size_t i = first; i < last; ++i) {
      cal.scenes.push_back(g.scenes[i].id);
      segments.push_back({{"scene", g.scenes[i].id}, {"path", g.scenes[i].path}});
    }
    cal.state = JobState::kQueued;
    cal.timings["queued"] = now_ms;
    // The config is the run's: stored once, in the run, and put back into
    // the spec as the job is read (JobRecord::spec_has_run_config).
    cal.spec = {{"run", run_id}, {"segments", segments}};
    cal.spec_has_run_config = true;
    g.jobs.push_back(cal);
    if (eval_kind.empty()) continue;
    for (size_t i = first; i < last; ++i) {
      std::snprintf(buf, sizeof(buf), ".e%04zu", i);
      JobRecord ev = make(eval_kind, run_id + buf);
      ev.scenes = {g.scenes[i].id};
      ev.depends_on = {cal.id};
      ev.state = JobState::kPending;
      ev.spec = {{"run", run_id},
                 {"segments", json::array({segments[i - first]})},
                 {"calibrate_job", cal.id}};
      ev.spec_has_run_config = true;
      g.jobs.push_back(ev);
    }
  }
  return g;
}

}  // namespace fleetcal::scheduler
