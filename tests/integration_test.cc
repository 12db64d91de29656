// The job system with real processes on loopback: a `fleetcal scheduler`, test
// workers (tests/test_worker_main.cc: the real worker plus a "sleep" kind) and
// the CLI. Every process is killed and reaped by its Process destructor, even
// when an assertion fails.
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "storage/store.h"
#include "tests/cluster_test_fixture.h"
#include "tests/process.h"

namespace fleetcal {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::ClusterTest;
using testing::Process;

TEST_F(ClusterTest, ThreeWorkersRunTwoHundredJobs) {
  scheduler_ = StartScheduler(3000);
  for (const char* id : {"wa", "wb", "wc"}) StartWorker(id, 2, 20);
  std::string run = Submit(100, "sleep,sleep");  // 100 calibrate + 100 evaluate
  ASSERT_FALSE(run.empty());
  json s = WaitRun(run, 120);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  EXPECT_EQ(s["counts"]["succeeded"], 200);
  ASSERT_EQ(s["jobs"].size(), 200u);
  std::set<std::string> workers_used;
  for (const auto& j : s["jobs"]) {
    EXPECT_EQ(j["state"], "succeeded");
    EXPECT_EQ(j["attempt"], 1);
    EXPECT_EQ(j["error"], nullptr);
    // A finished job still names the worker that ran it.
    ASSERT_TRUE(j["worker"].is_string()) << j.dump();
    workers_used.insert(j["worker"].get<std::string>());
  }
  EXPECT_GE(workers_used.size(), 2u);
  for (const auto& w : workers_used) EXPECT_TRUE(w == "wa" || w == "wb" || w == "wc") << w;
  // Every job's log reached the store.
  std::string logs;
  EXPECT_EQ(Cli({"logs", s["jobs"][0]["id"], "--connect", endpoint_}, &logs), 0);
  EXPECT_NE(logs.find("sleeping 20 ms"), std::string::npos) << logs;
  EXPECT_EQ(Cli({"logs", s["jobs"][0]["id"], "--json", "--connect", endpoint_}, &logs), 0);
  {
    std::istringstream lines(logs);
    std::string line;
    int n = 0;
    while (std::getline(lines, line)) {
      auto l = json::parse(line, nullptr, false);
      ASSERT_TRUE(l.is_object() && l["line"].is_string() && l["attempt"] == 1) << line;
      ++n;
    }
    EXPECT_GT(n, 0);
  }
  // --watch on a 200-job run: one screen (the bar, no rows once all
  // succeeded); with --json one object per line and no terminal codes.
  std::string watch;
  EXPECT_EQ(Cli({"status", run, "--watch", "--connect", endpoint_}, &watch), 0);
  EXPECT_NE(watch.find("200/200 done"), std::string::npos) << watch;
  EXPECT_LE(std::count(watch.begin(), watch.end(), '\n'), 3) << watch;
  EXPECT_EQ(Cli({"status", run, "--watch", "--json", "--connect", endpoint_}, &watch), 0);
  EXPECT_EQ(watch.find('\033'), std::string::npos);
  EXPECT_EQ(json::parse(watch)["counts"]["succeeded"], 200) << watch;
  // The adapter of a scene can be pulled, checksum-verified.
  std::string pulled;
  EXPECT_EQ(Cli({"pull", "seg7", "-o", (dir_ / "pulled").string(), "--connect", endpoint_},
                &pulled),
            0)
      << pulled;
  EXPECT_TRUE(fs::exists(dir_ / "pulled" / "adapter.bin"));
  for (auto& [id, w] : workers_) {
    w->Signal(SIGTERM);
    EXPECT_EQ(w->Wait(10'000), 0) << id;  // drains cleanly
  }
  StopScheduler();
  ExpectExactlyOneResultPerJob(run, 200);
  ExpectStoreCheckPasses();
}

TEST_F(ClusterTest, KilledWorkersJobCompletesElsewhereOnce) {
  scheduler_ = StartScheduler(1500);
  // The victim sleeps far longer than the test waits: it is always killed mid-job.
  StartWorker("victim", 1, 60000);
  std::string run = Submit(3, "sleep,");
  ASSERT_FALSE(run.empty());
  // Wait until the victim holds a job, then kill -9 it mid-job.
  std::string victim_job;
  for (int i = 0; i < 100 && victim_job.empty(); ++i) {
    json s = Status(run);
    if (s.is_object()) {
      for (const auto& j : s["jobs"]) {
        if (j["state"] == "running" && j["worker"] == "victim") victim_job = j["id"];
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_FALSE(victim_job.empty());
  StartWorker("survivor", 1, 1500);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  workers_["victim"]->Kill();
  json s = WaitRun(run, 60);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  for (const auto& j : s["jobs"]) {
    if (j["id"] == victim_job) {
      EXPECT_EQ(j["attempt"], 2);  // the victim's attempt was lost with its lease
    }
  }
  StopScheduler();
  ExpectExactlyOneResultPerJob(run, 3);
  ExpectStoreCheckPasses();
}

TEST_F(ClusterTest, KilledSchedulerRestartsOnSameDbWithNothingLostOrDuplicated) {
  scheduler_ = StartScheduler(3000);
  for (const char* id : {"wa", "wb", "wc"}) StartWorker(id, 2, 150);
  std::string run = Submit(30, "sleep,sleep");  // 60 jobs
  ASSERT_FALSE(run.empty());
  for (int i = 0; i < 200; ++i) {
    json s = Status(run);
    if (s.is_object() && s["counts"]["succeeded"].get<int>() >= 10) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  scheduler_->Kill();  // kill -9 mid-run
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  scheduler_ = StartScheduler(3000);
  json s = WaitRun(run, 120);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  EXPECT_EQ(s["counts"]["succeeded"], 60);
  StopScheduler();
  ExpectExactlyOneResultPerJob(run, 60);
  ExpectStoreCheckPasses();
}

TEST_F(ClusterTest, BadSegmentListQueuesNothing) {
  scheduler_ = StartScheduler(3000);
  std::string list = (dir_ / "bad.txt").string();
  fs::create_directories(dir_ / "ok");
  std::ofstream(list) << "ok\n\nmissing_folder\n";
  std::string out;
  EXPECT_EQ(Cli({"submit", list, "--connect", endpoint_}, &out), 2);
  std::string err;
  std::ifstream in((dir_ / "cli.out.err").string());
  std::getline(in, err, '\0');
  EXPECT_NE(err.find("line 3"), std::string::npos) << err;
  std::string runs;
  EXPECT_EQ(Cli({"status", "--json", "--connect", endpoint_}, &runs), 0) << runs;
  auto j = json::parse(runs, nullptr, false);
  ASSERT_TRUE(j.is_object()) << runs;
  EXPECT_TRUE(j["runs"].empty());
}

}  // namespace
}  // namespace fleetcal
