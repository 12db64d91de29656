// The scheduler's state machine: jobs, workers, leases, retries, priorities and
// dependencies, in memory, with no sockets and no store. The event loop feeds it
// what arrived (hello, heartbeat, result, cancel, ...), asks it for assignments,
// and persists the transitions it collected (TakeWrites) in one transaction per
// loop iteration. Time comes from an injectable Clock so tests use a fake one.
//
// Job states: pending (waiting on a dependency) -> queued -> running ->
// succeeded | failed | cancelled. `attempt` counts attempts started: an
// assignment increments it, and a result is current only when it carries the
// job's attempt and comes from the lease owner while the job runs.
#pragma once

#include <array>

#include <cstdint>
#include <map>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "common/status.h"
#include "common/clock.h"
#include "common/running_entry.h"
#include "storage/store.h"

namespace fleetcal::scheduler {

using storage::JobRecord;
using storage::JobState;

struct Policy {
  int64_t lease_ms = 10'000;          // a worker silent this long loses its jobs
  int64_t backoff_base_ms = 2'000;    // first retry delay (before jitter)
  int64_t backoff_max_ms = 300'000;
  uint64_t seed = 0;                  // jitter; 0: from the OS
  int retry_attempts = 3;             // fresh attempts a user's retry grants
  Status Check() const;
};

struct WorkerInfo {
  std::string id;
  std::string host;
  std::string device;
  double gpu_mem_mb = 0;    // HELLO's, 0 without a GPU
  std::string build;        // HELLO's: the worker's fleetcal version and commit
  int slots = 0;
  int prefetch = 0;         // jobs it holds beyond its slots, unstarted (see Dispatch)
  bool registered = false;  // false: known only from recovered leases
  bool draining = false;
  bool any_kind = true;            // false: only `kinds` (a worker lists its handlers)
  std::vector<std::string> kinds;
  int64_t last_seen_ms = 0;
  int64_t assigned_seq = 0;  // for fair spreading of assignments
  std::set<std::string> jobs;  // running jobs it holds the lease of
};

struct Assignment {
  std::string worker;
  JobRecord job;  // as running, with the new attempt
  int64_t seq = 0;  // ASSIGN's `seq`: increasing over the scheduler's assignments
};

struct Progress {
  std::string stage;
  double fraction = 0;
  int64_t updated_ms = 0;
};

// One job a worker reports holding, as HELLO and HEARTBEAT carry it.
using HeartbeatEntry = protocol::RunningEntry;

class JobTable {
 public:
  JobTable(const Clock* clock, Policy policy);

  // --- loading -----------------------------------------------------------
  // New jobs of a submitted run (already stored). Jobs with unmet
  // dependencies become pending, others queued.
  void AddJobs(const std::vector<JobRecord>& jobs);
  // Start-up recovery: every job of every active run as stored. Running jobs
  // whose lease has expired go back to queued; pending jobs whose dependencies
  // succeeded meanwhile are queued; runs whose jobs are all terminal finish.
  void Recover(const std::vector<JobRecord>& jobs);
  bool Has(const std::string& job) const { return jobs_.count(job) > 0; }
  const JobRecord* Find(const std::string& job) const;

  // --- workers -----------------------------------------------------------
  // A (re)connecting worker. `running`: the jobs it still runs; jobs it held a
  // lease on and no longer lists are requeued at once, except those assigned
  // after `seen_seq` (the highest ASSIGN seq the worker has received; -1:
  // unknown): their ASSIGN may still be on its way, so they stay (a lost one
  // is requeued when its lease expires).
  void Hello(const WorkerInfo& info, const std::vector<HeartbeatEntry>& running, int64_t seen_seq = -1);
  enum class HeartbeatVerdict { kOk, kUnknownWorker };
  // Renews the leases of the listed current attempts. `cancel_out` gets the
  // listed jobs the worker should stop (stale attempts, cancelled jobs).
  HeartbeatVerdict Heartbeat(const std::string& worker, const std::vector<HeartbeatEntry>& running,
                             bool draining, std::vector<std::string>* cancel_out);
  // A worker that said goodbye: its remaining jobs are requeued.
  void RemoveWorker(const std::string& worker, const std::string& why);
  // Takes back an assignment that was never sent (its transition could not
  // be made durable): the job is queued again with its attempt as before, so
  // the failed write costs it no attempt. False if it is no longer current.
  bool Unassign(const Assignment& a, const std::string& why);
  bool IsWorkerKnown(const std::string& worker) const;

