#include "scheduler/snapshot.h"

#include <algorithm>

#include "scheduler/job_table.h"

namespace fleetcal::scheduler {

std::shared_ptr<const Snapshot> TakeSnapshot(const JobTable& table, int64_t now_ms,
                                             const std::string& endpoint) {
  auto s = std::make_shared<Snapshot>();
  s->time_ms = now_ms;
  s->endpoint = endpoint;
  s->ready = static_cast<int64_t>(table.ReadyCount());
  s->table_loads = table.loads();
  for (const auto& run : table.RunIds()) {
    RunTally& t = s->runs[run];
    t.state = table.RunState(run);
    for (const auto& [kind, counts] : table.RunKindCounts(run)) {
      auto& out = t.by_kind[kind];
      std::copy(counts.begin(), counts.end(), out.begin());
    }
  }
  for (const auto& [id, w] : table.workers()) {
    // Workers known only from leases recovered after a restart have not said
    // HELLO yet: they are not connected, so they are not shown as such.
    if (w.registered) {
      LiveWorker lw;
      lw.id = id;
      lw.host = w.host;
      lw.device = w.device;
      lw.slots = w.slots;
      lw.draining = w.draining;
      lw.last_seen_ms = w.last_seen_ms;
      lw.jobs.assign(w.jobs.begin(), w.jobs.end());
      s->workers.push_back(std::move(lw));
    }
    for (const auto& job : w.jobs) {
      const JobRecord* r = table.Find(job);
      if (r == nullptr) continue;
      LiveJob j;
      j.id = job;
      j.run = r->run;
      j.kind = r->kind;
      j.worker = id;
      j.attempt = r->attempt;
      if (r->timings.is_object()) j.started_ms = r->timings.value("started", int64_t{0});
      if (const Progress* p = table.GetProgress(job)) {
        j.stage = p->stage;
        j.progress = p->fraction;
        j.stage_updated_ms = p->updated_ms;
      }
      s->running.emplace(job, std::move(j));
    }
  }
  return s;
}

}  // namespace fleetcal::scheduler
