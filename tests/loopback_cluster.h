// A fixture for tests over real processes on loopback that talk to the
// scheduler through scheduler::Client (not the CLI) and read the store
// directly once it has stopped: a `fleetcal scheduler` and test workers
// (tests/test_worker_main.cc: the real worker with "sleep" kinds), each
// killed and reaped by its Process destructor even when an assertion fails.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "common/protocol.h"
#include "scheduler/client.h"
#include "storage/store.h"
#include "tests/process.h"

namespace fleetcal::testing {

class LoopbackClusterTest : public ::testing::Test {
 protected:
  using json = nlohmann::json;

  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("fleetcal-lc-" + RandomHex(4));
    std::filesystem::create_directories(dir_);
    db_ = (dir_ / "fleetcal.db").string();
    endpoint_ = "tcp://127.0.0.1:" + std::to_string(FreePort());
  }
  void TearDown() override {
    workers_.clear();
    scheduler_.reset();
    std::error_code ec;
    if (!HasFailure()) std::filesystem::remove_all(dir_, ec);
    else std::cerr << "logs kept in " << dir_ << "\n";
  }

  void StartScheduler(int64_t lease_ms) {
    scheduler_ = std::make_unique<Process>();
    ASSERT_TRUE(scheduler_->Start({FLEETCAL_BIN, "--log-level", "info", "scheduler", "--db", db_,
                                   "--bind", endpoint_, "--heartbeat-ms", "200", "--lease-ms",
                                   std::to_string(lease_ms), "--backoff-ms", "100"},
                                  (dir_ / "scheduler.log").string()));
  }
  // A test worker taking `kinds` (comma-separated) whose jobs sleep `sleep_ms`.
  Process& StartWorker(const std::string& id, int slots, int sleep_ms, int drain_ms = 60'000,
                       const std::string& kinds = "sleep") {
    auto& p = workers_[id];
    p = std::make_unique<Process>();
    EXPECT_TRUE(p->Start({TEST_WORKER_BIN, "--connect", endpoint_, "--id", id, "--slots",
                          std::to_string(slots), "--heartbeat-ms", "200", "--liveness", "4",
                          "--result-retry-ms", "1000", "--reconnect-max-ms", "500",
                          "--drain-timeout-ms", std::to_string(drain_ms), "--kinds", kinds,
                          "--scratch", (dir_ / "scratch" / id).string(), "--sleep-ms",
                          std::to_string(sleep_ms)},
                         (dir_ / (id + ".log")).string()));
    return *p;
  }
  StatusOr<protocol::Message> Request(protocol::Type type, json body, int timeout_ms = 2000) {
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, timeout_ms));
    return client->Request(protocol::Make(type, std::move(body)));
  }
  // `segments` scenes, each a `calibrate` job and (when not empty) an
  // `evaluate` job that depends on it; `config` reaches the handlers.
  std::string Submit(int segments, const std::string& calibrate, const std::string& evaluate,
                     const json& config = json::object()) {
    for (int i = 0; i < 50 && !Request(protocol::Type::kStatus, {{"limit", 1}}, 500).ok(); ++i) {
    }
    json body = {{"segments", json::array()},
                 {"kinds", {{"calibrate", calibrate}, {"evaluate", evaluate}}},
                 {"config", config}};
    for (int i = 0; i < segments; ++i) {
      body["segments"].push_back({{"scene", "s" + std::to_string(i)}, {"path", "/test/none"}});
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
  json WaitForEnd(const std::string& run, int timeout_ms) {
    return WaitFor(run, timeout_ms, [](const json& s) { return s["state"] != "active"; });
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
    if (!scheduler_ || !scheduler_->running()) return;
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
  static void ExpectStoreChecks(storage::Store& store) {
    auto report = store.Check();
    ASSERT_TRUE(report.ok()) << report.status();
    EXPECT_TRUE(report->ok()) << report->integrity_message << " "
                              << (report->problems.empty() ? "" : report->problems[0]);
  }

  std::filesystem::path dir_;
  std::string db_, endpoint_;
  std::unique_ptr<Process> scheduler_;
  std::map<std::string, std::unique_ptr<Process>> workers_;
};

}  // namespace fleetcal::testing