  // --- dispatch ----------------------------------------------------------
  // Matches free slots to ready jobs: higher priority first; within a
  // priority, jobs that other jobs depend on first; then FIFO.
  std::vector<Assignment> Dispatch();

  // --- results -----------------------------------------------------------
  // Whether a result from `worker` for (job, attempt) is current. A stale one
  // (requeued, cancelled, another attempt, unknown) must be acked and dropped.
  bool IsCurrent(const std::string& worker, const std::string& job, int attempt) const;
  // The record to commit with a successful result. REQUIRES: IsCurrent.
  JobRecord SucceededRecord(const std::string& job) const;
  // After Store::CommitResult stored `record`: frees the slot and releases
  // dependents. The job's own row is already written (not added to writes).
  void ApplySucceeded(const JobRecord& record);
  // A failed attempt: retried with backoff when retryable and attempts remain,
  // else failed for good (and its dependents fail too).
  void ApplyFailed(const std::string& job, const std::string& error, bool retryable);

  // --- user actions ------------------------------------------------------
  // Cancels a job (and what depends on it) or every unfinished job of a run.
  // `worker_cancels` gets (worker, job) pairs to tell running workers.
  StatusOr<int> Cancel(const std::string& id,
                       std::vector<std::pair<std::string, std::string>>* worker_cancels);
  // Requeues a failed or cancelled job (or all of a run) with fresh attempts;
  // dependents that failed or were cancelled because of it wait again.
  StatusOr<int> Retry(const std::string& id);

  // --- time --------------------------------------------------------------
  // Expires leases and silent workers, and releases backoff waits that ended.
  void Tick();
  // Earliest time something becomes due (lease expiry, backoff end): the loop
  // sleeps at most until then.
  int64_t NextDeadlineMs() const;

  // --- output ------------------------------------------------------------
  // Transitions since the last call, each with its event text.
  std::vector<std::pair<JobRecord, std::string>> TakeWrites();
  // Runs that finished since the last call, with their final status.
  std::vector<std::pair<std::string, std::string>> TakeFinishedRuns();

  // --- introspection (status, metrics, tests) ---------------------------
  const Progress* GetProgress(const std::string& job) const;
  const std::map<std::string, WorkerInfo>& workers() const { return workers_; }
  size_t ReadyCount() const { return ready_count_; }
  // Ready jobs Dispatch has looked at, over the table's life: a pass looks
  // at the jobs it can assign, not at a queue of jobs no worker with room
  // takes (tests).
  int64_t DispatchExamined() const { return examined_; }
  size_t RunningCount() const { return running_.size(); }
  int64_t BackoffMs(int attempt);  // the delay after failed attempt `attempt`
  // One page of a run's jobs that pass `filter`, in submit order: from the
  // `offset`-th match on, at most `limit` of them (< 0: all). `matched` gets
  // how many match in all: the counters give it without a filter or with
  // states only; a scene filter walks the run.
  std::vector<const JobRecord*> RunJobPage(const std::string& run, const storage::JobFilter& filter,
                                           int64_t offset, int64_t limit, int64_t* matched) const;
  // Jobs of a run by state (indexed by storage::JobState), and by kind and
  // state, kept up to date by every transition, so a STATUS poll, the web
  // page and /metrics cost no walk over the run's jobs.
  using StateCounts = std::array<int, 6>;
  using KindCounts = std::map<std::string, StateCounts>;  // kind -> counts by state
  StateCounts RunCounts(const std::string& run) const;
  KindCounts RunKindCounts(const std::string& run) const;
  std::vector<std::string> RunIds() const;
  bool HasRun(const std::string& run) const { return runs_.count(run) > 0; }
  // How many times jobs were loaded (AddJobs, Recover). A run outside the
  // table changes only after it is loaded again (RETRY), so a reader's counts
  // of such runs hold while this stays the same.
  int64_t loads() const { return loads_; }
  // Forgets a finished run (every job terminal) and its jobs, so a scheduler
  // that runs for months holds only unfinished work; the store keeps it all
  // and a retry loads it back. Returns false (and keeps it) if it is not
  // finished.
  bool EvictRun(const std::string& run);
  size_t JobCount() const { return jobs_.size(); }
  // "active" while a job is unfinished, else "succeeded" | "failed" | "cancelled".
  std::string RunState(const std::string& run) const;

