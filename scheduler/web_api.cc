// JSON views of the web page: the store (durable state) merged with the loop's
// snapshot (live stage, progress and workers).
#include <algorithm>
#include <map>

#include "scheduler/job_worker.h"
#include "scheduler/web_artifacts.h"
#include "scheduler/web_page.h"

namespace fleetcal::scheduler::web {

namespace {

json NullIfEmpty(const std::string& s) { return s.empty() ? json(nullptr) : json(s); }

// The live stage of a job, when the snapshot shows this very attempt running.
const LiveJob* LiveOf(const Snapshot& live, const storage::JobRecord& j) {
  auto it = live.running.find(j.id);
  if (it == live.running.end() || it->second.attempt != j.attempt) return nullptr;
  if (j.state != storage::JobState::kRunning) return nullptr;
  return &it->second;
}

// The short form of `fleetcal status RUN --json`.
json JobRow(const storage::JobRecord& j, const Snapshot& live) {
  json o = {{"id", j.id},         {"kind", j.kind},       {"scenes", j.scenes},
            {"state", storage::JobStateName(j.state)},    {"attempt", j.attempt},
            {"worker", NullIfEmpty(WorkerOfJob(j))},       {"error", NullIfEmpty(j.error)}};
  if (const LiveJob* l = LiveOf(live, j); l != nullptr && !l->stage.empty()) {
    o["stage"] = l->stage;
    o["progress"] = l->progress;
  }
  return o;
}

json ArtifactJson(const storage::ArtifactRecord& a) {
  return {{"id", a.id},     {"job", a.job},       {"attempt", a.attempt},  {"kind", a.kind},
          {"name", a.name}, {"sha256", a.sha256}, {"bytes", a.bytes},      {"created", a.created_ms},
          {"url", "/artifacts/" + std::to_string(a.id)}};
}

}  // namespace

json MetricsJson(const std::vector<storage::MetricRecord>& metrics) {
  json out = json::array();
  for (const auto& m : metrics) {
    out.push_back({{"run", m.run},         {"job", m.job},   {"scene", m.scene},
                   {"variant", m.variant}, {"name", m.name}, {"value", m.value}});
  }
  return out;
}

json CountsOf(const std::vector<storage::JobRecord>& jobs) {
  json c = json::object();
  for (const char* s : {"pending", "queued", "running", "succeeded", "failed", "cancelled"}) {
    c[s] = 0;
  }
  for (const auto& j : jobs) {
    const char* s = storage::JobStateName(j.state);
    c[s] = c[s].get<int>() + 1;
  }
  return c;
}

json WorkersView(const Snapshot& live) {
  json out = json::array();
  for (const auto& w : live.workers) {
    out.push_back({{"id", w.id},
                   {"host", w.host},
                   {"device", w.device},
                   {"slots", w.slots},
                   {"running", w.jobs.size()},
                   {"draining", w.draining},
                   {"last_heartbeat_ms", w.last_seen_ms},
                   {"last_heartbeat_age_s",
                    std::max<int64_t>(live.time_ms - w.last_seen_ms, 0) / 1000.0},
                   {"jobs", w.jobs}});
  }
  return out;
}

namespace {

RunCounts::Counts CountsOfTally(const RunTally& tally) {
  RunCounts::Counts c;
  for (const auto& [kind, by_state] : tally.by_kind) {
    for (size_t s = 0; s < by_state.size(); ++s) {
      if (by_state[s] > 0) c[{kind, storage::JobStateName(static_cast<storage::JobState>(s))}] = by_state[s];
    }
  }
  return c;
}

json CountsByState(const RunCounts::Counts& c, int64_t* total) {
  json by_state = CountsOf({});
  *total = 0;
  for (const auto& [key, n] : c) {
    by_state[key.second] = by_state[key.second].get<int64_t>() + n;
    *total += n;
  }
  return by_state;
}

}  // namespace

StatusOr<RunCounts::Counts> RunCounts::Get(storage::Store& store, const Snapshot& live,
                                           const storage::RunRecord& run) {
  // The store learns that a run ended before a snapshot does (the loop writes
  // the run's end, evicts it, and publishes within kPublishMs): the tally of a
  // run the store calls finished is from before its last jobs ended.
  if (run.status == "active") {
    if (auto t = live.runs.find(run.id); t != live.runs.end()) return CountsOfTally(t->second);
  }
  if (live.table_loads != loads_) {
    finished_.clear();
    loads_ = live.table_loads;
  }
  if (auto it = finished_.find(run.id); it != finished_.end()) return it->second;
  ASSIGN_OR_RETURN(auto by_kind, store.CountJobsByKind(run.id));
  Counts c;
  for (const auto& [key, n] : by_kind) c[{key.first, storage::JobStateName(key.second)}] = n;
  // An active run outside the snapshot was submitted after it was taken:
  // read again next time.
  if (run.status != "active") finished_[run.id] = c;
  return c;
}

StatusOr<json> RunsView(storage::Store& store, const Snapshot& live, int limit,
                        RunCounts* counts) {
  ASSIGN_OR_RETURN(auto runs, store.ListRuns("", limit));
  json list = json::array();
  for (const auto& r : runs) {
    ASSIGN_OR_RETURN(auto c, counts->Get(store, live, r));
    int64_t total = 0;
    json by_state = CountsByState(c, &total);
    list.push_back({{"run", r.id},
                    {"created", r.created_ms},
                    {"tag", r.tag},
                    {"state", r.status},
                    {"counts", by_state},
                    {"jobs_total", total}});
  }
  json running = json::array();
  for (const auto& [id, j] : live.running) {
    running.push_back({{"id", id}, {"kind", j.kind}, {"worker", j.worker}, {"attempt", j.attempt},
                       {"stage", j.stage.empty() ? "start" : j.stage}, {"progress", j.progress}});
  }
  return json{{"runs", list}, {"workers", WorkersView(live)}, {"running", running},
              {"ready", live.ready}};
}

StatusOr<json> RunView(storage::Store& store, const Snapshot& live, const std::string& id,
                       const JobPageQuery& page) {
  ASSIGN_OR_RETURN(auto run, store.GetRun(id));
  RunCounts fresh;  // this run only, nothing kept
  ASSIGN_OR_RETURN(auto c, fresh.Get(store, live, run));
  int64_t total = 0;
  json counts = CountsByState(c, &total);
  // One row past the page tells whether a next page exists without counting
  // the matches of a scene filter.
  ASSIGN_OR_RETURN(auto jobs, store.ListJobPage(id, page.filter, (page.page - 1) * page.per_page,
                                                page.per_page + 1));
  const bool has_next = static_cast<int64_t>(jobs.size()) > page.per_page;
  if (has_next) jobs.pop_back();
  std::array<int64_t, 6> by_state{};
  for (size_t i = 0; i < by_state.size(); ++i)
    by_state[i] = counts[storage::JobStateName(static_cast<storage::JobState>(i))].get<int64_t>();
  const std::optional<int64_t> n = page.filter.CountMatching(by_state);
  const json matched = n ? json(*n) : json(nullptr);
  json rows = json::array();
  for (const auto& j : jobs) rows.push_back(JobRow(j, live));
  return json{{"run", run.id},         {"tag", run.tag},   {"created", run.created_ms},
              {"state", run.status},   {"counts", counts}, {"jobs_total", total},
              {"jobs", rows},          {"page", JobPageJson(page, matched, has_next)},
              {"workers", WorkersView(live)}};
}

StatusOr<json> JobView(storage::Store& store, const Snapshot& live, const std::string& id,
                       int max_log_lines) {
  ASSIGN_OR_RETURN(auto j, store.GetJob(id));
  json o = JobRow(j, live);
  o["run"] = j.run;
  o["max_attempts"] = j.max_attempts;
  o["priority"] = j.priority;
  o["depends_on"] = j.depends_on;
  o["timings"] = j.timings;
  ASSIGN_OR_RETURN(auto events, store.ListEvents(id));
  json ev = json::array();
  for (const auto& e : events) ev.push_back({{"time", e.time_ms}, {"what", e.what}});
  o["events"] = ev;
  ASSIGN_OR_RETURN(auto arts, store.ListArtifacts(id));
  json aj = json::array();
  for (const auto& a : arts) aj.push_back(ArtifactJson(a));
  o["artifacts"] = aj;
  for (const auto& a : arts) {
    if (a.kind == "trajectory" && a.name == "trajectory_gt.txt") {
      ASSIGN_OR_RETURN(o["trajectories"], TrajectoryView(store, id));
      break;
    }
  }
  ASSIGN_OR_RETURN(json cloud, CloudLink(store, id));
  if (!cloud.is_null()) o["cloud"] = cloud;
  ASSIGN_OR_RETURN(auto lines, store.GetLogs(id, -1, 0));
  const size_t first =
      lines.size() > static_cast<size_t>(max_log_lines) ? lines.size() - max_log_lines : 0;
  json lj = json::array();
  for (size_t i = first; i < lines.size(); ++i) {
    lj.push_back({{"attempt", lines[i].attempt}, {"seq", lines[i].seq}, {"line", lines[i].line}});
  }
  o["logs"] = lj;
  o["logs_omitted"] = first;
  return o;
}

namespace {

bool IsEvaluation(const std::string& variant) {
  return variant == "pretrained" || variant == "calibrated";
}

// Pretrained vs calibrated: each evaluation metric's newest value per
// variant (the store lists metrics in insertion order, so later rows win).
json CompareRows(const std::vector<storage::MetricRecord>& metrics) {
  std::map<std::string, std::map<std::string, double>> newest;  // name -> variant -> value
  for (const auto& m : metrics) {
    if (IsEvaluation(m.variant)) newest[m.name][m.variant] = m.value;
  }
  json compare = json::array();
  for (const auto& [name, by_variant] : newest) {
    json row = {{"name", name}, {"pretrained", nullptr}, {"calibrated", nullptr}};
    for (const auto& [variant, v] : by_variant) row[variant] = v;
    compare.push_back(row);
  }
  return compare;
}

// The diagnostics of the newest calibrate job only: those of different jobs
// describe different trainings and do not mix.
json CalibrationOf(const std::vector<storage::MetricRecord>& metrics) {
  std::string job;
  for (const auto& m : metrics) {
    if (m.variant == "calibration") job = m.job;
  }
  if (job.empty()) return nullptr;
  json rows = json::array();
  for (const auto& m : metrics) {
    if (m.variant == "calibration" && m.job == job) rows.push_back({{"name", m.name}, {"value", m.value}});
  }
  return {{"job", job}, {"metrics", rows}};
}

json OtherMetrics(const std::vector<storage::MetricRecord>& metrics) {
  std::map<std::pair<std::string, std::string>, double> newest;  // (variant, name) -> value
  for (const auto& m : metrics) {
    if (!IsEvaluation(m.variant) && m.variant != "calibration") newest[{m.variant, m.name}] = m.value;
  }
  json out = json::array();
  for (const auto& [key, v] : newest) out.push_back({{"variant", key.first}, {"name", key.second}, {"value", v}});
  return out;
}

// The newest job that reported evaluation metrics of the scene.
std::string NewestEvaluation(const std::vector<storage::MetricRecord>& metrics) {
  std::string job;
  for (const auto& m : metrics) {
    if (IsEvaluation(m.variant)) job = m.job;
  }
  return job;
}

}  // namespace

StatusOr<json> SceneView(storage::Store& store, const std::string& id) {
  ASSIGN_OR_RETURN(auto scene, store.GetScene(id));
  ASSIGN_OR_RETURN(auto metrics, store.ListMetricsForScene(id));
  json trajectories = nullptr, cloud = nullptr;
  if (const std::string job = NewestEvaluation(metrics); !job.empty()) {
    ASSIGN_OR_RETURN(trajectories, TrajectoryView(store, job));
    ASSIGN_OR_RETURN(cloud, CloudLink(store, job));
  }
  json adapter = nullptr;
  auto a = store.LatestAdapterForScene(id);
  if (a.ok()) {
    adapter = ArtifactJson(*a);
  } else if (a.status().code() != StatusCode::kNotFound) {
    return a.status();
  }
  return json{{"scene", scene.id},
              {"path", scene.path},
              {"meta", scene.meta},
              {"metrics", MetricsJson(metrics)},
              {"compare", CompareRows(metrics)},
              {"calibration", CalibrationOf(metrics)},
              {"other", OtherMetrics(metrics)},
              {"trajectories", trajectories},
              {"cloud", cloud},
              {"adapter", adapter}};
}

StatusOr<json> TrendsView(storage::Store& store, int limit) {
  ASSIGN_OR_RETURN(auto runs, store.ListRuns("", 0));
  std::vector<storage::RunRecord> nightly;
  for (const auto& r : runs) {
    if (r.tag.rfind("nightly", 0) == 0) nightly.push_back(r);
    if (static_cast<int>(nightly.size()) >= limit) break;
  }
  std::reverse(nightly.begin(), nightly.end());  // oldest first
  json out = json::array();
  for (const auto& r : nightly) {
    ASSIGN_OR_RETURN(auto metrics, store.ListMetrics(r.id));
    std::map<std::string, std::pair<double, int>> sums;
    for (const auto& m : metrics) {
      auto& s = sums[m.variant + "/" + m.name];
      s.first += m.value;
      ++s.second;
    }
    json means = json::object();
    for (const auto& [key, s] : sums) means[key] = s.first / s.second;
    out.push_back({{"run", r.id}, {"created", r.created_ms}, {"tag", r.tag}, {"means", means}});
  }
  return json{{"runs", out}};
}

}  // namespace fleetcal::scheduler::web
