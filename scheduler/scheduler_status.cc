// STATUS: the list of runs, or one run with its counts and one page of its
// jobs. A run of 200,000 jobs is never listed whole: its counts come from the
// table's counters (or one aggregate query of the store), and its jobs a page
// at a time (`jobs_limit`, `jobs_offset`, filters `states` and `scene`).
#include <algorithm>

#include "scheduler/job_page.h"
#include "scheduler/job_worker.h"
#include "scheduler/scheduler_impl.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Message;
using storage::JobRecord;
using storage::JobState;

namespace {

// The most jobs one STATUS reply lists. A request without `jobs_limit` (a
// client from before paged STATUS) gets every job of a run up to this size,
// as it always did, and a clear refusal beyond it.
constexpr int64_t kMaxStatusJobs = 10'000;

template <typename Counts>
json CountsJson(const Counts& by_state) {
  json c = json::object();
  for (size_t i = 0; i < by_state.size(); ++i) {
    c[storage::JobStateName(static_cast<JobState>(i))] = by_state[i];
  }
  return c;
}

StatusOr<storage::JobFilter> StatusFilter(const json& body) {
  storage::JobFilter f;
  for (const auto& s : body.value("states", json::array())) {
    auto state = web::ParseStateParam("states", s.get<std::string>());
    if (!state.ok()) return InvalidArgument("status: " + state.status().message());
    f.states.push_back(*state);
  }
  f.scene = body.value("scene", "");
  return f;
}

}  // namespace

json Scheduler::Impl::JobJson(const JobRecord& j) const {
  json o = {{"id", j.id},
            {"kind", j.kind},
            {"scenes", j.scenes},
            {"state", storage::JobStateName(j.state)},
            {"attempt", j.attempt},
            {"max_attempts", j.max_attempts},
            {"priority", j.priority},
            {"worker", WorkerOfJob(j).empty() ? json(nullptr) : json(WorkerOfJob(j))},
            {"error", j.error.empty() ? json(nullptr) : json(j.error)},
            {"depends_on", j.depends_on},
            {"timings", j.timings}};
  if (const Progress* p = table.GetProgress(j.id)) {
    o["stage"] = p->stage;
    o["progress"] = p->fraction;
  }
  return o;
}

std::array<int64_t, 6> Scheduler::Impl::RunCountsOf(const storage::RunRecord& run, std::string* state) {
  std::array<int64_t, 6> counts{};
  if (table.HasRun(run.id)) {
    auto live = table.RunCounts(run.id);
    std::copy(live.begin(), live.end(), counts.begin());
    *state = table.RunState(run.id);
  } else {
    auto stored = store->CountJobs(run.id);
    if (stored.ok()) counts = *stored;
    *state = run.status;
  }
  return counts;
}

json Scheduler::Impl::RunSummary(const storage::RunRecord& run) {
  std::string state;
  const std::array<int64_t, 6> counts = RunCountsOf(run, &state);
  int64_t total = 0;
  for (int64_t n : counts) total += n;
  return {{"run", run.id}, {"created", run.created_ms}, {"tag", run.tag},
          {"state", state}, {"counts", CountsJson(counts)}, {"jobs_total", total}};
}

void Scheduler::Impl::HandleStatus(const Message& m) {
  json workers = json::array();
  for (const auto& [id, w] : table.workers()) {
    if (!w.registered) continue;
    workers.push_back({{"id", id}, {"host", w.host}, {"device", w.device},
                       {"gpu_mem_mb", w.gpu_mem_mb}, {"build", w.build}, {"slots", w.slots},
                       {"running", w.jobs.size()}, {"draining", w.draining}});
  }
  if (!m.body.contains("run")) {
    auto runs = store->ListRuns(m.body.value("tag", std::string()),
                                static_cast<int>(m.body.value("limit", 20)));
    if (!runs.ok()) return ReplyError(m, ErrorCodeFor(runs.status()), runs.status().message());
    json list = json::array();
    for (const auto& r : *runs) list.push_back(RunSummary(r));
    return Reply(m, protocol::Make(protocol::Type::kStatus,
                                   {{"runs", list}, {"workers", workers}}));
  }
  const std::string id = m.body["run"].get<std::string>();
  auto filter = StatusFilter(m.body);
  if (!filter.ok()) return ReplyError(m, "bad_request", filter.status().message());
  const bool paged = m.body.contains("jobs_limit");
  const int64_t limit = m.body.value("jobs_limit", kMaxStatusJobs);
  const int64_t offset = m.body.value("jobs_offset", int64_t{0});
  if (limit > kMaxStatusJobs) {
    return ReplyError(m, "bad_request", "status: 'jobs_limit' is at most " +
                                            std::to_string(kMaxStatusJobs) + ", not " +
                                            std::to_string(limit));
  }
  auto run = store->GetRun(id);
  if (!run.ok()) return ReplyError(m, ErrorCodeFor(run.status()), run.status().message());
  std::string state;
  const std::array<int64_t, 6> counts = RunCountsOf(*run, &state);
  int64_t total = 0;
  for (int64_t n : counts) total += n;
  if (!paged && total > kMaxStatusJobs) {
    return ReplyError(m, "bad_request",
                      "status: run " + id + " has " + std::to_string(total) +
                          " jobs, more than one STATUS reply lists (" +
                          std::to_string(kMaxStatusJobs) +
                          "); ask for a page with jobs_limit and jobs_offset (fleetcal status " +
                          "RUN --limit N --page P: this client is older than paged STATUS)");
  }
  json list = json::array();
  int64_t matched = filter->CountMatching(counts).value_or(-1);
  bool has_next = false;
  if (table.HasRun(id)) {
    int64_t walked = 0;
    for (const JobRecord* j : table.RunJobPage(id, *filter, offset, limit, &walked)) {
      list.push_back(JobJson(*j));
    }
    matched = walked;
    has_next = limit > 0 && offset + static_cast<int64_t>(list.size()) < matched;
  } else {
    // One row past the page tells whether there is a next one.
    auto stored = store->ListJobPage(id, *filter, offset, limit > 0 ? limit + 1 : 0);
    if (!stored.ok()) return ReplyError(m, ErrorCodeFor(stored.status()), stored.status().message());
    has_next = limit > 0 && static_cast<int64_t>(stored->size()) > limit;
    if (has_next) stored->pop_back();
    for (const auto& j : *stored) list.push_back(JobJson(j));
  }
  json reply = {{"run", id},
                {"tag", run->tag},
                {"created", run->created_ms},
                {"state", state},
                {"counts", CountsJson(counts)},
                {"jobs_total", total},
                {"jobs_matched", matched >= 0 ? json(matched) : json(nullptr)},
                {"jobs_offset", offset},
                {"next_offset", has_next ? json(offset + static_cast<int64_t>(list.size()))
                                         : json(nullptr)},
                {"jobs", list},
                {"workers", workers}};
  if (m.body.value("metrics", false)) {
    // Per-scene metrics of the run (nightly comparisons, the demo's table).
    auto metrics = store->ListMetrics(id);
    if (!metrics.ok()) return ReplyError(m, ErrorCodeFor(metrics.status()), metrics.status().message());
    json ms = json::array();
    for (const auto& x : *metrics)
      ms.push_back({{"job", x.job}, {"scene", x.scene}, {"variant", x.variant}, {"name", x.name},
                    {"value", x.value}});
    reply["metrics"] = ms;
  }
  Reply(m, protocol::Make(protocol::Type::kStatus, reply));
}

}  // namespace fleetcal::scheduler
