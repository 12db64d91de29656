// The fixture of the scheduler's in-process loop tests: a Scheduler on
// loopback with in-process workers, and a client to ask it. Shared by
// scheduler_loop_test.cc and late_result_test.cc.
#pragma once

#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "common/ids.h"
#include "common/sha256.h"
#include "scheduler/client.h"
#include "scheduler/scheduler.h"
#include "storage/store.h"
#include "worker/worker.h"

namespace fleetcal::scheduler {
namespace {

// Memory figures differ under ASan: freed blocks wait in its quarantine.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kUnderAddressSanitizer = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kUnderAddressSanitizer = true;
#else
constexpr bool kUnderAddressSanitizer = false;
#endif
#else
constexpr bool kUnderAddressSanitizer = false;
#endif

namespace fs = std::filesystem;
using nlohmann::json;

class LoopTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-loop-" + RandomHex(4));
    fs::create_directories(dir_);
    SchedulerOptions& o = options_;
    o.db = (dir_ / "t.db").string();
    o.bind = "tcp://127.0.0.1:0";
    o.heartbeat_ms = 100;
    o.lease_ms = 2000;
    o.credit_chunks = 2;
    Tune(o);
    auto s = Scheduler::Create(o, &clock_);
    ASSERT_TRUE(s.ok()) << s.status();
    scheduler_ = std::move(*s);
    thread_ = std::thread([this] {
      (void)scheduler_->Run(stop_);
      run_returned_ = true;
    });
  }
  void TearDown() override {
    stop_workers_ = true;
    for (auto& t : worker_threads_) t.join();
    workers_.clear();
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    scheduler_.reset();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  virtual void Tune(SchedulerOptions&) {}
  // Registers `kind`: a handler whose result is `bytes` (which must outlive
  // the registry) as the scene's adapter, uploaded from a file.
  static void RegisterAdapterWriter(HandlerRegistry* reg, const std::string& kind,
                                    const std::string& bytes) {
    reg->Register(kind, [&bytes](const JobSpec& spec, JobContext& ctx) -> StatusOr<JobResult> {
      std::string path = ctx.scratch_dir() + "/adapter.safetensors";
      std::ofstream(path, std::ios::binary) << bytes;
      JobResult r;
      r.artifacts.push_back({"adapter", "adapter.safetensors", "", path, spec.scenes});
      return r;
    });
  }
  void StartWorker(const HandlerRegistry* reg, int slots = 1) {
    worker::WorkerOptions wo;
    wo.slots = slots;
    wo.connect = scheduler_->endpoint();
    wo.id = "w" + std::to_string(workers_.size());
    wo.heartbeat_ms = 100;
    wo.scratch_root = (dir_ / wo.id).string();
    workers_.push_back(std::make_unique<worker::Worker>(wo, reg));
    worker::Worker* w = workers_.back().get();
    worker_threads_.emplace_back([this, w] { (void)w->Run(stop_workers_); });
  }
  StatusOr<protocol::Message> Ask(protocol::Type t, json body) {
    ASSIGN_OR_RETURN(auto c, Client::Connect(scheduler_->endpoint(), 5000));
    return c->Request(protocol::Make(t, std::move(body)));
  }
  std::string Submit(const std::string& kind, int n) {
    json segs = json::array();
    for (int i = 0; i < n; ++i) segs.push_back({{"scene", "s" + std::to_string(i)}, {"path", "/x"}});
    auto r = Ask(protocol::Type::kSubmit,
                 {{"segments", segs}, {"kinds", {{"calibrate", kind}, {"evaluate", ""}}}});
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? r->body["run"].get<std::string>() : "";
  }
  // The run's status once it is no longer active, or the last one seen after
  // three minutes (a loaded machine, a flood). A deadline in time, not a count
  // of polls: each poll may wait its client's 5 s for a busy scheduler, and
  // a count of them would outlast ctest's timeout instead of failing with the
  // run's counts.
  json WaitRun(const std::string& run) {
    json b;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(3);
    while (std::chrono::steady_clock::now() < deadline) {
      auto r = Ask(protocol::Type::kStatus, {{"run", run}});
      if (r.ok()) {
        b = r->body;
        if (b["state"] != "active") return b;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return b;
  }

  SystemClock clock_;
  fs::path dir_;
  SchedulerOptions options_;  // what the scheduler runs with
  std::unique_ptr<Scheduler> scheduler_;
  std::atomic<bool> stop_{false}, stop_workers_{false}, run_returned_{false};
  std::thread thread_;
  std::vector<std::unique_ptr<worker::Worker>> workers_;
  std::vector<std::thread> worker_threads_;
};

}  // namespace
}  // namespace fleetcal::scheduler
