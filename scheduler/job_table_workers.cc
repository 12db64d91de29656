// JobTable, the worker side: workers joining and leaving, heartbeats that
// renew leases, dispatch (with prefetch), hand-backs, and the timers of
// lease expiry and silent workers. The job and run side is job_table.cc.
#include "scheduler/job_table.h"

#include <algorithm>
#include <limits>
#include <set>

namespace fleetcal::scheduler {

bool JobTable::IsWorkerKnown(const std::string& worker) const {
  auto it = workers_.find(worker);
  return it != workers_.end() && it->second.registered;
}

void JobTable::Hello(const WorkerInfo& info, const std::vector<HeartbeatEntry>& running, int64_t seen_seq) {
  WorkerInfo& w = workers_[info.id];
  std::set<std::string> held = w.jobs;
  w.id = info.id;
  w.host = info.host;
  w.device = info.device;
  w.gpu_mem_mb = info.gpu_mem_mb;
  w.build = info.build;
  w.slots = info.slots;
  w.prefetch = info.prefetch;
  w.kinds = info.kinds;
  w.any_kind = info.any_kind;
  w.draining = info.draining;
  w.registered = true;
  w.last_seen_ms = clock_->NowMs();
  std::set<std::string> listed;
  for (const auto& r : running) {
    if (IsCurrent(info.id, r.job, r.attempt)) listed.insert(r.job);
  }
  for (const auto& id : held) {
    if (listed.count(id)) continue;
    auto it = jobs_.find(id);
    if (it == jobs_.end()) continue;
    if (seen_seq >= 0 && it->second.assign_seq > seen_seq) continue;  // its ASSIGN is in flight
    Requeue(it->second, "worker " + info.id + " reconnected without it");
  }
  std::vector<std::string> ignored;
  Heartbeat(info.id, running, info.draining, &ignored);
}

JobTable::HeartbeatVerdict JobTable::Heartbeat(const std::string& worker,
                                               const std::vector<HeartbeatEntry>& running,
                                               bool draining,
                                               std::vector<std::string>* cancel_out) {
  auto wit = workers_.find(worker);
  if (wit == workers_.end() || !wit->second.registered) return HeartbeatVerdict::kUnknownWorker;
  WorkerInfo& w = wit->second;
  int64_t now = clock_->NowMs();
  w.last_seen_ms = now;
  w.draining = w.draining || draining;
  for (const auto& r : running) {
    auto it = jobs_.find(r.job);
    if (!IsCurrent(worker, r.job, r.attempt)) {
      cancel_out->push_back(r.job);
      continue;
    }
    Entry& e = it->second;
    e.rec.lease_expires_ms = now + policy_.lease_ms;
    // Persist the lease now and then, not at every beat, so a restarted
    // scheduler knows which leases are still alive without a write per beat.
    if (e.rec.lease_expires_ms - e.persisted_lease_ms >= policy_.lease_ms / 2) {
      e.persisted_lease_ms = e.rec.lease_expires_ms;
      PushWrite(e.rec, "");
    }
    Progress& p = progress_[r.job];
    p.stage = r.stage;
    p.fraction = r.progress;
    p.updated_ms = now;
  }
  return HeartbeatVerdict::kOk;
}

void JobTable::RemoveWorker(const std::string& worker, const std::string& why) {
  auto it = workers_.find(worker);
  if (it == workers_.end()) return;
  std::set<std::string> held = it->second.jobs;
  for (const auto& id : held) {
    auto j = jobs_.find(id);
    if (j != jobs_.end()) Requeue(j->second, why);
  }
  workers_.erase(worker);
}

bool JobTable::WorkerTakes(const WorkerInfo& w, const std::string& kind) const {
  return w.any_kind || std::find(w.kinds.begin(), w.kinds.end(), kind) != w.kinds.end();
}

std::vector<Assignment> JobTable::Dispatch() {
  std::vector<Assignment> out;
  if (ready_.empty()) return out;
  std::vector<WorkerInfo*> eligible;
  for (auto& [id, w] : workers_) {
    if (w.registered && !w.draining) eligible.push_back(&w);
  }
  if (eligible.empty()) return out;
  int64_t now = clock_->NowMs();
  std::vector<std::string> chosen_jobs;
  std::vector<WorkerInfo*> chosen_workers;
  std::vector<int64_t> chosen_seqs;
  std::set<std::string> chosen;
  // One pass over the ready jobs in order, each to the eligible worker with
  // the most room under `capacity`, then the one assigned to longest ago
  // (spreads work evenly over single-slot workers).
  auto pass = [&](auto capacity) {
    int room = 0;
    for (WorkerInfo* w : eligible) {
      room += std::max(0, capacity(*w) - static_cast<int>(w->jobs.size()));
    }
    // The kinds some worker with room takes, each at its next ready job;
    // a kind leaves once no worker with room takes it.
    struct Cursor {
      const std::string* kind;
      std::set<ReadyKey>::const_iterator at, end;
    };
    auto has_taker = [&](const std::string& kind) {
      for (WorkerInfo* w : eligible) {
        if (capacity(*w) > static_cast<int>(w->jobs.size()) && WorkerTakes(*w, kind)) return true;
      }
      return false;
    };
    std::vector<Cursor> cursors;
    for (const auto& [kind, keys] : ready_) {
      if (has_taker(kind)) cursors.push_back({&kind, keys.begin(), keys.end()});
    }
    while (room > 0) {
      Cursor* next = nullptr;  // the kind whose next job comes first
      for (Cursor& c : cursors) {
        if (c.at != c.end && (!next || *c.at < *next->at)) next = &c;
      }
      if (!next) break;
      const ReadyKey& key = *next->at++;
      ++examined_;
      const std::string& id = std::get<3>(key);
      if (chosen.count(id)) continue;
      const Entry& e = jobs_.at(id);
      WorkerInfo* best = nullptr;
      int best_free = 0;
      for (WorkerInfo* w : eligible) {
        int f = capacity(*w) - static_cast<int>(w->jobs.size());
        if (f <= 0 || !WorkerTakes(*w, e.rec.kind)) continue;
        if (!best || f > best_free || (f == best_free && w->assigned_seq < best->assigned_seq)) {
          best = w;
          best_free = f;
        }
      }
      if (!best) continue;
      best->jobs.insert(id);  // reserve the slot now; the loop below fills in the rest
      best->assigned_seq = ++next_assign_seq_;
      --room;
      chosen.insert(id);
      chosen_jobs.push_back(id);
      chosen_workers.push_back(best);
      chosen_seqs.push_back(best->assigned_seq);
      if (capacity(*best) <= static_cast<int>(best->jobs.size())) {
        cursors.erase(std::remove_if(cursors.begin(), cursors.end(),
                                     [&](const Cursor& c) { return !has_taker(*c.kind); }),
                      cursors.end());
      }
    }
  };
  pass([](const WorkerInfo& w) { return w.slots; });
  // Prefetch: a job held on a busy worker starts the moment its slot frees.
  // Only while the queue still has a job for every worker: then no worker
  // that frees up later lacks work because one was held elsewhere (near the
  // end of a run, when it matters, held jobs would wait while others idle).
  if (ready_count_ - chosen.size() >= eligible.size()) {
    pass([](const WorkerInfo& w) { return w.slots + w.prefetch; });
  }
  for (size_t i = 0; i < chosen_jobs.size(); ++i) {
    Entry& e = jobs_.at(chosen_jobs[i]);
    Unready(e);
    e.rec.attempt += 1;
    e.rec.lease_owner = chosen_workers[i]->id;
    e.rec.lease_expires_ms = now + policy_.lease_ms;
    e.persisted_lease_ms = e.rec.lease_expires_ms;
    e.assign_seq = chosen_seqs[i];
    running_.insert(e.rec.id);
    SetState(e, JobState::kRunning,
             "assigned to " + e.rec.lease_owner + " (attempt " + std::to_string(e.rec.attempt) + ")");
    out.push_back({e.rec.lease_owner, e.rec, e.assign_seq});
  }
  return out;
}

bool JobTable::Unassign(const Assignment& a, const std::string& why) {
  if (!IsCurrent(a.worker, a.job.id, a.job.attempt)) return false;
  Entry& e = jobs_.at(a.job.id);
  Release(e);
  e.rec.attempt -= 1;  // no worker ever heard of this attempt
  SetState(e, JobState::kQueued, why);
  MakeReady(e);
  return true;
}

bool JobTable::IsCurrent(const std::string& worker, const std::string& job, int attempt) const {
  auto it = jobs_.find(job);
  if (it == jobs_.end()) return false;
  const JobRecord& r = it->second.rec;
  return r.state == JobState::kRunning && r.attempt == attempt && r.lease_owner == worker;
}

void JobTable::Tick() {
  int64_t now = clock_->NowMs();
  while (!delayed_.empty() && delayed_.begin()->first <= now) {
    std::string id = delayed_.begin()->second;
    delayed_.erase(delayed_.begin());
    const Entry& e = jobs_.at(id);
    if (e.rec.state == JobState::kQueued) AddReady(e);
  }
  std::vector<std::string> expired;
  for (const auto& id : running_) {
    if (jobs_.at(id).rec.lease_expires_ms < now) expired.push_back(id);
  }
  for (const auto& id : expired) {
    Entry& e = jobs_.at(id);
    Requeue(e, "lease of " + e.rec.lease_owner + " expired (no heartbeat for " +
                   std::to_string(policy_.lease_ms) + " ms)");
  }
  std::vector<std::string> silent;
  for (const auto& [id, w] : workers_) {
    if (w.last_seen_ms + policy_.lease_ms < now) silent.push_back(id);
  }
  for (const auto& id : silent) RemoveWorker(id, "worker " + id + " went silent");
}

int64_t JobTable::NextDeadlineMs() const {
  int64_t t = std::numeric_limits<int64_t>::max();
  if (!delayed_.empty()) t = delayed_.begin()->first;
  for (const auto& id : running_) t = std::min(t, jobs_.at(id).rec.lease_expires_ms + 1);
  for (const auto& [id, w] : workers_) t = std::min(t, w.last_seen_ms + policy_.lease_ms + 1);
  return t;
}

}  // namespace fleetcal::scheduler
