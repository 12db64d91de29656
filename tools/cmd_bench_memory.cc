// `fleetcal bench memory [--jobs N] [--mb M] [--workers W] [--json]`: the
// scheduler's resident memory while N results, each with an M MB adapter,
// finish at the same moment.
//
// The scheduler runs as a child process (`fleetcal scheduler`, so its memory
// is its own); W in-process workers share N slots, and a no-op kind
// registered for this run only waits until all N jobs run, then returns the
// adapter file. Every upload is chunked; the scheduler spools chunks to disk
// and grants credit to a bounded number of uploads at once, so its peak RSS
// should not grow with N x M. Printed: the scheduler's RSS when idle (after
// start-up), its peak (VmHWM) over the run, the credit window (the chunks
// in flight at most: uploads at once x credit chunks x chunk size) and N x M
// for scale. The adapters are one file's bytes, so the store keeps a single
// blob on disk while every upload still travels and is hashed and spooled in
// full.
#include <sys/types.h>

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "common/ids.h"
#include "common/job.h"
#include "common/protocol.h"
#include "scheduler/client.h"
#include "scheduler/scheduler.h"
#include "tools/command.h"
#include "tools/local_cluster.h"
#include "tools/proc_status.h"
#include "tools/run_client.h"
#include "worker/worker.h"

