// Graceful drain over real processes on loopback (issue 7): SIGTERM to a
// worker mid-job takes no new job, finishes (or, past its drain timeout, hands
// back) what it runs and exits 0; SIGTERM to the scheduler persists and exits
// 0, and a scheduler restarted on the same database completes the run with
// nothing lost or run twice. Requests go through scheduler::Client; the store
// is read directly once the scheduler has stopped.
#include <filesystem>
#include <map>
#include <memory>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "common/protocol.h"
#include "scheduler/client.h"
#include "storage/store.h"
#include "tests/process.h"

namespace fleetcal {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::Process;

class DrainTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-drain-" + RandomHex(4));
    fs::create_directories(dir_);
    db_ = (dir_ / "fleetcal.db").string();
    endpoint_ = "tcp://127.0.0.1:" + std::to_string(testing::FreePort());
  }
  void TearDown() override {
    workers_.clear();
    scheduler_.reset();
    std::error_code ec;
    if (!HasFailure()) fs::remove_all(dir_, ec);
    else std::cerr << "logs kept in " << dir_ << "\n";
  }

  void StartScheduler(int64_t lease_ms) {
    scheduler_ = std::make_unique<Process>();
    ASSERT_TRUE(scheduler_->Start({FLEETCAL_BIN, "--log-level", "info", "scheduler", "--db", db_,
                                   "--bind", endpoint_, "--heartbeat-ms", "200", "--lease-ms",
                                   std::to_string(lease_ms), "--backoff-ms", "100"},
                                  (dir_ / "scheduler.log").string()));
  }
  Process& StartWorker(const std::string& id, int slots, int sleep_ms, int drain_ms = 60'000) {
    auto& p = workers_[id];
    p = std::make_unique<Process>();
    EXPECT_TRUE(p->Start({TEST_WORKER_BIN, "--connect", endpoint_, "--id", id, "--slots",
                          std::to_string(slots), "--heartbeat-ms", "200", "--liveness", "4",
                          "--result-retry-ms", "1000", "--reconnect-max-ms", "500",
                          "--drain-timeout-ms", std::to_string(drain_ms), "--scratch",
                          (dir_ / "scratch" / id).string(), "--sleep-ms",
                          std::to_string(sleep_ms)},
                         (dir_ / (id + ".log")).string()));
    return *p;
  }
  StatusOr<protocol::Message> Request(protocol::Type type, json body, int timeout_ms = 2000) {
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, timeout_ms));
    return client->Request(protocol::Make(type, std::move(body)));
  }
  // `segments` scenes of one "sleep" job each (evaluate: another sleep job).
  std::string Submit(int segments, bool with_evaluate) {
    for (int i = 0; i < 50 && !Request(protocol::Type::kStatus, {{"limit", 1}}, 500).ok(); ++i) {
    }
    json body = {{"segments", json::array()},
                 {"kinds", {{"calibrate", "sleep"}, {"evaluate", with_evaluate ? "sleep" : ""}}}};
    for (int i = 0; i < segments; ++i) {
      body["segments"].push_back({{"scene", "s" + std::to_string(i)}, {"path", "/drain/none"}});
    }
    auto reply = Request(protocol::Type::kSubmit, body, 10'000);
    EXPECT_TRUE(reply.ok()) << reply.status();
    return reply.ok() ? reply->body["run"].get<std::string>() : "";
  }
  json RunStatus(const std::string& run) {
    auto reply = Request(protocol::Type::kStatus, {{"run", run}});
    return reply.ok() ? reply->body : json();
  }
  // Polls until `pred(status)` holds; the last status (null on timeout).
  json WaitFor(const std::string& run, int timeout_ms, const std::function<bool(const json&)>& pred) {
    auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      json s = RunStatus(run);
      if (s.is_object() && pred(s)) return s;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return json();
  }
  static std::vector<json> JobsOn(const json& s, const std::string& worker) {
    std::vector<json> out;
    for (const auto& j : s["jobs"]) {
      if (j["state"] == "running" && j["worker"] == worker) out.push_back(j);
    }
    return out;
  }
  // SIGTERM to every worker, then the scheduler: each must drain and exit 0.
  void StopAllGracefully() {
    for (auto& [id, w] : workers_) {
      if (!w->running()) continue;
      w->Signal(SIGTERM);
      EXPECT_EQ(w->Wait(10'000), 0) << id;
    }
    scheduler_->Signal(SIGTERM);
    EXPECT_EQ(scheduler_->Wait(10'000), 0);
  }
  std::unique_ptr<storage::Store> OpenStore() {
    storage::StoreOptions so;
    so.path = db_;
    so.read_only = true;
    auto s = storage::Store::Open(so);
    EXPECT_TRUE(s.ok()) << s.status();
    return s.ok() ? std::move(*s) : nullptr;
  }
  void ExpectStoreChecks(storage::Store& store) {
    auto report = store.Check();
    ASSERT_TRUE(report.ok()) << report.status();
    EXPECT_TRUE(report->ok()) << report->integrity_message << " "
                              << (report->problems.empty() ? "" : report->problems[0]);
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

  fs::path dir_;
  std::string db_, endpoint_;
  std::unique_ptr<Process> scheduler_;
  std::map<std::string, std::unique_ptr<Process>> workers_;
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
  s = WaitFor(run, 30'000, [](const json& s) { return s["state"] != "active"; });
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  for (const auto& j : s["jobs"]) EXPECT_EQ(j["attempt"], 1) << j.dump();
  StopAllGracefully();
  auto store = OpenStore();
  ASSERT_TRUE(store);
  auto jobs = store->ListJobs(run);
  ASSERT_TRUE(jobs.ok());
  for (const auto& j : *jobs) {
    EXPECT_EQ(Assignments(*store, j.id, "a"), j.id == job ? 1 : 0) << j.id;
    auto arts = store->ListArtifacts(j.id);
    ASSERT_TRUE(arts.ok());
    EXPECT_EQ(arts->size(), 1u) << j.id;
  }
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
  auto t0 = std::chrono::steady_clock::now();
  slow.Signal(SIGTERM);
  EXPECT_EQ(slow.Wait(10'000), 0);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
  s = WaitFor(run, 5'000, [](const json& s) { return s["jobs"][0]["state"] == "queued"; });
  ASSERT_TRUE(s.is_object()) << "the job was not handed back: " << RunStatus(run).dump();
  EXPECT_NE(s["jobs"][0]["error"].get<std::string>().find("goodbye"), std::string::npos)
      << s.dump();
  StartWorker("fast", 1, 50);
  s = WaitFor(run, 30'000, [](const json& s) { return s["state"] != "active"; });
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
  auto t0 = std::chrono::steady_clock::now();
  w.Signal(SIGTERM);
  EXPECT_EQ(w.Wait(10'000), 0);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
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
  s = WaitFor(run, 60'000, [](const json& s) { return s["state"] != "active"; });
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
