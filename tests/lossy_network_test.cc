// The job system over a bad network: every worker and the CLI reach the
// scheduler through a fault-injecting proxy (tests/fault_proxy.h) on
// loopback, with CURVE on. Slow links must not lose or duplicate a job; a
// worker cut off longer than its lease loses its jobs to another worker and
// its late results are dropped; an upload reset mid-transfer leaves no
// corrupt blob; a scheduler killed and restarted behind slow links loses
// nothing.
#include <set>

#include "tests/cluster_test_fixture.h"
#include "tests/fault_proxy.h"

namespace fleetcal {
namespace {

using nlohmann::json;
using testing::ClusterTest;
using testing::FaultProxy;
using testing::LinkFaults;

// 50 ms each way with up to 20 ms of jitter, 2 MB/s: a link across a region.
constexpr LinkFaults kSlowLink{50, 20, 2e6};

class LossyNetworkTest : public ClusterTest {
 protected:
  // A proxy in front of the scheduler with `faults`, owned by the test.
  FaultProxy& AddProxy(const LinkFaults& faults) {
    proxies_.push_back(std::make_unique<FaultProxy>(port_, proxies_.size() + 1));
    EXPECT_TRUE(proxies_.back()->ok());
    proxies_.back()->SetLink(faults);
    return *proxies_.back();
  }
  // The ids of the jobs leased to `worker` now, and of those among them it
  // has reported progress on (a lease whose ASSIGN is still on the wire shows
  // as running too, but the worker has not started it).
  std::set<std::string> LeasedTo(const std::string& run, const std::string& worker, bool started_only) {
    std::set<std::string> ids;
    json s = Status(run);
    if (s.is_object())
      for (const auto& j : s["jobs"])
        if (j["state"] == "running" && j["worker"] == worker && (!started_only || j.value("stage", "") == "sleep"))
          ids.insert(j["id"].get<std::string>());
    return ids;
  }
  void TearDown() override {
    workers_.clear();
    proxies_.clear();
    ClusterTest::TearDown();
  }
  std::vector<std::unique_ptr<FaultProxy>> proxies_;
};

TEST_F(LossyNetworkTest, AHundredJobsOverSlowCurveLinksCompleteExactlyOnce) {
  ASSERT_NO_FATAL_FAILURE(UseCurve());
  scheduler_ = StartScheduler(3000);
  client_endpoint_ = AddProxy(kSlowLink).endpoint();
  StartWorker("wa", 2, 20, AddProxy(kSlowLink).endpoint());
  StartWorker("wb", 2, 20, AddProxy(kSlowLink).endpoint());
  std::string run = Submit(50, "sleep,sleep");  // 50 calibrate + 50 evaluate
  ASSERT_FALSE(run.empty());
  json s = WaitRun(run, 240);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  for (const auto& p : proxies_) EXPECT_GT(p->bytes_forwarded(), 0) << "every link carried the traffic";
  StopScheduler();
  ExpectExactlyOneResultPerJob(run, 100);
  ExpectStoreCheckPasses();
}

TEST_F(LossyNetworkTest, AWorkerPartitionedPastItsLeaseLosesItsJobAndItsLateResultIsDropped) {
  ASSERT_NO_FATAL_FAILURE(UseCurve());
  scheduler_log_level_ = "info";  // the log says which results were dropped
  scheduler_ = StartScheduler(1500);
  FaultProxy& victim_link = AddProxy(kSlowLink);
  // The victim's job outlasts the partition's start and ends during it: its
  // result can only arrive late, after the lease has gone elsewhere.
  StartWorker("victim", 1, 3000, victim_link.endpoint());
  std::string run = Submit(3, "sleep,");
  ASSERT_FALSE(run.empty());
  // Partitioned once the victim reports running a job (its heartbeats carry
  // the job's stage), so it holds an attempt that can only end late.
  std::set<std::string> started, held;
  for (int i = 0; i < 400 && started.empty(); ++i) {
    started = LeasedTo(run, "victim", /*started_only=*/true);
    if (started.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_FALSE(started.empty()) << "the victim never started a job";
  victim_link.Partition(true);
  // (A worker may hold a lease beyond its slots: the next job, prefetched.)
  held = LeasedTo(run, "victim", /*started_only=*/false);
  held.insert(started.begin(), started.end());
  StartWorker("survivor", 1, 200, AddProxy(kSlowLink).endpoint());
  // Held well past the lease (1.5 s) and past the victim's job (3 s).
  std::set<std::string> released;
  for (int i = 0; i < 100 && released.size() < held.size(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    json s = Status(run);
    if (!s.is_object()) continue;
    for (const auto& j : s["jobs"])
      if (held.count(j["id"].get<std::string>()) && j["attempt"].get<int>() >= 2)
        released.insert(j["id"].get<std::string>());
  }
  EXPECT_EQ(released, held) << "the partitioned worker's jobs were not all leased again";
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  victim_link.Partition(false);  // the victim comes back with its stale result
  json s = WaitRun(run, 120);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  // The victim comes back, and each of its attempt-1 jobs ends one of the two
  // ways a stale attempt does: its late result dropped by the scheduler, or
  // the attempt cancelled when the victim joins again. Both are logged (a
  // line at a time); wait for them as long as a loaded machine needs.
  auto read = [&](const std::string& name) {
    std::ifstream in(dir_ / name);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  auto ended = [&](const std::string& job, const std::string& scheduler_log, const std::string& victim_log) {
    return scheduler_log.find("stale result for " + job + " attempt 1 ") != std::string::npos ||
           victim_log.find(job + " attempt 1 cancelled by the scheduler") != std::string::npos;
  };
  std::string scheduler_log, victim_log;
  for (int i = 0; i < 300; ++i) {
    scheduler_log = read("scheduler.log");
    victim_log = read("victim.log");
    bool all = true;
    for (const std::string& job : started) all = all && ended(job, scheduler_log, victim_log);
    if (all) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  StopScheduler();
  // One success and one artifact per job, the bytes of the attempt that
  // counted, not the victim's.
  ExpectExactlyOneResultPerJob(run, 3);
  ExpectStoreCheckPasses();
  const size_t first_join = scheduler_log.find("worker victim joined");
  ASSERT_NE(first_join, std::string::npos);
  EXPECT_NE(scheduler_log.find("worker victim joined", first_join + 1), std::string::npos)
      << "the healed victim never joined again, so the test proved nothing";
  for (const std::string& job : started)
    EXPECT_TRUE(ended(job, scheduler_log, victim_log)) << job << ": its stale attempt was neither dropped nor cancelled";
}

TEST_F(LossyNetworkTest, ConnectionsResetMidRunAndASchedulerRestartBehindSlowLinksLoseNothing) {
  ASSERT_NO_FATAL_FAILURE(UseCurve());
  scheduler_ = StartScheduler(3000);
  client_endpoint_ = AddProxy(kSlowLink).endpoint();
  FaultProxy& link_a = AddProxy(kSlowLink);
  FaultProxy& link_b = AddProxy(kSlowLink);
  StartWorker("wa", 2, 150, link_a.endpoint());
  StartWorker("wb", 2, 150, link_b.endpoint());
  std::string run = Submit(20, "sleep,sleep");  // 40 jobs
  ASSERT_FALSE(run.empty());
  // Resets in the middle of the traffic (results, heartbeats, uploads).
  for (int k = 0; k < 3; ++k) {
    std::this_thread::sleep_for(std::chrono::milliseconds(700));
    link_a.ResetAll();
    link_b.ResetAll();
  }
  // Then the scheduler dies (kill -9) and comes back on the same store.
  scheduler_->Kill();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  scheduler_ = StartScheduler(3000);
  json s = WaitRun(run, 240);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  EXPECT_GT(link_a.connections_accepted() + link_b.connections_accepted(), 2) << "the workers reconnected";
  StopScheduler();
  ExpectExactlyOneResultPerJob(run, 40);
  ExpectStoreCheckPasses();
}

TEST_F(LossyNetworkTest, AnUploadCutMidTransferEndsWithTheWholeBlobStoredOnce) {
  ASSERT_NO_FATAL_FAILURE(UseCurve());
  scheduler_ = StartScheduler(5000);
  client_endpoint_ = AddProxy(kSlowLink).endpoint();
  // 3 MB adapters over a 1 MB/s link: each upload takes about 3 s.
  FaultProxy& link = AddProxy({50, 20, 1e6});
  StartWorker("w", 1, 50, link.endpoint(), {"--blob-bytes", "3000000"});
  std::string run = Submit(2, "sleep,");
  ASSERT_FALSE(run.empty());
  // Cut every connection twice while the first upload is under way.
  for (int cut = 0; cut < 2; ++cut) {
    const int64_t start = link.bytes_forwarded();
    for (int i = 0; i < 400 && link.bytes_forwarded() < start + 1'000'000; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    EXPECT_GE(link.bytes_forwarded(), start + 1'000'000) << "no upload in flight to cut";
    link.ResetAll();
  }
  json s = WaitRun(run, 240);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  StopScheduler();
  // Each stored blob is the attempt's own bytes, whole (store check verifies
  // every blob against its SHA-256 and size).
  ExpectExactlyOneResultPerJob(run, 2);
  ExpectStoreCheckPasses();
  auto store = OpenStore();
  ASSERT_TRUE(store.ok()) << store.status();
  auto jobs = (*store)->ListJobs(run);
  ASSERT_TRUE(jobs.ok());
  for (const auto& j : *jobs) {
    auto arts = (*store)->ListArtifacts(j.id);
    ASSERT_TRUE(arts.ok() && arts->size() == 1u);
    auto bytes = (*store)->ReadBlob((*arts)[0].sha256);
    ASSERT_TRUE(bytes.ok()) << bytes.status();
    const std::string header = "job=" + j.id + " attempt=" + std::to_string(j.attempt) + "\n";
    ASSERT_EQ(bytes->size(), header.size() + 3'000'000u) << j.id << ": a cut upload stored in part";
    EXPECT_EQ((*arts)[0].bytes, static_cast<int64_t>(bytes->size()));
    EXPECT_EQ(static_cast<unsigned char>(bytes->back()), (2'999'999 * 131 + 7) & 0xff) << "the tail is the job's";
  }
}

}  // namespace
}  // namespace fleetcal
