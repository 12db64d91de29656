#include "scheduler/job_table.h"

#include <gtest/gtest.h>

namespace fleetcal::scheduler {
namespace {

using storage::JobState;

constexpr int64_t kLease = 10'000;

JobRecord Job(const std::string& id, const std::string& run = "r1", int priority = 0,
              std::vector<std::string> deps = {}, const std::string& kind = "k") {
  JobRecord j;
  j.id = id;
  j.run = run;
  j.kind = kind;
  j.priority = priority;
  j.depends_on = std::move(deps);
  j.state = j.depends_on.empty() ? JobState::kQueued : JobState::kPending;
  j.max_attempts = 3;
  return j;
}

WorkerInfo Worker(const std::string& id, int slots, std::vector<std::string> kinds = {}) {
  WorkerInfo w;
  w.id = id;
  w.slots = slots;
  w.any_kind = kinds.empty();
  w.kinds = std::move(kinds);
  return w;
}

class JobTableTest : public ::testing::Test {
 protected:
  JobTableTest() : table_(&clock_, MakePolicy()) {}
  static Policy MakePolicy() {
    Policy p;
    p.lease_ms = kLease;
    p.backoff_base_ms = 1000;
    p.backoff_max_ms = 1'000'000;
    p.seed = 42;
    return p;
  }
  JobState State(const std::string& id) { return table_.Find(id)->state; }
  std::vector<std::string> DispatchIds() {
    std::vector<std::string> ids;
    for (const auto& a : table_.Dispatch()) ids.push_back(a.job.id);
    return ids;
  }
  FakeClock clock_;
  JobTable table_;
};

TEST_F(JobTableTest, HigherPriorityFirstFifoWithin) {
  table_.AddJobs({Job("a", "r1", 0), Job("b", "r1", 5), Job("c", "r1", 0), Job("d", "r1", 5)});
  table_.Hello(Worker("w1", 1), {});
  std::vector<std::string> order;
  for (int i = 0; i < 4; ++i) {
    auto a = table_.Dispatch();
    ASSERT_EQ(a.size(), 1u);
    order.push_back(a[0].job.id);
    EXPECT_TRUE(table_.IsCurrent("w1", a[0].job.id, 1));
    table_.ApplySucceeded(table_.SucceededRecord(a[0].job.id));
  }
  EXPECT_EQ(order, (std::vector<std::string>{"b", "d", "a", "c"}));
}

TEST_F(JobTableTest, SlotsBoundConcurrencyAndWorkSpreads) {
  table_.AddJobs({Job("a"), Job("b"), Job("c"), Job("d"), Job("e")});
  table_.Hello(Worker("w1", 2), {});
  table_.Hello(Worker("w2", 2), {});
  auto a = table_.Dispatch();
  ASSERT_EQ(a.size(), 4u);
  std::map<std::string, int> per_worker;
  for (const auto& x : a) per_worker[x.worker]++;
  EXPECT_EQ(per_worker["w1"], 2);
  EXPECT_EQ(per_worker["w2"], 2);
  EXPECT_TRUE(table_.Dispatch().empty());
  EXPECT_EQ(table_.ReadyCount(), 1u);
}

TEST_F(JobTableTest, LeaseExpiryRequeuesAndNextAttemptGoesElsewhere) {
  table_.AddJobs({Job("a")});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(table_.Dispatch().size(), 1u);
  table_.Hello(Worker("w2", 1), {});
  // w2 keeps beating, w1 goes silent.
  clock_.Advance(kLease / 2);
  std::vector<std::string> cancels;
  table_.Heartbeat("w2", {}, false, &cancels);
  clock_.Advance(kLease / 2 + 1);
  table_.Heartbeat("w2", {}, false, &cancels);
  table_.Tick();
  EXPECT_EQ(State("a"), JobState::kQueued);
  EXPECT_FALSE(table_.IsWorkerKnown("w1"));
  auto a = table_.Dispatch();
  ASSERT_EQ(a.size(), 1u);
  EXPECT_EQ(a[0].worker, "w2");
  EXPECT_EQ(a[0].job.attempt, 2);
}

TEST_F(JobTableTest, HeartbeatsRenewTheLease) {
  table_.AddJobs({Job("a")});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(table_.Dispatch().size(), 1u);
  std::vector<std::string> cancels;
  for (int i = 0; i < 5; ++i) {
    clock_.Advance(kLease * 3 / 4);
    table_.Heartbeat("w1", {{"a", 1, "train", 0.1 * i}}, false, &cancels);
    table_.Tick();
    EXPECT_EQ(State("a"), JobState::kRunning);
  }
  EXPECT_TRUE(cancels.empty());
  ASSERT_NE(table_.GetProgress("a"), nullptr);
  EXPECT_EQ(table_.GetProgress("a")->stage, "train");
}

TEST_F(JobTableTest, StaleAttemptResultChangesNothing) {
  table_.AddJobs({Job("a")});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(table_.Dispatch().size(), 1u);
  clock_.Advance(kLease + 1);
  table_.Tick();                  // w1 lost: attempt 1 is stale now
  table_.Hello(Worker("w2", 1), {});
  ASSERT_EQ(table_.Dispatch().size(), 1u);  // attempt 2 on w2
  table_.TakeWrites();
  EXPECT_FALSE(table_.IsCurrent("w1", "a", 1));
  EXPECT_FALSE(table_.IsCurrent("w2", "a", 1));
  EXPECT_FALSE(table_.IsCurrent("w1", "a", 2));
  EXPECT_TRUE(table_.IsCurrent("w2", "a", 2));
  // w1 comes back and still lists attempt 1: it is told to cancel, nothing moves.
  table_.Hello(Worker("w1", 1), {});
  std::vector<std::string> cancels;
  table_.Heartbeat("w1", {{"a", 1, "", 0}}, false, &cancels);
  EXPECT_EQ(cancels, std::vector<std::string>{"a"});
  EXPECT_EQ(State("a"), JobState::kRunning);
  EXPECT_EQ(table_.Find("a")->lease_owner, "w2");
  EXPECT_TRUE(table_.TakeWrites().empty());
}

TEST_F(JobTableTest, BackoffGrowsAndAttemptsAreBounded) {
  JobRecord j = Job("a");
  j.max_attempts = 4;
  table_.AddJobs({j});
  table_.Hello(Worker("w1", 1), {});
  int64_t last_delay = 0;
  for (int attempt = 1; attempt <= 4; ++attempt) {
    table_.Tick();
    auto a = table_.Dispatch();
    ASSERT_EQ(a.size(), 1u) << attempt;
    EXPECT_EQ(a[0].job.attempt, attempt);
    table_.ApplyFailed("a", "out of memory", /*retryable=*/true);
    if (attempt < 4) {
      ASSERT_EQ(State("a"), JobState::kQueued);
      int64_t delay = table_.Find("a")->not_before_ms - clock_.NowMs();
      EXPECT_GT(delay, last_delay);
      last_delay = delay;
      // Not dispatched before the backoff ends.
      clock_.Advance(delay - 1);
      table_.Tick();
      EXPECT_TRUE(table_.Dispatch().empty());
      clock_.Advance(1);
    }
  }
  EXPECT_EQ(State("a"), JobState::kFailed);
  EXPECT_GE(last_delay, 1000 * 4 / 2);  // third delay: at least half of base * 4
}

TEST_F(JobTableTest, PermanentErrorIsNotRetried) {
  table_.AddJobs({Job("a")});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(table_.Dispatch().size(), 1u);
  table_.ApplyFailed("a", "segment has no images", /*retryable=*/false);
  EXPECT_EQ(State("a"), JobState::kFailed);
  EXPECT_EQ(table_.Find("a")->attempt, 1);
  clock_.Advance(1'000'000);
  table_.Tick();
  EXPECT_TRUE(table_.Dispatch().empty());
}

TEST_F(JobTableTest, CancelWinsOverLateResult) {
  table_.AddJobs({Job("a")});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(table_.Dispatch().size(), 1u);
  std::vector<std::pair<std::string, std::string>> tell;
  auto n = table_.Cancel("a", &tell);
  ASSERT_TRUE(n.ok());
  EXPECT_EQ(tell, (std::vector<std::pair<std::string, std::string>>{{"w1", "a"}}));
  EXPECT_EQ(State("a"), JobState::kCancelled);
  // The worker's result arrives after the cancel: not current, dropped.
  EXPECT_FALSE(table_.IsCurrent("w1", "a", 1));
  // And the slot is free for other work.
  table_.AddJobs({Job("b")});
  EXPECT_EQ(DispatchIds(), std::vector<std::string>{"b"});
}

TEST_F(JobTableTest, EvaluateWaitsOnlyForItsOwnCalibrate) {
  table_.AddJobs({Job("c1"), Job("e1", "r1", 0, {"c1"}), Job("c2"), Job("e2", "r1", 0, {"c2"})});
  EXPECT_EQ(State("e1"), JobState::kPending);
  table_.Hello(Worker("w1", 2), {});
  auto a = DispatchIds();
  EXPECT_EQ(a, (std::vector<std::string>{"c1", "c2"}));
  table_.ApplySucceeded(table_.SucceededRecord("c1"));
  // No barrier: e1 is ready while c2 still runs.
  EXPECT_EQ(State("e1"), JobState::kQueued);
  EXPECT_EQ(State("e2"), JobState::kPending);
  EXPECT_EQ(DispatchIds(), std::vector<std::string>{"e1"});
}

TEST_F(JobTableTest, JobsOthersWaitOnGoBeforeFinishedScenesEvaluates) {
  // Three scenes, one slot: once c1 is done, e1 is ready, but c2 and c3
  // (each unblocking an evaluate) go first; then FIFO: the short evaluates
  // fill the end.
  table_.AddJobs({Job("c1"), Job("e1", "r1", 0, {"c1"}), Job("c2"), Job("e2", "r1", 0, {"c2"}),
                  Job("c3"), Job("e3", "r1", 0, {"c3"}), Job("solo")});
  table_.Hello(Worker("w1", 1), {});
  std::vector<std::string> order;
  for (int i = 0; i < 7; ++i) {
    auto a = DispatchIds();
    ASSERT_EQ(a.size(), 1u) << i;
    order.push_back(a[0]);
    table_.ApplySucceeded(table_.SucceededRecord(a[0]));
  }
  EXPECT_EQ(order, (std::vector<std::string>{"c1", "c2", "c3", "e1", "e2", "e3", "solo"}));
  // Priority still comes first.
  table_.AddJobs({Job("c4", "r2"), Job("e4", "r2", 0, {"c4"}), Job("urgent", "r2", 9)});
  EXPECT_EQ(DispatchIds(), std::vector<std::string>{"urgent"});
}

TEST_F(JobTableTest, RunCountsFollowEveryTransition) {
  table_.AddJobs({Job("c1"), Job("e1", "r1", 0, {"c1"}), Job("x")});
  auto at = [&](JobState s) { return table_.RunCounts("r1")[static_cast<size_t>(s)]; };
  EXPECT_EQ(at(JobState::kQueued), 2);
  EXPECT_EQ(at(JobState::kPending), 1);
  table_.Hello(Worker("w1", 2), {});
  ASSERT_EQ(DispatchIds().size(), 2u);
  EXPECT_EQ(at(JobState::kRunning), 2);
  EXPECT_EQ(at(JobState::kQueued), 0);
  table_.ApplySucceeded(table_.SucceededRecord("c1"));
  table_.ApplyFailed("x", "bad", false);
  EXPECT_EQ(at(JobState::kSucceeded), 1);
  EXPECT_EQ(at(JobState::kFailed), 1);
  EXPECT_EQ(at(JobState::kQueued), 1);  // e1
  EXPECT_EQ(at(JobState::kPending), 0);
  int total = 0;
  for (int n : table_.RunCounts("r1")) total += n;
  EXPECT_EQ(total, 3);
  for (int n : table_.RunCounts("unknown")) EXPECT_EQ(n, 0);
}

TEST_F(JobTableTest, FinishedRunIsEvictedAndCanBeLoadedBack) {
  table_.AddJobs({Job("c1"), Job("e1", "r1", 0, {"c1"}), Job("x", "r2")});
  table_.Hello(Worker("w1", 1), {});
  EXPECT_FALSE(table_.EvictRun("r1"));  // unfinished: kept
  ASSERT_EQ(DispatchIds(), std::vector<std::string>{"c1"});
  table_.ApplySucceeded(table_.SucceededRecord("c1"));
  ASSERT_EQ(DispatchIds(), std::vector<std::string>{"e1"});
  table_.ApplySucceeded(table_.SucceededRecord("e1"));
  JobRecord c1 = *table_.Find("c1"), e1 = *table_.Find("e1");
  EXPECT_TRUE(table_.EvictRun("r1"));
  EXPECT_FALSE(table_.HasRun("r1"));
  EXPECT_EQ(table_.Find("c1"), nullptr);
  EXPECT_EQ(table_.JobCount(), 1u);  // r2's job only
  // A late result for an evicted job is stale; r2 goes on.
  EXPECT_FALSE(table_.IsCurrent("w1", "e1", 1));
  EXPECT_EQ(DispatchIds(), std::vector<std::string>{"x"});
  // Loaded back (as RETRY does from the store), the run is whole again.
  table_.AddJobs({c1, e1});
  EXPECT_EQ(table_.RunState("r1"), "succeeded");
  EXPECT_EQ(table_.RunCounts("r1")[static_cast<size_t>(JobState::kSucceeded)], 2);
}

TEST_F(JobTableTest, FailedCalibrateFailsItsEvaluateAndTheRun) {
  table_.AddJobs({Job("c1"), Job("e1", "r1", 0, {"c1"})});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(DispatchIds(), std::vector<std::string>{"c1"});
  table_.ApplyFailed("c1", "bad segment", false);
  EXPECT_EQ(State("e1"), JobState::kFailed);
  auto runs = table_.TakeFinishedRuns();
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0], (std::pair<std::string, std::string>{"r1", "failed"}));
}

