// Graceful drain over real processes on loopback: SIGTERM to a
// worker mid-job takes no new job, finishes (or, past its drain timeout, hands
// back) what it runs and exits 0; SIGTERM to the scheduler persists and exits
// 0, and a scheduler restarted on the same database completes the run with
// nothing lost or run twice. Requests go through scheduler::Client; the store
// is read directly once the scheduler has stopped.
#include "tests/loopback_cluster.h"

namespace fleetcal {
namespace {

using nlohmann::json;
using testing::Process;

class DrainTest : public testing::LoopbackClusterTest {
 protected:
  std::string Submit(int segments, bool with_evaluate) {
    return LoopbackClusterTest::Submit(segments, "sleep", with_evaluate ? "sleep" : "");
  }
  // How often the events of `job` say it was assigned to `worker`.
  static int Assignments(storage::Store& store, const std::string& job, const std::string& worker) {
    auto events = store.ListEvents(job);
    int n = 0;
    if (events.ok()) {
      for (const auto& e : *events) n += e.what.rfind("assigned to " + worker + " ", 0) == 0;
    }
    return n;
  }
  // How often `worker`, draining, handed `job` back unstarted (prefetched).
  static int HandedBack(storage::Store& store, const std::string& job, const std::string& worker) {
    auto events = store.ListEvents(job);
    int n = 0;
    if (events.ok()) {
      for (const auto& e : *events) {
        n += e.what == "handed back unstarted by draining worker " + worker;
      }
    }
    return n;
  }
};

TEST_F(DrainTest, WorkerSigtermFinishesItsJobTakesNoNewOneAndExitsZero) {
  StartScheduler(3000);
  Process& a = StartWorker("a", 1, 1500);
  std::string run = Submit(3, false);
  ASSERT_FALSE(run.empty());
  json s = WaitFor(run, 20'000, [](const json& s) { return !JobsOn(s, "a").empty(); });
  ASSERT_TRUE(s.is_object()) << "worker a never ran a job";
  const std::string job = JobsOn(s, "a")[0]["id"];
  a.Signal(SIGTERM);  // mid-job: the job sleeps 1.5 s
  EXPECT_EQ(a.Wait(10'000), 0);
  // It finished its job (first attempt) and took none of the two waiting ones.
  s = RunStatus(run);
  ASSERT_TRUE(s.is_object());
  int started = 0;
  for (const auto& j : s["jobs"]) {
    if (j["id"] == job) {
      EXPECT_EQ(j["state"], "succeeded") << j.dump();
      EXPECT_EQ(j["attempt"], 1);
    } else {
      EXPECT_EQ(j["state"], "queued") << j.dump();
      started += j["attempt"].get<int>();
    }
  }
  EXPECT_EQ(started, 0);
  StartWorker("b", 1, 50);
  s = WaitForEnd(run, 30'000);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  for (const auto& j : s["jobs"]) EXPECT_EQ(j["attempt"], 1) << j.dump();
  StopAllGracefully();
  auto store = OpenStore();
  ASSERT_TRUE(store);
  auto jobs = store->ListJobs(run);
  ASSERT_TRUE(jobs.ok());
  int handed_back = 0;
  for (const auto& j : *jobs) {
    handed_back += HandedBack(*store, j.id, "a");
    // The running job once; a waiting one at most prefetched to `a` and then
    // handed back unstarted (its attempt above is still 1).
    EXPECT_EQ(Assignments(*store, j.id, "a") - HandedBack(*store, j.id, "a"), j.id == job ? 1 : 0)
        << j.id;
    EXPECT_LE(Assignments(*store, j.id, "a"), 1) << j.id;
    auto arts = store->ListArtifacts(j.id);
    ASSERT_TRUE(arts.ok());
    EXPECT_EQ(arts->size(), 1u) << j.id;
  }
  // `a` (prefetch 1) held one waiting job while it ran its first.
  EXPECT_EQ(handed_back, 1);
  ExpectStoreChecks(*store);
}

TEST_F(DrainTest, WorkerSigtermHandsBackAJobThatOutlastsTheDrainTimeout) {
  // A lease far longer than the test: only the hand-back (BYE) can requeue it.
  StartScheduler(60'000);
  Process& slow = StartWorker("slow", 1, 120'000, /*drain_ms=*/300);
  std::string run = Submit(1, false);
  ASSERT_FALSE(run.empty());
  json s = WaitFor(run, 20'000, [](const json& s) { return !JobsOn(s, "slow").empty(); });
  ASSERT_TRUE(s.is_object()) << "worker slow never ran the job";
  slow.Signal(SIGTERM);
  // Only its drain timeout (300 ms) can end it this soon: the job runs 120 s.
  EXPECT_EQ(slow.Wait(10'000), 0);
  s = WaitFor(run, 5'000, [](const json& s) { return s["jobs"][0]["state"] == "queued"; });
  ASSERT_TRUE(s.is_object()) << "the job was not handed back: " << RunStatus(run).dump();
  EXPECT_NE(s["jobs"][0]["error"].get<std::string>().find("goodbye"), std::string::npos)
      << s.dump();
  StartWorker("fast", 1, 50);
  s = WaitForEnd(run, 30'000);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  EXPECT_EQ(s["jobs"][0]["attempt"], 2);
  StopAllGracefully();
  auto store = OpenStore();
  ASSERT_TRUE(store);
  auto arts = store->ListArtifacts(s["jobs"][0]["id"].get<std::string>());
  ASSERT_TRUE(arts.ok());
  ASSERT_EQ(arts->size(), 1u);
  EXPECT_EQ((*arts)[0].attempt, 2);  // nothing of the handed-back attempt was stored
  ExpectStoreChecks(*store);
}

TEST_F(DrainTest, WorkerSigtermWithTheSchedulerGoneExitsZeroWithinItsDrainTimeout) {
  StartScheduler(3000);
  Process& w = StartWorker("orphan", 1, 400, /*drain_ms=*/1000);
  std::string run = Submit(2, false);
  ASSERT_FALSE(run.empty());
  ASSERT_TRUE(WaitFor(run, 20'000, [](const json& s) { return !JobsOn(s, "orphan").empty(); })
                  .is_object());
  scheduler_->Kill();  // its result can never be acknowledged now
  w.Signal(SIGTERM);
  // Only its drain timeout (1 s) ends the wait for the acknowledgement: a
  // worker that waited for the scheduler would never exit.
  EXPECT_EQ(w.Wait(10'000), 0);
}

// A SIGTERM that arrives while the binary still loads its libraries (the
// first ~0.3 s, before main) would kill it (exit 143) under the default
// disposition: the product's worker and scheduler are spawned with the stop
// signals blocked, so they drain on it.
TEST_F(DrainTest, SigtermWhileStartingStillDrainsAndExitsZero) {
  for (int delay_ms : {0, 50, 300}) {
    Process worker;
    ASSERT_TRUE(worker.Start({FLEETCAL_BIN, "worker", "--connect", endpoint_, "--id", "early",
                              "--device", "cpu", "--scratch", (dir_ / "early-scratch").string()},
                             (dir_ / "early-worker.log").string()));
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
    worker.Signal(SIGTERM);
    EXPECT_EQ(worker.Wait(20'000), 0) << "worker, SIGTERM after " << delay_ms << " ms";

    Process sched;
    ASSERT_TRUE(sched.Start({FLEETCAL_BIN, "scheduler", "--db", db_, "--bind", endpoint_},
                            (dir_ / "early-scheduler.log").string()));
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
    sched.Signal(SIGTERM);
    EXPECT_EQ(sched.Wait(20'000), 0) << "scheduler, SIGTERM after " << delay_ms << " ms";
  }
  auto store = OpenStore();
  ASSERT_TRUE(store);
  ExpectStoreChecks(*store);
}

TEST_F(DrainTest, SchedulerSigtermPersistsExitsZeroAndARestartCompletesTheRun) {
  StartScheduler(3000);
  StartWorker("wa", 2, 250);
  StartWorker("wb", 2, 250);
  std::string run = Submit(10, true);  // 20 jobs
  ASSERT_FALSE(run.empty());
  json s = WaitFor(run, 30'000,
                   [](const json& s) { return s["counts"]["succeeded"].get<int>() >= 4; });
  ASSERT_TRUE(s.is_object());
  scheduler_->Signal(SIGTERM);
  ASSERT_EQ(scheduler_->Wait(10'000), 0);
  // It no longer answers.
  EXPECT_FALSE(Request(protocol::Type::kStatus, {{"limit", 1}}, 500).ok());
  int seen_succeeded = s["counts"]["succeeded"].get<int>();
  {
    auto store = OpenStore();
    ASSERT_TRUE(store);
    auto jobs = store->ListJobs(run);
    ASSERT_TRUE(jobs.ok());
    int stored = 0;
    for (const auto& j : *jobs) stored += j.state == storage::JobState::kSucceeded;
    EXPECT_GE(stored, seen_succeeded);  // what it reported is durable
    EXPECT_LT(stored, 20);
    ExpectStoreChecks(*store);
  }
  StartScheduler(3000);
  s = WaitForEnd(run, 60'000);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  EXPECT_EQ(s["counts"]["succeeded"], 20);
  StopAllGracefully();
  auto store = OpenStore();
  ASSERT_TRUE(store);
  auto jobs = store->ListJobs(run);
  ASSERT_TRUE(jobs.ok());
  for (const auto& j : *jobs) {
    auto arts = store->ListArtifacts(j.id);
    ASSERT_TRUE(arts.ok());
    ASSERT_EQ(arts->size(), 1u) << j.id;
    EXPECT_EQ((*arts)[0].attempt, j.attempt) << j.id;
  }
  auto metrics = store->ListMetrics(run);
  ASSERT_TRUE(metrics.ok());
  EXPECT_EQ(metrics->size(), 20u);
  ExpectStoreChecks(*store);
}

}  // namespace
}  // namespace fleetcal
