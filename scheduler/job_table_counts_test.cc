// The table's counters (per run by state, and by kind and state) against a
// full recount of the run's jobs, after every step of a random sequence of
// submits, dispatches, results, failures, lost leases, retries, cancels,
// evictions and scheduler restarts (recovery from a store the test keeps the
// way the loop does: AddJobs' rows, then every write and committed result).
// A transition that forgot a counter makes a recount disagree.
#include <algorithm>
#include <map>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "scheduler/job_table.h"

namespace fleetcal::scheduler {
namespace {

using storage::JobFilter;
using storage::JobState;

constexpr int64_t kLease = 10'000;

Policy TestPolicy() {
  Policy p;
  p.lease_ms = kLease;
  p.backoff_base_ms = 100;
  p.backoff_max_ms = 1000;
  p.seed = 7;
  return p;
}

WorkerInfo Worker(const std::string& id, int slots) {
  WorkerInfo w;
  w.id = id;
  w.slots = slots;
  return w;
}

// What the store would hold: each job's last written row, and which runs
// are finished (their status written, then evicted from the table).
class FakeStore {
 public:
  void Add(const std::vector<JobRecord>& jobs) {
    for (const auto& j : jobs) {
      rows_[j.id] = j;
      order_[j.run].push_back(j.id);
    }
  }
  void Write(const JobRecord& w) {
    JobRecord& r = rows_.at(w.id);
    r.state = w.state;
    r.attempt = w.attempt;
    r.max_attempts = w.max_attempts;
    r.lease_owner = w.lease_owner;
    r.lease_expires_ms = w.lease_expires_ms;
    r.not_before_ms = w.not_before_ms;
    r.timings = w.timings;
    r.error = w.error;
    r.error_retryable = w.error_retryable;
  }
  std::vector<JobRecord> JobsOf(const std::string& run) const {
    std::vector<JobRecord> out;
    for (const auto& id : order_.at(run)) out.push_back(rows_.at(id));
    return out;
  }
  std::vector<std::string> Runs() const {
    std::vector<std::string> out;
    for (const auto& [run, ids] : order_) out.push_back(run);
    return out;
  }
  std::set<std::string> finished;  // run ids whose final status was written

 private:
  std::map<std::string, JobRecord> rows_;
  std::map<std::string, std::vector<std::string>> order_;
};

class CountsTest : public ::testing::Test {
 protected:
  CountsTest() : table_(std::make_unique<JobTable>(&clock_, TestPolicy())) {}

  // A run of `scenes` scenes: one calibrate job per two scenes and one
  // evaluate job per scene depending on its calibrate job.
  std::vector<JobRecord> NewRun(int scenes) {
    const std::string run = "run" + std::to_string(next_run_++);
    std::vector<JobRecord> jobs;
    for (int s = 0; s < scenes; s += 2) {
      JobRecord cal;
      cal.id = run + ".c" + std::to_string(s);
      cal.run = run;
      cal.kind = "calibrate";
      cal.state = JobState::kQueued;
      cal.max_attempts = 2;
      for (int i = s; i < std::min(scenes, s + 2); ++i) cal.scenes.push_back(run + "-s" + std::to_string(i));
      jobs.push_back(cal);
      for (const auto& scene : cal.scenes) {
        JobRecord ev;
        ev.id = run + ".e" + scene;
        ev.run = run;
        ev.kind = "evaluate";
        ev.state = JobState::kPending;
        ev.max_attempts = 2;
        ev.scenes = {scene};
        ev.depends_on = {cal.id};
        jobs.push_back(ev);
      }
    }
    return jobs;
  }

  // What the loop's Flush does: writes stored, finished runs written and
  // evicted.
  void Flush() {
    for (const auto& [w, event] : table_->TakeWrites()) store_.Write(w);
    for (const auto& [run, state] : table_->TakeFinishedRuns()) {
      store_.finished.insert(run);
      EXPECT_TRUE(table_->EvictRun(run)) << run;
    }
  }