TEST_F(JobTableTest, RetryRequeuesTheJobAndItsDependents) {
  table_.AddJobs({Job("c1"), Job("e1", "r1", 0, {"c1"})});
  table_.Hello(Worker("w1", 1), {});
  ASSERT_EQ(DispatchIds(), std::vector<std::string>{"c1"});
  table_.ApplyFailed("c1", "bad segment", false);
  EXPECT_FALSE(table_.Retry("e1").ok());  // its dependency failed: retry that
  auto n = table_.Retry("c1");
  ASSERT_TRUE(n.ok()) << n.status();
  EXPECT_EQ(*n, 2);
  EXPECT_EQ(State("c1"), JobState::kQueued);
  EXPECT_EQ(State("e1"), JobState::kPending);
  auto a = table_.Dispatch();
  ASSERT_EQ(a.size(), 1u);
  EXPECT_EQ(a[0].job.attempt, 2);
  table_.ApplySucceeded(table_.SucceededRecord("c1"));
  EXPECT_EQ(State("e1"), JobState::kQueued);
  EXPECT_FALSE(table_.Retry("c1").ok());  // succeeded jobs are not retried
}

TEST_F(JobTableTest, RecoveryRequeuesExpiredLeasesAndKeepsLiveOnes) {
  int64_t now = clock_.NowMs();
  JobRecord dead = Job("dead");
  dead.state = JobState::kRunning;
  dead.attempt = 1;
  dead.lease_owner = "w1";
  dead.lease_expires_ms = now - 1;
  JobRecord live = Job("live");
  live.state = JobState::kRunning;
  live.attempt = 2;
  live.lease_owner = "w2";
  live.lease_expires_ms = now + 5000;
  JobRecord done = Job("done");
  done.state = JobState::kSucceeded;
  JobRecord waits = Job("waits", "r1", 0, {"done"});
  table_.Recover({dead, live, done, waits});
  EXPECT_EQ(State("dead"), JobState::kQueued);
  EXPECT_EQ(State("live"), JobState::kRunning);
  EXPECT_EQ(State("waits"), JobState::kQueued);
  // w2 reconnects still running its attempt: it keeps it, and its result counts.
  table_.Hello(Worker("w2", 1), {{"live", 2, "", 0}});
  EXPECT_TRUE(table_.IsCurrent("w2", "live", 2));
  clock_.Advance(kLease - 1);
  table_.Tick();
  EXPECT_EQ(State("live"), JobState::kRunning);
  // A worker that reconnects without its job loses it at once.
  JobTable other(&clock_, MakePolicy());
  other.Recover({live});
  other.Hello(Worker("w2", 1), {});
  EXPECT_EQ(other.Find("live")->state, JobState::kQueued);
}

