// The fixture of the tests over real processes on loopback that drive the
// job system through the CLI: a `fleetcal scheduler`, test workers
// (tests/test_worker_main.cc: the real worker plus a "sleep" kind) and the
// CLI, each killed and reaped by its Process destructor even when an
// assertion fails; the store is read directly once the scheduler stopped.
// With keys_dir_ set (UseCurve), every process talks CURVE.
#pragma once

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "storage/store.h"
#include "tests/cli_json.h"
#include "tests/process.h"

namespace fleetcal::testing {

class ClusterTest : public ::testing::Test {
 protected:
  using json = nlohmann::json;

  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("fleetcal-it-" + RandomHex(4));
    std::filesystem::create_directories(dir_);
    db_ = (dir_ / "fleetcal.db").string();
    port_ = testing::FreePort();
    endpoint_ = "tcp://127.0.0.1:" + std::to_string(port_);
  }
  void TearDown() override {
    workers_.clear();
    scheduler_.reset();
    if (!HasFailure()) {
      std::error_code ec;
      std::filesystem::remove_all(dir_, ec);
    } else {
      std::cerr << "logs kept in " << dir_ << "\n";
    }
  }

  // CURVE for every process from here on: keys for the scheduler, a worker
  // and a client (`fleetcal keygen`), the latter two allowed.
  void UseCurve() {
    keys_dir_ = (dir_ / "keys").string();
    for (const char* name : {"scheduler", "worker", "client"}) {
      std::string out;
      ASSERT_EQ(Cli({"keygen", "--out", keys_dir_, "--name", name}, &out), 0) << out;
    }
    std::ofstream allowed(keys_dir_ + "/allowed_keys");
    for (const char* name : {"worker", "client"}) {
      std::ifstream in(keys_dir_ + "/" + name + ".key");
      allowed << in.rdbuf();
    }
  }
  std::unique_ptr<Process> StartScheduler(int64_t lease_ms) {
    auto p = std::make_unique<Process>();
    std::vector<std::string> argv = {FLEETCAL_BIN, "--log-level", scheduler_log_level_, "scheduler", "--db", db_,
                                     "--bind", endpoint_, "--heartbeat-ms", "200", "--lease-ms",
                                     std::to_string(lease_ms), "--backoff-ms", "100"};
    if (!keys_dir_.empty()) argv.insert(argv.end(), {"--keys", keys_dir_});
    EXPECT_TRUE(p->Start(argv, (dir_ / "scheduler.log").string()));
    return p;
  }
  // A test worker whose jobs sleep `sleep_ms`, connected to `connect` (the
  // scheduler's endpoint unless given: a proxy's, say).
  // `extra`: more test-worker options (--blob-bytes N, say).
  void StartWorker(const std::string& id, int slots, int sleep_ms, const std::string& connect = "",
                   const std::vector<std::string>& extra = {}) {
    auto p = std::make_unique<Process>();
    std::vector<std::string> argv = {TEST_WORKER_BIN, "--connect", connect.empty() ? endpoint_ : connect,
                                     "--id", id, "--slots", std::to_string(slots), "--heartbeat-ms", "200",
                                     "--liveness", "4", "--result-retry-ms", "1000", "--reconnect-max-ms",
                                     "1000", "--scratch", (dir_ / "scratch" / id).string(), "--sleep-ms",
                                     std::to_string(sleep_ms)};
    if (!keys_dir_.empty()) argv.insert(argv.end(), {"--keys", keys_dir_});
    argv.insert(argv.end(), extra.begin(), extra.end());
    EXPECT_TRUE(p->Start(argv, (dir_ / (id + ".log")).string()));
    workers_[id] = std::move(p);
  }
  // A segment list of `n` existing folders.
  std::string MakeSegments(int n) {
    std::string list = (dir_ / "segments.txt").string();
    std::ofstream out(list);
    out << "# test segments\n";
    for (int i = 0; i < n; ++i) {
      std::string name = "seg" + std::to_string(i);
      std::filesystem::create_directories(dir_ / "segs" / name);
      out << "segs/" << name << "\n";
    }
    return list;
  }
  // A CLI command; with CURVE on, commands that connect get the client's keys.
  int Cli(std::vector<std::string> args, std::string* out) {
    const bool connects = std::find(args.begin(), args.end(), "--connect") != args.end();
    if (connects && !keys_dir_.empty()) args.insert(args.end(), {"--keys", keys_dir_});
    args.insert(args.begin(), {FLEETCAL_BIN, "--log-level", "error"});
    return testing::RunCommand(args, (dir_ / "cli.out").string(), out);
  }
  // The sleep length is the workers' (--sleep-ms): the run config stays the
  // product's.
  std::string Submit(int segments, const std::string& kinds) {
    std::string out;
    int rc = -1;
    // The scheduler may still be starting: wait until `status` answers, then
    // submit once (a retried submit whose reply was slow would queue twice).
    for (int i = 0; i < 50; ++i) {
      std::string ignored;
      if (Cli({"status", "--json", "--connect", ClientEndpoint()}, &ignored) == 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    rc = Cli({"submit", MakeSegments(segments), "--job-kinds", kinds, "--connect", ClientEndpoint()}, &out);
    EXPECT_EQ(rc, 0) << out;
    while (!out.empty() && (out.back() == '\n' || out.back() == ' ')) out.pop_back();
    return out;
  }
  json Status(const std::string& run) {
    std::string out;
    const int rc = Cli({"status", run, "--json", "--connect", ClientEndpoint()}, &out);
    return CliJsonOutput(rc, out);
  }
  // Polls until the run leaves "active" or `timeout_s` passes.
  json WaitRun(const std::string& run, int timeout_s) {
    return WaitForRunEnd([&] { return Status(run); }, timeout_s);
  }
  void ExpectStoreCheckPasses() {
    std::string out;
    EXPECT_EQ(Cli({"store", "check", "--db", db_}, &out), 0) << out;
  }
  // Opens the stored run after the scheduler stopped: one artifact and one
  // metric per job, every job succeeded.
  // The store, read-only (the scheduler stopped).
  StatusOr<std::unique_ptr<storage::Store>> OpenStore() const {
    storage::StoreOptions so;
    so.path = db_;
    so.read_only = true;
    return storage::Store::Open(so);
  }
  void ExpectExactlyOneResultPerJob(const std::string& run, size_t jobs) {
    auto store = OpenStore();
    ASSERT_TRUE(store.ok()) << store.status();
    auto list = (*store)->ListJobs(run);
    ASSERT_TRUE(list.ok()) << list.status();
    EXPECT_EQ(list->size(), jobs);
    for (const auto& j : *list) {
      EXPECT_EQ(j.state, storage::JobState::kSucceeded) << j.id << ": " << j.error;
      auto arts = (*store)->ListArtifacts(j.id);
      ASSERT_TRUE(arts.ok());
      EXPECT_EQ(arts->size(), 1u) << j.id;
      if (arts->size() == 1) {
        // The stored bytes are those of the attempt that succeeded.
        auto bytes = (*store)->ReadBlob((*arts)[0].sha256);
        ASSERT_TRUE(bytes.ok()) << bytes.status();
        EXPECT_EQ(bytes->rfind("job=" + j.id + " attempt=" + std::to_string(j.attempt) + "\n", 0),
                  0u);
      }
    }
    auto metrics = (*store)->ListMetrics(run);
    ASSERT_TRUE(metrics.ok());
    EXPECT_EQ(metrics->size(), jobs);
  }
  void StopScheduler() {
    scheduler_->Signal(SIGTERM);
    EXPECT_EQ(scheduler_->Wait(10'000), 0);
  }

  std::filesystem::path dir_;
  std::string keys_dir_;  // empty: no CURVE
  std::string scheduler_log_level_ = "warn";
  // Where the CLI connects: the scheduler, or a proxy in front of it.
  std::string client_endpoint_;
  const std::string& ClientEndpoint() const { return client_endpoint_.empty() ? endpoint_ : client_endpoint_; }
  std::string db_;
  int port_ = 0;
  std::string endpoint_;
  std::unique_ptr<Process> scheduler_;
  std::map<std::string, std::unique_ptr<Process>> workers_;
};

}  // namespace fleetcal::testing