namespace fleetcal::tools {
namespace {

using nlohmann::json;

struct MemoryOptions {
  int jobs = 1000;
  int mb = 20;
  int workers = 10;
  int max_uploads = 16;
  bool json = false;
  int timeout_s = 1800;
};

// Releases every waiter once `n` have arrived (or after `timeout`).
class Barrier {
 public:
  explicit Barrier(int n) : n_(n) {}
  void ArriveAndWait(std::chrono::seconds timeout) {
    std::unique_lock<std::mutex> l(mu_);
    if (++arrived_ >= n_) cv_.notify_all();
    cv_.wait_for(l, timeout, [this] { return arrived_ >= n_; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  int n_;
  int arrived_ = 0;
};

int RunMemory(const MemoryOptions& o) {
  if (o.jobs < 1 || o.mb < 1 || o.workers < 1 || o.max_uploads < 1) {
    std::cerr << "bench memory: --jobs, --mb, --workers and --max-uploads must be >= 1\n";
    return kExitUsage;
  }
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("fleetcal-bench-mem-" + RandomHex(4));
  fs::create_directories(dir);
  struct Cleanup {
    fs::path dir;
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(dir, ec);
    }
  } cleanup{dir};
  const std::string adapter = (dir / "adapter.bin").string();
  {
    std::mt19937_64 rng(1);
    std::ofstream out(adapter, std::ios::binary);
    std::vector<uint64_t> block(1 << 17);  // 1 MiB
    for (int i = 0; i < o.mb; ++i) {
      for (auto& x : block) x = rng();
      out.write(reinterpret_cast<const char*>(block.data()), 1 << 20);
    }
    if (!out) {
      std::cerr << "bench memory: cannot write " << adapter << "\n";
      return kExitFailed;
    }
  }

  LocalClusterOptions co;
  co.dir = (dir / "cluster").string();
  co.workers = 0;
  co.extra_scheduler_args = {"--lease-ms", "120000", "--max-uploads",
                             std::to_string(o.max_uploads)};
  LocalCluster cluster(co);
  Status st = cluster.Start();
  if (!st.ok()) {
    std::cerr << "bench memory: " << st.ToString() << "\n";
    return kExitFailed;
  }
  const pid_t sched = cluster.scheduler_pid();
  const int64_t idle_kb = ProcStatusKb(sched, "VmRSS:");

  Barrier barrier(o.jobs);
  HandlerRegistry registry;
  registry.Register("bench_memory", [&](const JobSpec& spec, JobContext&) -> StatusOr<JobResult> {
    barrier.ArriveAndWait(std::chrono::seconds(o.timeout_s));
    JobResult r;
    r.artifacts.push_back({"adapter", "adapter.safetensors", "", adapter, spec.scenes});
    return r;
  });
  std::atomic<bool> stop_workers{false};
  std::vector<std::unique_ptr<worker::Worker>> workers;
  std::vector<std::thread> threads;
  for (int i = 0; i < o.workers; ++i) {
    worker::WorkerOptions wo;
    wo.connect = cluster.endpoint();
    wo.id = "mem-w" + std::to_string(i);
    wo.slots = o.jobs / o.workers + (i < o.jobs % o.workers ? 1 : 0);
    // Every job waits at the barrier for all the others: each must start at
    // once, so none may be held unstarted behind a slot.
    wo.prefetch = 0;
    wo.heartbeat_ms = 1000;
    wo.scratch_root = (dir / wo.id).string();
    workers.push_back(std::make_unique<worker::Worker>(wo, &registry));
  }
  for (auto& w : workers) {
    worker::Worker* p = w.get();
    threads.emplace_back([p, &stop_workers] { (void)p->Run(stop_workers); });
  }
  auto stop_all = [&] {
    stop_workers = true;
    for (auto& t : threads) t.join();
  };

  auto t0 = std::chrono::steady_clock::now();
  json body = {{"segments", json::array()}, {"tag", "bench-memory"},
               {"kinds", {{"calibrate", "bench_memory"}, {"evaluate", ""}}}};
  for (int i = 0; i < o.jobs; ++i) {
    body["segments"].push_back({{"scene", "m" + std::to_string(i)}, {"path", "/bench/none"}});
  }
  auto client = scheduler::Client::Connect(cluster.endpoint(), 120'000);
  // (A StatusOr may not be made from an OK status: the client's is only an
  // error here when the connect failed.)
  StatusOr<std::string> run = client.ok() ? StatusOr<std::string>(Internal("not submitted"))
                                          : StatusOr<std::string>(client.status());
  if (client.ok()) {
    auto reply = (*client)->Request(protocol::Make(protocol::Type::kSubmit, body));
    run = reply.ok() ? StatusOr<std::string>(reply->body["run"].get<std::string>())
                     : StatusOr<std::string>(reply.status());
  }
  int64_t peak_sampled_kb = 0;
  StatusOr<json> final_status = Internal("not run");
  if (run.ok()) {
    final_status = WaitForRun(**client, *run, o.timeout_s, [&](const json&) {
      peak_sampled_kb = std::max(peak_sampled_kb, ProcStatusKb(sched, "VmRSS:"));
    });
  }
  const int64_t hwm_kb = ProcStatusKb(sched, "VmHWM:");
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  stop_all();
  cluster.Stop();
  if (!run.ok() || !final_status.ok()) {
    std::cerr << "bench memory: " << (run.ok() ? final_status.status() : run.status()).ToString()
              << "\n";
    return kExitFailed;
  }
  const json& counts = (*final_status)["counts"];
  const int succeeded = counts.value("succeeded", 0);
  const double total_mb = static_cast<double>(o.jobs) * o.mb;
  // The scheduler runs with its default credit (no --credit above).
  const double window_mb = static_cast<double>(o.max_uploads) *
                           scheduler::SchedulerOptions{}.credit_chunks *
                           static_cast<double>(protocol::kChunkBytes) / (1 << 20);
  if (o.json) {
    std::cout << json{{"jobs", o.jobs},
                      {"adapter_mb", o.mb},
                      {"max_active_uploads", o.max_uploads},
                      {"succeeded", succeeded},
                      {"scheduler_idle_rss_mb", idle_kb / 1024.0},
                      {"scheduler_peak_rss_mb", hwm_kb / 1024.0},
                      {"scheduler_peak_sampled_rss_mb", peak_sampled_kb / 1024.0},
                      {"credit_window_mb", window_mb},
                      {"uploaded_mb", total_mb},
                      {"seconds", secs}}
                     .dump()
              << "\n";
  } else {
    std::printf("bench memory: %d results with %d MB adapters finishing together, %d workers\n",
                o.jobs, o.mb, o.workers);
    std::printf("  succeeded:                 %d of %d in %.1f s\n", succeeded, o.jobs, secs);
    std::printf("  scheduler RSS idle:        %.1f MB\n", idle_kb / 1024.0);
    std::printf("  scheduler RSS peak (HWM):  %.1f MB  (uploaded %.0f MB; %d uploads at once, "
                "%.1f MB of chunks in flight at most)\n",
                hwm_kb / 1024.0, total_mb, o.max_uploads, window_mb);
  }
  return succeeded == o.jobs ? kExitOk : kExitFailed;
}

Command kBenchMemory("bench memory",
                     "Scheduler memory while many results with large adapters finish at once",
                     [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<MemoryOptions>();
  app->add_option("--jobs", o->jobs, "results finishing together")->capture_default_str();
  app->add_option("--mb", o->mb, "adapter size in MB")->capture_default_str();
  app->add_option("--workers", o->workers, "in-process workers sharing the slots")
      ->capture_default_str();
  app->add_option("--max-uploads", o->max_uploads, "the scheduler's --max-uploads")
      ->capture_default_str();
  app->add_option("--timeout-s", o->timeout_s, "give up after this long")->capture_default_str();
  app->add_flag("--json", o->json, "print one JSON object");
  return [o] {
    spdlog::set_level(spdlog::level::warn);
    return RunMemory(*o);
  };
});

}  // namespace
}  // namespace fleetcal::tools
