// Test helpers shared by the storage tests: a temporary folder per test and
// small runs to store.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "common/ids.h"
#include "storage/store.h"

namespace fleetcal::storage {

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("fleetcal_store_test_" + RandomHex(6));
    std::filesystem::create_directories(dir_);
    db_path_ = (dir_ / "fleetcal.db").string();
  }
  void TearDown() override {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  std::unique_ptr<Store> OpenStore(StoreOptions options = {}) {
    if (options.path.empty()) options.path = db_path_;
    auto store = Store::Open(options);
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(store).value() : nullptr;
  }

  static JobRecord MakeJob(const std::string& id, const std::string& run,
                           JobState state = JobState::kQueued, int priority = 0) {
    JobRecord job;
    job.id = id;
    job.run = run;
    job.kind = "calibrate";
    job.scenes = {"scene-" + id};
    job.state = state;
    job.priority = priority;
    job.spec = {{"segment", "/data/" + id}};
    return job;
  }

  // A run "run-N" with jobs "<run>-j0".. in state `state`.
  static void MakeRun(Store& store, const std::string& run_id, int jobs,
                      JobState state = JobState::kQueued) {
    RunRecord run;
    run.id = run_id;
    run.tag = "test";
    std::vector<SceneRecord> scenes;
    std::vector<JobRecord> records;
    for (int i = 0; i < jobs; ++i) {
      JobRecord job = MakeJob(run_id + "-j" + std::to_string(i), run_id, state);
      scenes.push_back({job.scenes[0], "/data/" + job.id, {{"frames", 10}}});
      records.push_back(job);
    }
    ASSERT_TRUE(store.CreateRun(run, scenes, records).ok());
  }

  // Marks a job running at `attempt` on "w1", as the scheduler would.
  static void StartJob(Store& store, const std::string& id, int attempt) {
    auto job = store.GetJob(id);
    ASSERT_TRUE(job.ok()) << job.status();
    job->state = JobState::kRunning;
    job->attempt = attempt;
    job->lease_owner = "w1";
    job->lease_expires_ms = 123456;
    ASSERT_TRUE(store.UpdateJob(*job, "assigned").ok());
  }

  std::filesystem::path dir_;
  std::string db_path_;
};

}  // namespace fleetcal::storage
