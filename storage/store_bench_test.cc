// Prints the store's persisted job transitions per second through UpdateJobs
// batches (the scheduler's hot path), against one transaction per transition
// in the same process. A figure to read, not a timing assertion.
#include <chrono>
#include <cstdio>

#include "storage/store.h"
#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

double TransitionsPerSecond(Store& store, std::vector<JobRecord>& jobs, size_t batch,
                            int rounds) {
  auto start = std::chrono::steady_clock::now();
  int64_t transitions = 0;
  for (int r = 0; r < rounds; ++r) {
    for (size_t i = 0; i < jobs.size(); i += batch) {
      std::vector<std::pair<JobRecord, std::string>> updates;
      for (size_t k = i; k < std::min(jobs.size(), i + batch); ++k) {
        JobRecord& job = jobs[k];
        job.state = job.state == JobState::kRunning ? JobState::kQueued : JobState::kRunning;
        job.attempt += 1;
        job.lease_owner = "worker-1";
        job.lease_expires_ms += 1000;
        job.timings["started"] = job.lease_expires_ms;
        updates.emplace_back(job, JobStateName(job.state));
      }
      Status status = store.UpdateJobs(updates);
      EXPECT_TRUE(status.ok()) << status;
      transitions += static_cast<int64_t>(updates.size());
    }
  }
  double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return transitions / seconds;
}

TEST_F(StoreTest, BenchUpdateJobsTransitionsPerSecond) {
  auto store = OpenStore();
  MakeRun(*store, "bench", 2000);
  auto jobs = store->ListJobs("bench");
  ASSERT_TRUE(jobs.ok());
  double single = TransitionsPerSecond(*store, *jobs, 1, 1);
  double batched = TransitionsPerSecond(*store, *jobs, 100, 5);
  std::printf("[store bench] UpdateJobs: %.0f transitions/s in batches of 100, "
              "%.0f/s one per transaction (x%.1f), synchronous=NORMAL\n",
              batched, single, batched / single);
  {
    // synchronous=FULL fsyncs the WAL at every commit: the price of power-loss
    // durability, per batch.
    StoreOptions full;
    full.path = db_path_;
    full.synchronous_full = true;
    auto durable = OpenStore(full);
    auto jobs_full = durable->ListJobs("bench");
    ASSERT_TRUE(jobs_full.ok());
    double batched_full = TransitionsPerSecond(*durable, *jobs_full, 100, 1);
    std::printf("[store bench] UpdateJobs: %.0f transitions/s in batches of 100 with "
                "synchronous=FULL (x%.2f of NORMAL)\n", batched_full, batched_full / batched);
    *jobs = *jobs_full;
  }
  // The transitions really persisted: the last state of every job is stored.
  auto stored = store->ListJobs("bench");
  ASSERT_TRUE(stored.ok());
  for (size_t i = 0; i < jobs->size(); ++i) {
    ASSERT_EQ((*stored)[i].attempt, (*jobs)[i].attempt);
    ASSERT_EQ((*stored)[i].state, (*jobs)[i].state);
  }
}

}  // namespace
}  // namespace fleetcal::storage