TEST_F(JobTableTest, RecoveredRunThatHadFinishedIsReported) {
  JobRecord a = Job("a");
  a.state = JobState::kSucceeded;
  table_.Recover({a});
  auto runs = table_.TakeFinishedRuns();
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0].second, "succeeded");
}

TEST_F(JobTableTest, DrainingAndKindFilteredWorkersGetNoUnfitWork) {
  table_.AddJobs({Job("a", "r1", 0, {}, "calibrate"), Job("b", "r1", 0, {}, "sleep")});
  table_.Hello(Worker("w1", 2, {"sleep"}), {});
  EXPECT_EQ(DispatchIds(), std::vector<std::string>{"b"});
  std::vector<std::string> cancels;
  table_.Hello(Worker("w2", 2), {});
  table_.Heartbeat("w2", {}, /*draining=*/true, &cancels);
  EXPECT_TRUE(table_.Dispatch().empty());
}

TEST_F(JobTableTest, WritesCarryEveryTransitionOnce) {
  table_.AddJobs({Job("a")});
  table_.Hello(Worker("w1", 1), {});
  table_.Dispatch();
  auto w = table_.TakeWrites();
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(w[0].first.state, JobState::kRunning);
  EXPECT_EQ(w[0].first.attempt, 1);
  EXPECT_TRUE(table_.TakeWrites().empty());
  // Success is written by CommitResult, not by the table.
  table_.ApplySucceeded(table_.SucceededRecord("a"));
  EXPECT_TRUE(table_.TakeWrites().empty());
  EXPECT_EQ(table_.RunState("r1"), "succeeded");
}

