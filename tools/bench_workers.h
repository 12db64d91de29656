// In-process single-slot workers on loopback for the benchmarks (bench
// scheduler, bench scale): each runs in a thread of its own until Stop or
// destruction.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "common/job.h"
#include "worker/worker.h"

namespace fleetcal::tools {

class BenchWorkers {
 public:
  BenchWorkers() = default;
  BenchWorkers(const BenchWorkers&) = delete;
  BenchWorkers& operator=(const BenchWorkers&) = delete;
  ~BenchWorkers() { Stop(); }

  // Starts `count` workers "<prefix>0".. of `registry`'s kinds on `endpoint`,
  // scratch folders under `dir`; `tune` adjusts each one's options first.
  void Start(const std::string& endpoint, int count, const HandlerRegistry* registry,
             const std::string& prefix, const std::filesystem::path& dir,
             const std::function<void(worker::WorkerOptions&, int)>& tune = {}) {
    for (int i = 0; i < count; ++i) {
      worker::WorkerOptions wo;
      wo.connect = endpoint;
      wo.id = prefix + std::to_string(i);
      wo.slots = 1;
      wo.heartbeat_ms = 500;
      wo.scratch_root = (dir / wo.id).string();
      if (tune) tune(wo, i);
      workers_.push_back(std::make_unique<worker::Worker>(wo, registry));
    }
    for (auto& w : workers_) {
      worker::Worker* p = w.get();
      threads_.emplace_back([this, p] { (void)p->Run(stop_); });
    }
  }
  void Stop() {
    stop_ = true;
    for (auto& t : threads_) t.join();
    threads_.clear();
  }

 private:
  std::atomic<bool> stop_{false};
  std::vector<std::unique_ptr<worker::Worker>> workers_;
  std::vector<std::thread> threads_;
};

}  // namespace fleetcal::tools
