#include "scheduler/job_table.h"

#include <algorithm>
#include <limits>

namespace fleetcal::scheduler {
namespace {

bool Terminal(JobState s) {
  return s == JobState::kSucceeded || s == JobState::kFailed || s == JobState::kCancelled;
}

}  // namespace

Status Policy::Check() const {
  if (lease_ms <= 0) return InvalidArgument("lease timeout must be positive");
  if (backoff_base_ms < 0 || backoff_max_ms < backoff_base_ms) {
    return InvalidArgument("backoff: need 0 <= base <= max");
  }
  if (retry_attempts < 1) return InvalidArgument("retry attempts must be at least 1");
  return Status::Ok();
}

JobTable::JobTable(const Clock* clock, Policy policy)
    : clock_(clock),
      policy_(policy),
      rng_(policy.seed ? policy.seed : std::random_device{}()),
      // From the clock, so that a restarted scheduler's assignments number
      // above its predecessor's (a worker's HELLO reports the highest it saw).
      next_assign_seq_(std::max<int64_t>(0, clock->NowMs()) * 1000) {}

const JobRecord* JobTable::Find(const std::string& job) const {
  auto it = jobs_.find(job);
  return it == jobs_.end() ? nullptr : &it->second.rec;
}

void JobTable::Insert(const JobRecord& rec) {
  if (jobs_.count(rec.id)) return;
  Entry e;
  e.rec = rec;
  // The spec (segments, and the run's config the store fills in) stays in
  // the store; the scheduler reads it when it dispatches the job (WithInputs).
  e.rec.spec = nullptr;
  e.order = next_order_++;
  e.persisted_lease_ms = rec.lease_expires_ms;
  for (const auto& d : rec.depends_on) dependents_[d].push_back(rec.id);
  RunInfo& run = runs_[rec.run];
  run.jobs.push_back(&jobs_.emplace(rec.id, std::move(e)).first->second);
  ++run.counts[static_cast<size_t>(rec.state)];
  ++run.by_kind[rec.kind][static_cast<size_t>(rec.state)];
  if (!Terminal(rec.state)) ++run.unfinished;
}

void JobTable::SetState(Entry& e, JobState s, const std::string& event, bool write) {
  JobState before = e.rec.state;
  int64_t now = clock_->NowMs();
  e.rec.state = s;
  if (!e.rec.timings.is_object()) e.rec.timings = nlohmann::json::object();
  switch (s) {
    case JobState::kQueued: e.rec.timings["queued"] = now; break;
    case JobState::kRunning:
      e.rec.timings["started"] = now;
      // Kept after the lease ends: which worker ran (or last ran) the job.
      e.rec.timings["worker"] = e.rec.lease_owner;
      break;
    case JobState::kSucceeded:
    case JobState::kFailed:
    case JobState::kCancelled: e.rec.timings["finished"] = now; break;
    default: break;
  }
  if (write) PushWrite(e.rec, event);
  RunInfo& run = runs_[e.rec.run];
  --run.counts[static_cast<size_t>(before)];
  ++run.counts[static_cast<size_t>(s)];
  StateCounts& of_kind = run.by_kind[e.rec.kind];
  --of_kind[static_cast<size_t>(before)];
  ++of_kind[static_cast<size_t>(s)];
  if (Terminal(before) == Terminal(s)) return;
  if (Terminal(s)) {
    progress_.erase(e.rec.id);
    if (--run.unfinished == 0) finished_runs_.emplace_back(e.rec.run, FinalRunState(run));
  } else {
    ++run.unfinished;
  }
}

std::string JobTable::FinalRunState(const RunInfo& run) const {
  if (run.counts[static_cast<size_t>(JobState::kFailed)] > 0) return "failed";
  if (run.counts[static_cast<size_t>(JobState::kCancelled)] > 0) return "cancelled";
  return "succeeded";
}

void JobTable::PushWrite(const JobRecord& rec, const std::string& event) {
  // The store writes only the mutable fields: leave the spec (a run config,
  // kilobytes per job) out of the copy.
  JobRecord w;
  w.id = rec.id;
  w.run = rec.run;
  w.state = rec.state;
  w.attempt = rec.attempt;
  w.max_attempts = rec.max_attempts;
  w.lease_owner = rec.lease_owner;
  w.lease_expires_ms = rec.lease_expires_ms;
  w.not_before_ms = rec.not_before_ms;
  w.timings = rec.timings;
  w.error = rec.error;
  w.error_retryable = rec.error_retryable;
  writes_.emplace_back(std::move(w), event);
}

std::string JobTable::RunState(const std::string& run) const {
  auto it = runs_.find(run);
  if (it == runs_.end()) return "unknown";
  return it->second.unfinished > 0 ? "active" : FinalRunState(it->second);
}

std::vector<const JobRecord*> JobTable::RunJobPage(const std::string& run,
                                                   const storage::JobFilter& filter,
                                                   int64_t offset, int64_t limit,
                                                   int64_t* matched) const {
  std::vector<const JobRecord*> page;
  *matched = 0;
  auto it = runs_.find(run);
  if (it == runs_.end()) return page;
  const std::vector<Entry*>& jobs = it->second.jobs;
  offset = std::max<int64_t>(offset, 0);
  const uint64_t end = limit < 0 ? std::numeric_limits<uint64_t>::max()
                                 : static_cast<uint64_t>(offset) + static_cast<uint64_t>(limit);
  if (filter.empty()) {
    *matched = static_cast<int64_t>(jobs.size());
    for (uint64_t i = static_cast<uint64_t>(offset); i < jobs.size() && i < end; ++i) {
      page.push_back(&jobs[i]->rec);
    }
    return page;
  }
  // With states only, the counters know the total and the walk stops at the
  // page's end; a scene filter walks the whole run to count its matches.
  const bool counted = filter.scene.empty();
  if (counted) {
    for (JobState s : filter.states) *matched += it->second.counts[static_cast<size_t>(s)];
  }
  uint64_t seen = 0;
  for (const Entry* e : jobs) {
    if (counted && seen >= end) break;
    if (!filter.Matches(e->rec)) continue;
    if (seen >= static_cast<uint64_t>(offset) && seen < end) page.push_back(&e->rec);
    ++seen;
  }
  if (!counted) *matched = static_cast<int64_t>(seen);
  return page;
}

bool JobTable::EvictRun(const std::string& run) {
  auto it = runs_.find(run);
  if (it == runs_.end() || it->second.unfinished > 0) return false;
  for (const Entry* e : it->second.jobs) {
    const std::string id = e->rec.id;  // the key goes with the entry
    progress_.erase(id);
    dependents_.erase(id);
    jobs_.erase(id);
  }
  runs_.erase(it);
  return true;
}

JobTable::StateCounts JobTable::RunCounts(const std::string& run) const {
  auto it = runs_.find(run);
  return it == runs_.end() ? StateCounts{} : it->second.counts;
}

JobTable::KindCounts JobTable::RunKindCounts(const std::string& run) const {
  auto it = runs_.find(run);
  return it == runs_.end() ? KindCounts{} : it->second.by_kind;
}

std::vector<std::string> JobTable::RunIds() const {
  std::vector<std::string> ids;
  ids.reserve(runs_.size());
  for (const auto& [id, run] : runs_) ids.push_back(id);
  return ids;
}

JobTable::ReadyKey JobTable::KeyOf(const Entry& e) const {
  // Within a priority, jobs that others wait on go first (critical path
  // first: a calibrate job before the evaluate jobs of finished scenes, so
  // the short jobs fill the end of a run instead of the long ones), then FIFO.
  auto it = dependents_.find(e.rec.id);
  int unblocks = it == dependents_.end() ? 0 : static_cast<int>(it->second.size());
  return {-e.rec.priority, -unblocks, e.order, e.rec.id};
}

void JobTable::MakeReady(Entry& e) {
  if (e.rec.not_before_ms > clock_->NowMs()) {
    delayed_.emplace(e.rec.not_before_ms, e.rec.id);
  } else {
    AddReady(e);
  }
}

void JobTable::AddReady(const Entry& e) {
  if (ready_[e.rec.kind].insert(KeyOf(e)).second) ++ready_count_;
}

void JobTable::Unready(const Entry& e) {
  auto of_kind = ready_.find(e.rec.kind);
  if (of_kind != ready_.end() && of_kind->second.erase(KeyOf(e)) > 0) {
    --ready_count_;
    if (of_kind->second.empty()) ready_.erase(of_kind);
  }
  delayed_.erase({e.rec.not_before_ms, e.rec.id});
}

void JobTable::Release(Entry& e) {
  running_.erase(e.rec.id);
  auto w = workers_.find(e.rec.lease_owner);
  if (w != workers_.end()) w->second.jobs.erase(e.rec.id);
  progress_.erase(e.rec.id);
  e.rec.lease_owner.clear();
  e.rec.lease_expires_ms = 0;
}

bool JobTable::DepsSucceeded(const JobRecord& rec) const {
  for (const auto& d : rec.depends_on) {
    auto it = jobs_.find(d);
    if (it == jobs_.end() || it->second.rec.state != JobState::kSucceeded) return false;
  }
  return true;
}

bool JobTable::DepFailed(const JobRecord& rec, std::string* which) const {
  for (const auto& d : rec.depends_on) {
    auto it = jobs_.find(d);
    if (it != jobs_.end() && (it->second.rec.state == JobState::kFailed ||
                              it->second.rec.state == JobState::kCancelled)) {
      *which = d;
      return true;
    }
  }
  return false;
}

void JobTable::AddJobs(const std::vector<JobRecord>& jobs) {
  if (!jobs.empty()) ++loads_;
  for (const auto& j : jobs) Insert(j);
  for (const auto& j : jobs) {
    Entry& e = jobs_.at(j.id);
    if (e.rec.state != JobState::kPending && e.rec.state != JobState::kQueued) continue;
    std::string dep;
    if (DepFailed(e.rec, &dep)) {
      e.rec.error = "dependency " + dep + " did not succeed";
      SetState(e, JobState::kFailed, e.rec.error);
    } else if (DepsSucceeded(e.rec)) {
      if (e.rec.state == JobState::kPending) SetState(e, JobState::kQueued, "dependencies done");
      MakeReady(e);
    } else if (e.rec.state == JobState::kQueued) {
      SetState(e, JobState::kPending, "waiting on dependencies");
    }
  }
}

void JobTable::Recover(const std::vector<JobRecord>& jobs) {
  ++loads_;
  std::set<std::string> runs;
  for (const auto& j : jobs) {
    Insert(j);
    runs.insert(j.run);
  }
  int64_t now = clock_->NowMs();
  for (const auto& j : jobs) {
    Entry& e = jobs_.at(j.id);
    switch (e.rec.state) {
      case JobState::kRunning:
        if (e.rec.lease_expires_ms < now || e.rec.lease_owner.empty()) {
          running_.insert(e.rec.id);  // Requeue releases it
          Requeue(e, "lease of " + e.rec.lease_owner + " expired while the scheduler was down");
        } else {
          running_.insert(e.rec.id);
          WorkerInfo& w = workers_[e.rec.lease_owner];
          w.id = e.rec.lease_owner;
          w.last_seen_ms = now;
          w.jobs.insert(e.rec.id);
        }
        break;
      case JobState::kQueued:
        MakeReady(e);
        break;
      case JobState::kPending: {
        std::string dep;
        if (DepFailed(e.rec, &dep)) {
          e.rec.error = "dependency " + dep + " did not succeed";
          SetState(e, JobState::kFailed, e.rec.error);
        } else if (DepsSucceeded(e.rec)) {
          SetState(e, JobState::kQueued, "dependencies done (recovered)");
          MakeReady(e);
        }
        break;
      }
      default:
        break;
    }
  }
  // Runs that ended just before a crash, before their status was written.
  for (const auto& r : runs) {
    const RunInfo& info = runs_[r];
    if (info.unfinished == 0) finished_runs_.emplace_back(r, FinalRunState(info));
  }
}

JobRecord JobTable::SucceededRecord(const std::string& job) const {
  JobRecord r = jobs_.at(job).rec;
  r.state = JobState::kSucceeded;
  r.lease_owner.clear();
  r.lease_expires_ms = 0;
  r.error.clear();
  r.error_retryable = false;
  if (!r.timings.is_object()) r.timings = nlohmann::json::object();
  r.timings["finished"] = clock_->NowMs();
  return r;
}

void JobTable::ApplySucceeded(const JobRecord& record) {
  auto it = jobs_.find(record.id);
  if (it == jobs_.end()) return;
  Entry& e = it->second;
  Release(e);
  JobState before = e.rec.state;
  e.rec = record;
  e.rec.state = before;
  SetState(e, JobState::kSucceeded, "succeeded", /*write=*/false);
  e.rec.timings = record.timings;
  ReleaseDependents(record.id);
}

int64_t JobTable::BackoffMs(int attempt) {
  // Exponential backoff with "equal jitter": the delay after attempt n lies in
  // [d/2, d] with d = base * 2^(n-1), so retries of many jobs that failed
  // together spread out, yet each delay still exceeds the previous one.
  int shift = std::clamp(attempt - 1, 0, 30);
  double d = static_cast<double>(policy_.backoff_base_ms) * static_cast<double>(1LL << shift);
  d = std::min(d, static_cast<double>(policy_.backoff_max_ms));
  std::uniform_real_distribution<double> u(0.5, 1.0);
  return static_cast<int64_t>(d * u(rng_));
}

void JobTable::ApplyFailed(const std::string& job, const std::string& error, bool retryable) {
  auto it = jobs_.find(job);
  if (it == jobs_.end()) return;
  Entry& e = it->second;
  if (Terminal(e.rec.state)) return;
  Release(e);
  Unready(e);
  e.rec.error = error;
  e.rec.error_retryable = retryable;
  std::string attempt = "attempt " + std::to_string(e.rec.attempt);
  if (retryable && e.rec.attempt < e.rec.max_attempts) {
    int64_t delay = BackoffMs(e.rec.attempt);
    e.rec.not_before_ms = clock_->NowMs() + delay;
    SetState(e, JobState::kQueued,
             attempt + " failed: " + error + "; retry in " + std::to_string(delay) + " ms");
    MakeReady(e);
  } else {
    SetState(e, JobState::kFailed,
             attempt + " failed" + (retryable ? " (attempts exhausted): " : " (permanent): ") +
                 error);
    FailDependents(job, JobState::kFailed, "dependency " + job + " failed");
  }
}

void JobTable::Requeue(Entry& e, const std::string& why) {
  Release(e);
  Unready(e);
  e.rec.error = why;
  e.rec.error_retryable = true;
  if (e.rec.attempt >= e.rec.max_attempts) {
    SetState(e, JobState::kFailed, why + "; attempts exhausted");
    FailDependents(e.rec.id, JobState::kFailed, "dependency " + e.rec.id + " failed");
    return;
  }
  // A lost worker is not the job's fault: no backoff.
  e.rec.not_before_ms = 0;
  SetState(e, JobState::kQueued, why + "; requeued");
  MakeReady(e);
}

void JobTable::ReleaseDependents(const std::string& job) {
  auto it = dependents_.find(job);
  if (it == dependents_.end()) return;
  for (const auto& d : it->second) {
    Entry& e = jobs_.at(d);
    if (e.rec.state == JobState::kPending && DepsSucceeded(e.rec)) {
      SetState(e, JobState::kQueued, "dependencies done");
      MakeReady(e);
    }
  }
}

void JobTable::FailDependents(const std::string& job, JobState state, const std::string& why) {
  auto it = dependents_.find(job);
  if (it == dependents_.end()) return;
  std::vector<std::string> deps = it->second;
  for (const auto& d : deps) {
    Entry& e = jobs_.at(d);
    if (Terminal(e.rec.state)) continue;
    if (e.rec.state == JobState::kRunning) Release(e);
    Unready(e);
    e.rec.error = why;
    e.rec.error_retryable = false;
    SetState(e, state, why);
    FailDependents(d, state, "dependency " + d + " did not succeed");
  }
}

void JobTable::CancelOne(Entry& e,
                         std::vector<std::pair<std::string, std::string>>* worker_cancels) {
  if (Terminal(e.rec.state)) return;
  if (e.rec.state == JobState::kRunning) {
    worker_cancels->emplace_back(e.rec.lease_owner, e.rec.id);
    Release(e);
  }
  Unready(e);
  e.rec.error = "cancelled by user";
  e.rec.error_retryable = false;
  SetState(e, JobState::kCancelled, "cancelled");
}

StatusOr<int> JobTable::Cancel(const std::string& id,
                               std::vector<std::pair<std::string, std::string>>* worker_cancels) {
  size_t before = writes_.size();
  auto run = runs_.find(id);
  if (run != runs_.end()) {
    for (Entry* e : run->second.jobs) CancelOne(*e, worker_cancels);
  } else {
    auto it = jobs_.find(id);
    if (it == jobs_.end()) return NotFound("no run or job '" + id + "' in the scheduler");
    // The job and, transitively, what depends on it: they could never run.
    std::vector<std::string> stack = {id};
    while (!stack.empty()) {
      std::string j = stack.back();
      stack.pop_back();
      CancelOne(jobs_.at(j), worker_cancels);
      auto d = dependents_.find(j);
      if (d != dependents_.end()) stack.insert(stack.end(), d->second.begin(), d->second.end());
    }
  }
  return static_cast<int>(writes_.size() - before);
}

StatusOr<int> JobTable::Retry(const std::string& id) {
  std::vector<std::string> targets;
  auto retriable = [&](const std::string& j) {
    JobState s = jobs_.at(j).rec.state;
    return s == JobState::kFailed || s == JobState::kCancelled;
  };
  auto run = runs_.find(id);
  if (run != runs_.end()) {
    for (const Entry* e : run->second.jobs) {
      if (retriable(e->rec.id)) targets.push_back(e->rec.id);
    }
  } else {
    auto it = jobs_.find(id);
    if (it == jobs_.end()) return NotFound("no run or job '" + id + "' in the scheduler");
    if (!retriable(id)) {
      return FailedPrecondition("job " + id + " is " + storage::JobStateName(it->second.rec.state) +
                                "; only failed or cancelled jobs can be retried");
    }
    std::string dep;
    if (DepFailed(it->second.rec, &dep)) {
      return FailedPrecondition("job " + id + " depends on " + dep +
                                ", which did not succeed: retry that one");
    }
    // The job and the dependents that failed because of it.
    std::vector<std::string> stack = {id};
    std::set<std::string> seen;
    while (!stack.empty()) {
      std::string j = stack.back();
      stack.pop_back();
      if (!seen.insert(j).second || !retriable(j)) continue;
      targets.push_back(j);
      auto d = dependents_.find(j);
      if (d != dependents_.end()) stack.insert(stack.end(), d->second.begin(), d->second.end());
    }
  }
  // Everything waits first, then whatever has its dependencies is queued, so
  // the order of the targets does not matter.
  for (const auto& j : targets) {
    Entry& e = jobs_.at(j);
    e.rec.max_attempts = e.rec.attempt + policy_.retry_attempts;
    e.rec.error.clear();
    e.rec.error_retryable = false;
    e.rec.not_before_ms = 0;
    SetState(e, JobState::kPending, "retry requested");
  }
  for (const auto& j : targets) {
    Entry& e = jobs_.at(j);
    if (DepsSucceeded(e.rec)) {
      SetState(e, JobState::kQueued, "retry queued");
      MakeReady(e);
    }
  }
  if (run != runs_.end()) {
    // A run retry leaves no job waiting on a dependency that will never run.
    for (const auto& j : targets) {
      Entry& e = jobs_.at(j);
      std::string dep;
      if (e.rec.state == JobState::kPending && DepFailed(e.rec, &dep)) {
        e.rec.error = "dependency " + dep + " did not succeed";
        SetState(e, JobState::kFailed, e.rec.error);
      }
    }
  }
  return static_cast<int>(targets.size());
}

std::vector<std::pair<JobRecord, std::string>> JobTable::TakeWrites() {
  std::vector<std::pair<JobRecord, std::string>> out;
  out.swap(writes_);
  return out;
}

std::vector<std::pair<std::string, std::string>> JobTable::TakeFinishedRuns() {
  std::vector<std::pair<std::string, std::string>> out;
  out.swap(finished_runs_);
  return out;
}

const Progress* JobTable::GetProgress(const std::string& job) const {
  auto it = progress_.find(job);
  return it == progress_.end() ? nullptr : &it->second;
}

}  // namespace fleetcal::scheduler