 private:
  struct Entry {
    JobRecord rec;
    int64_t order = 0;  // FIFO within a priority
    int64_t persisted_lease_ms = 0;
    int64_t assign_seq = 0;  // of the current attempt's assignment (0: recovered)
  };
  struct RunInfo {
    std::vector<Entry*> jobs;  // submit order; nodes of jobs_, which never move
    int unfinished = 0;
    StateCounts counts{};
    KindCounts by_kind;
  };
  // -priority, -(jobs that depend on it), order, id
  using ReadyKey = std::tuple<int, int, int64_t, std::string>;
  ReadyKey KeyOf(const Entry& e) const;

  void Insert(const JobRecord& rec);
  // write=false: the row was written elsewhere (CommitResult).
  void SetState(Entry& e, JobState s, const std::string& event, bool write = true);
  void CancelOne(Entry& e, std::vector<std::pair<std::string, std::string>>* worker_cancels);
  std::string FinalRunState(const RunInfo& run) const;
  void PushWrite(const JobRecord& rec, const std::string& event);
  void MakeReady(Entry& e);         // queued: into ready_ or delayed_
  void AddReady(const Entry& e);    // into ready_ (due now)
  void Unready(const Entry& e);     // out of ready_/delayed_
  void Release(Entry& e);           // out of running_ and its worker
  bool DepsSucceeded(const JobRecord& rec) const;
  bool DepFailed(const JobRecord& rec, std::string* which) const;
  void ReleaseDependents(const std::string& job);
  void FailDependents(const std::string& job, JobState state, const std::string& why);
  void Requeue(Entry& e, const std::string& why);  // lost lease: no backoff
  bool WorkerTakes(const WorkerInfo& w, const std::string& kind) const;

  const Clock* clock_;
  Policy policy_;
  std::mt19937_64 rng_;
  int64_t next_order_ = 0;
  int64_t next_assign_seq_ = 0;
  int64_t loads_ = 0;
  std::unordered_map<std::string, Entry> jobs_;
  std::unordered_map<std::string, std::vector<std::string>> dependents_;
  std::map<std::string, RunInfo> runs_;
  // Ready jobs by kind, each kind's in dispatch order (KeyOf). Dispatch
  // merges the kinds some worker with room takes, in that order, so queued
  // jobs of a kind no connected worker takes (a large run waiting for its
  // workers) cost a pass nothing.
  std::map<std::string, std::set<ReadyKey>> ready_;
  size_t ready_count_ = 0;
  int64_t examined_ = 0;
  std::set<std::pair<int64_t, std::string>> delayed_;  // not_before, id
  std::set<std::string> running_;
  std::map<std::string, WorkerInfo> workers_;
  std::unordered_map<std::string, Progress> progress_;
  std::vector<std::pair<JobRecord, std::string>> writes_;
  std::vector<std::pair<std::string, std::string>> finished_runs_;
};

}  // namespace fleetcal::scheduler