  void Restart() {
    Flush();
    table_ = std::make_unique<JobTable>(&clock_, TestPolicy());
    std::vector<JobRecord> active;
    for (const auto& run : store_.Runs()) {
      if (store_.finished.count(run)) continue;
      for (const auto& j : store_.JobsOf(run)) active.push_back(j);
    }
    table_->Recover(active);
    Flush();
    leases_.clear();
  }

  // Loads a finished run back (the scheduler's AdoptRun before a RETRY).
  void Adopt(const std::string& run) {
    if (table_->HasRun(run)) return;
    table_->AddJobs(store_.JobsOf(run));
    store_.finished.erase(run);
  }

  void ExpectCountersMatchARecount() {
    for (const auto& run : table_->RunIds()) {
      int64_t total = 0;
      auto jobs = table_->RunJobPage(run, {}, 0, -1, &total);
      ASSERT_EQ(total, static_cast<int64_t>(jobs.size()));
      JobTable::StateCounts by_state{};
      JobTable::KindCounts by_kind;
      bool unfinished = false;
      for (const JobRecord* j : jobs) {
        ++by_state[static_cast<size_t>(j->state)];
        ++by_kind[j->kind][static_cast<size_t>(j->state)];
        unfinished |= !storage::IsTerminal(j->state);
      }
      ASSERT_EQ(table_->RunCounts(run), by_state) << run << " at step " << step_;
      // Kinds whose jobs all moved on keep a row of zeros: compare non-zero rows.
      JobTable::KindCounts kept = table_->RunKindCounts(run);
      for (auto it = kept.begin(); it != kept.end();) {
        it = std::all_of(it->second.begin(), it->second.end(), [](int n) { return n == 0; })
                 ? kept.erase(it)
                 : std::next(it);
      }
      ASSERT_EQ(kept, by_kind) << run << " at step " << step_;
      if (unfinished) ASSERT_EQ(table_->RunState(run), "active") << run;
    }
  }

  // A random page of a random run against filtering the whole list.
  void ExpectAPageMatchesTheFilteredList(std::mt19937& rng) {
    auto runs = table_->RunIds();
    if (runs.empty()) return;
    const std::string run = runs[rng() % runs.size()];
    int64_t total = 0;
    auto all = table_->RunJobPage(run, {}, 0, -1, &total);
    JobFilter f;
    for (int s = 0; s < 6; ++s) {
      if (rng() % 3 == 0) f.states.push_back(static_cast<JobState>(s));
    }
    if (rng() % 3 == 0 && !all.empty()) f.scene = all[rng() % all.size()]->scenes[0];
    std::vector<const JobRecord*> want;
    for (const JobRecord* j : all) {
      if (f.Matches(*j)) want.push_back(j);
    }
    const int64_t offset = rng() % (want.size() + 2), limit = rng() % 5;
    int64_t matched = -1;
    auto page = table_->RunJobPage(run, f, offset, limit, &matched);
    EXPECT_EQ(matched, static_cast<int64_t>(want.size()));
    std::vector<const JobRecord*> expected;
    for (int64_t i = offset; i < static_cast<int64_t>(want.size()) && i < offset + limit; ++i) {
      expected.push_back(want[i]);
    }
    EXPECT_EQ(page, expected) << run << " offset " << offset << " limit " << limit;
  }

