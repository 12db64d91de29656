// The fixture of the SUBMIT tests: a real Scheduler loop on loopback with no
// workers, a client to ask it, and a count of what its store holds. Shared by
// the SUBMIT tests (submit_*_test.cc).
#pragma once

#include <atomic>
#include <filesystem>
#include <thread>

#include <gtest/gtest.h>

#include "common/ids.h"
#include "scheduler/client.h"
#include "scheduler/scheduler.h"
#include "storage/store.h"

namespace fleetcal::scheduler {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class SubmitTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-submit-" + RandomHex(4));
    fs::create_directories(dir_);
    Start();
  }
  void TearDown() override {
    Stop();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  void Start() {
    SchedulerOptions o;
    o.db = (dir_ / "t.db").string();
    o.bind = "tcp://127.0.0.1:0";
    auto s = Scheduler::Create(o, &clock_);
    ASSERT_TRUE(s.ok()) << s.status();
    scheduler_ = std::move(*s);
    stop_ = false;
    thread_ = std::thread([this] { (void)scheduler_->Run(stop_); });
  }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    scheduler_.reset();
  }
  // Plain ZeroMQ (no CURVE), whatever FLEETCAL_KEYS_DIR holds: this scheduler has no keys.
  StatusOr<protocol::Message> Ask(protocol::Type t, json body) {
    curve::ClientKeys plain;
    ASSIGN_OR_RETURN(auto c, Client::Connect(scheduler_->endpoint(), 5000, &plain));
    return c->Request(protocol::Make(t, std::move(body)));
  }
  // A SUBMIT of `scenes` scenes, calibrate + evaluate per scene; with `key`
  // as its idempotency key unless empty.
  static json Body(const std::string& key, int scenes = 2) {
    json segs = json::array();
    for (int i = 0; i < scenes; ++i) {
      segs.push_back({{"scene", "s" + std::to_string(i)}, {"path", "/x/" + std::to_string(i)}});
    }
    json b = {{"segments", segs}, {"tag", "submit-test"}};
    if (!key.empty()) b["idempotency_key"] = key;
    return b;
  }
  // Every run and job in the store, read through a connection of its own.
  std::pair<size_t, size_t> StoredRunsAndJobs() {
    auto store = OpenStoreReadOnly();
    if (!store) return {0, 0};
    auto runs = store->ListRuns();
    size_t jobs = 0;
    for (const auto& r : *runs) jobs += store->ListJobs(r.id)->size();
    return {runs->size(), jobs};
  }
  std::unique_ptr<storage::Store> OpenStoreReadOnly() {
    storage::StoreOptions so;
    so.path = (dir_ / "t.db").string();
    so.read_only = true;
    auto store = storage::Store::Open(so);
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }

  SystemClock clock_;
  fs::path dir_;
  std::unique_ptr<Scheduler> scheduler_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace
}  // namespace fleetcal::scheduler