TEST_F(JobTableTest, PrefetchHoldsOneMoreJobPerWorkerOnlyWhileTheQueueCoversEveryWorker) {
  std::vector<JobRecord> jobs;
  for (int i = 0; i < 5; ++i) jobs.push_back(Job("j" + std::to_string(i)));
  table_.AddJobs(jobs);
  WorkerInfo a = Worker("a", 1), b = Worker("b", 1);
  a.prefetch = b.prefetch = 1;
  table_.Hello(a, {});
  table_.Hello(b, {});
  // 5 ready, 2 workers: one each to run, then 3 left >= 2 workers: one each held.
  EXPECT_EQ(DispatchIds(), (std::vector<std::string>{"j0", "j1", "j2", "j3"}));
  EXPECT_EQ(table_.workers().at("a").jobs.size(), 2u);
  EXPECT_EQ(table_.workers().at("b").jobs.size(), 2u);
  EXPECT_TRUE(DispatchIds().empty());  // full: slots + prefetch
  // j0 done on a: 1 ready job left < 2 workers: a gets no new held job.
  table_.ApplySucceeded(table_.SucceededRecord("j0"));
  EXPECT_TRUE(DispatchIds().empty());
  // A worker without prefetch is never given more than its slots.
  table_.ApplySucceeded(table_.SucceededRecord("j2"));  // a's held job ran and finished
  WorkerInfo c = Worker("c", 1);
  table_.Hello(c, {});
  auto next = DispatchIds();  // a has a free slot, c too: j4 to one of them, as a run
  ASSERT_EQ(next.size(), 1u);
  EXPECT_EQ(next[0], "j4");
}