  FakeClock clock_;
  std::unique_ptr<JobTable> table_;
  FakeStore store_;
  std::vector<Assignment> leases_;  // assignments made, current or not
  int next_run_ = 0;
  int step_ = 0;
};

TEST_F(CountsTest, CountersAgreeWithARecountAfterEveryStep) {
  std::mt19937 rng(20261218);
  auto pick_job = [&]() -> std::string {
    auto runs = table_->RunIds();
    if (runs.empty()) return "";
    int64_t n = 0;
    auto jobs = table_->RunJobPage(runs[rng() % runs.size()], {}, 0, -1, &n);
    return jobs.empty() ? "" : jobs[rng() % jobs.size()]->id;
  };
  std::set<std::string> seen_kinds_of_step;
  for (step_ = 0; step_ < 3000; ++step_) {
    const int op = static_cast<int>(rng() % 100);
    if (op < 6 || table_->RunIds().empty()) {
      auto jobs = NewRun(1 + static_cast<int>(rng() % 6));
      store_.Add(jobs);
      table_->AddJobs(jobs);
      seen_kinds_of_step.insert("submit");
    } else if (op < 30) {
      for (const char* w : {"w1", "w2"}) {
        if (!table_->IsWorkerKnown(w) || !table_->workers().at(w).registered) {
          table_->Hello(Worker(w, 2), {});
        }
      }
      for (auto& a : table_->Dispatch()) leases_.push_back(std::move(a));
      seen_kinds_of_step.insert("dispatch");
    } else if (op < 55 && !leases_.empty()) {
      const Assignment a = leases_[rng() % leases_.size()];
      if (table_->IsCurrent(a.worker, a.job.id, a.job.attempt)) {
        JobRecord done = table_->SucceededRecord(a.job.id);
        store_.Write(done);  // CommitResult
        table_->ApplySucceeded(done);
        seen_kinds_of_step.insert("result");
      }
    } else if (op < 67 && !leases_.empty()) {
      const Assignment a = leases_[rng() % leases_.size()];
      if (table_->IsCurrent(a.worker, a.job.id, a.job.attempt)) {
        table_->ApplyFailed(a.job.id, "boom", rng() % 2 == 0);
        seen_kinds_of_step.insert("failure");
      }
    } else if (op < 75) {
      // Retry a job or a whole run, finished runs loaded back first.
      auto runs = store_.Runs();
      const std::string run = runs[rng() % runs.size()];
      Adopt(run);
      int64_t n = 0;
      auto jobs = table_->RunJobPage(run, {{JobState::kFailed, JobState::kCancelled}, ""}, 0, -1, &n);
      const std::string id = jobs.empty() || rng() % 2 ? run : jobs[rng() % jobs.size()]->id;
      if (table_->Retry(id).ok()) seen_kinds_of_step.insert("retry");
    } else if (op < 82) {
      std::vector<std::pair<std::string, std::string>> tell;
      const std::string id = rng() % 3 == 0 ? table_->RunIds()[0] : pick_job();
      if (!id.empty() && table_->Cancel(id, &tell).ok()) seen_kinds_of_step.insert("cancel");
    } else if (op < 90) {
      // Silent workers: their leases expire and their jobs are requeued
      // (or fail, attempts spent); backoffs end.
      clock_.Advance(kLease + 1 + static_cast<int64_t>(rng() % 1000));
      table_->Tick();
      seen_kinds_of_step.insert("lease expiry");
    } else if (op < 96) {
      clock_.Advance(500);
      table_->Tick();
    } else {
      Restart();
      seen_kinds_of_step.insert("restart");
    }
    Flush();
    ExpectCountersMatchARecount();
    ExpectAPageMatchesTheFilteredList(rng);
    if (HasFatalFailure()) return;
  }
  // The sequence went through every kind of step, so each was checked.
  EXPECT_EQ(seen_kinds_of_step,
            (std::set<std::string>{"submit", "dispatch", "result", "failure", "retry", "cancel",
                                   "lease expiry", "restart"}));
}

TEST_F(CountsTest, LoadsMoveWithEveryRunLoadedSoReadersDropCountsOfRetriedRuns) {
  const int64_t before = table_->loads();
  auto jobs = NewRun(2);
  store_.Add(jobs);
  table_->AddJobs(jobs);
  EXPECT_GT(table_->loads(), before);
  const int64_t after_submit = table_->loads();
  table_->AddJobs({});  // nothing loaded, nothing moves
  EXPECT_EQ(table_->loads(), after_submit);
  std::vector<std::pair<std::string, std::string>> tell;
  ASSERT_TRUE(table_->Cancel(jobs[0].run, &tell).ok());
  Flush();
  ASSERT_FALSE(table_->HasRun(jobs[0].run));
  Adopt(jobs[0].run);  // what a RETRY of the finished run does
  EXPECT_GT(table_->loads(), after_submit);
}

}  // namespace
}  // namespace fleetcal::scheduler