TEST_F(JobTableTest, UnassignQueuesTheJobAgainWithItsAttemptAsBefore) {
  table_.AddJobs({Job("j")});
  table_.Hello(Worker("a", 1), {});
  auto as = table_.Dispatch();
  ASSERT_EQ(as.size(), 1u);
  EXPECT_EQ(as[0].job.attempt, 1);
  EXPECT_TRUE(table_.Unassign(as[0], "not sent"));
  EXPECT_EQ(State("j"), JobState::kQueued);
  EXPECT_EQ(table_.Find("j")->attempt, 0);
  EXPECT_TRUE(table_.workers().at("a").jobs.empty());
  EXPECT_FALSE(table_.Unassign(as[0], "again"));  // no longer current
  auto again = table_.Dispatch();
  ASSERT_EQ(again.size(), 1u);
  EXPECT_EQ(again[0].job.attempt, 1);
}

TEST_F(JobTableTest, AHelloDoesNotRequeueJobsWhoseAssignCrossedIt) {
  table_.AddJobs({Job("a"), Job("b")});
  table_.Hello(Worker("w", 1), {});
  auto first = table_.Dispatch();
  ASSERT_EQ(first.size(), 1u);
  // A second HELLO sent before the worker received that ASSIGN: it reports
  // an older seq and lists nothing; the job stays with it.
  table_.Hello(Worker("w", 1), {}, first[0].seq - 1);
  EXPECT_EQ(State(first[0].job.id), JobState::kRunning);
  EXPECT_EQ(table_.Find(first[0].job.id)->attempt, 1);
  // Having received it and not listing it, the worker has lost it: requeued.
  table_.Hello(Worker("w", 1), {}, first[0].seq);
  EXPECT_EQ(State(first[0].job.id), JobState::kQueued);
  // Without a seq (an older worker, or a fresh process), unlisted means lost.
  auto second = table_.Dispatch();
  ASSERT_EQ(second.size(), 1u);
  EXPECT_GT(second[0].seq, first[0].seq);
  table_.Hello(Worker("w", 1), {});
  EXPECT_EQ(State(second[0].job.id), JobState::kQueued);
  // A restarted scheduler numbers its assignments above its predecessor's.
  clock_.Advance(1);
  JobTable restarted(&clock_, MakePolicy());
  restarted.AddJobs({Job("c")});
  restarted.Hello(Worker("w", 1), {});
  auto third = restarted.Dispatch();
  ASSERT_EQ(third.size(), 1u);
  EXPECT_GT(third[0].seq, second[0].seq);
}

// A large queue of a kind no connected worker takes costs a dispatch pass
// nothing: the pass looks at the jobs it can assign, and the order across
// kinds stays the one priority, critical path and FIFO give.
class DispatchByKindTest : public JobTableTest {
 protected:
  // `n` dispatches of one job each, every one succeeding before the next:
  // the jobs in the order they went.
  std::vector<std::string> OneAtATime(int n) {
    std::vector<std::string> order;
    for (int i = 0; i < n; ++i) {
      auto a = table_.Dispatch();
      EXPECT_EQ(a.size(), 1u);
      if (a.size() != 1) break;
      order.push_back(a[0].job.id);
      table_.ApplySucceeded(table_.SucceededRecord(a[0].job.id));
    }
    return order;
  }
};

TEST_F(DispatchByKindTest, QueuedJobsOfAKindNoWorkerTakesAreNotWalked) {
  std::vector<JobRecord> parked;
  for (int i = 0; i < 5000; ++i) parked.push_back(Job("p" + std::to_string(i), "r1", 0, {}, "parked"));
  table_.AddJobs(parked);
  table_.AddJobs({Job("a0", "r2", 0, {}, "a"), Job("a1", "r2", 0, {}, "a"), Job("a2", "r2", 0, {}, "a")});
  table_.Hello(Worker("w1", 1, {"a"}), {});
  const int64_t before = table_.DispatchExamined();
  EXPECT_EQ(OneAtATime(3), (std::vector<std::string>{"a0", "a1", "a2"}));
  // Three passes, each assigning one job (and the prefetch pass looking at
  // one more): never the 5,000 parked jobs ahead of them.
  EXPECT_LE(table_.DispatchExamined() - before, 12);
  EXPECT_EQ(table_.ReadyCount(), 5000u);
  // A worker that takes them arrives: they go, in FIFO order.
  table_.Hello(Worker("w2", 2, {"parked"}), {});
  std::vector<std::string> first;
  for (const auto& a : table_.Dispatch()) first.push_back(a.job.id);
  ASSERT_GE(first.size(), 2u);
  EXPECT_EQ(first[0], "p0");
  EXPECT_EQ(first[1], "p1");
}

TEST_F(DispatchByKindTest, AWorkerOfSeveralKindsGetsThemInPriorityThenFifoOrder) {
  table_.AddJobs({Job("x0", "r1", 0, {}, "x"), Job("y0", "r1", 0, {}, "y"),
                  Job("x1", "r1", 5, {}, "x"), Job("z0", "r1", 9, {}, "z"),
                  Job("y1", "r1", 5, {}, "y")});
  table_.Hello(Worker("w1", 1, {"x", "y"}), {});
  EXPECT_EQ(OneAtATime(4), (std::vector<std::string>{"x1", "y1", "x0", "y0"}));
  EXPECT_TRUE(table_.Dispatch().empty());
  EXPECT_EQ(table_.ReadyCount(), 1u);  // z0: no worker takes it
}

}  // namespace
}  // namespace fleetcal::scheduler
