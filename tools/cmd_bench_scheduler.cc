// `fleetcal bench scheduler [--jobs N] [--workers W] [--json] [--fleet] [--curve]`: the
// real scheduler (persisting to a temporary SQLite store) and W in-process
// workers on loopback, with a no-op kind registered for this run only.
//
// Throughput: N no-op jobs; each makes two persisted transitions (queued ->
// running at dispatch, running -> succeeded at commit), so transitions/s is
// 2N / wall time from submit to the last commit.
// Dispatch latency: on a single-slot worker, from sending a RESULT to
// receiving the next ASSIGN while work is waiting: the whole scheduler turn
// (receive, commit, dispatch, persist, send).
// --fleet: 500 calibrate jobs (a fixed sleep) each followed by its evaluate
// job (a fifth of it) on 16 single-slot workers; makespan as % of the ideal
// (total work / workers).
// --queued N: the throughput run again, in the same process, with N jobs of a
// lower priority queued behind the measured ones; prints both and the ratio.
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <mutex>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "common/curve.h"
#include "common/fs.h"
#include "common/ids.h"
#include "common/job.h"
#include "scheduler/client.h"
#include "scheduler/scheduler.h"
#include "scheduler/submit_request.h"
#include "tools/bench_workers.h"
#include "tools/command.h"
#include "worker/worker.h"

namespace fleetcal::tools {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

struct BenchOptions {
  int jobs = 2000;
  int workers = 4;
  bool json = false;
  bool fleet = false;
  bool curve = false;  // CURVE keys on every socket, as a keyed deployment runs
  int fleet_segments = 500;
  int fleet_workers = 16;
  int fleet_sleep_ms = 200;
  int prefetch = worker::WorkerOptions{}.prefetch;  // per worker, as `fleetcal worker --prefetch`
  int queued = 0;  // jobs queued behind the measured ones for a second measurement
};

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  size_t i = static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

// Per worker, the time from an opening event to the next closing one, in ms
// (a close with no open before it is no sample). Thread-safe.
class GapSamples {
 public:
  explicit GapSamples(int workers) : opened_(workers), open_(workers, false) {}
  void Open(int i) {
    std::lock_guard<std::mutex> l(mu_);
    opened_[i] = Clock::now();
    open_[i] = true;
  }
  void Close(int i) {
    std::lock_guard<std::mutex> l(mu_);
    if (!open_[i]) return;
    samples_.push_back(std::chrono::duration<double, std::milli>(Clock::now() - opened_[i]).count());
    open_[i] = false;
  }
  std::vector<double> Samples() {
    std::lock_guard<std::mutex> l(mu_);
    return samples_;
  }

 private:
  std::mutex mu_;
  std::vector<Clock::time_point> opened_;
  std::vector<bool> open_;
  std::vector<double> samples_;
};

// Dispatch latency: a worker's result to its next ASSIGN. Slot idle: a
// handler's return to the next handler's start on the same (single-slot)
// worker; with prefetch the next job is already there, without it this
// includes the round trip.
class LatencyProbe {
 public:
  explicit LatencyProbe(int workers) : dispatch_(workers), idle_(workers) {}
  void Attach(worker::WorkerOptions& wo, int i) {
    wo.on_handler_end = [this, i](const std::string&, int) { idle_.Open(i); };
    wo.on_handler_start = [this, i](const std::string&, int) { idle_.Close(i); };
    wo.on_result_sent = [this, i](const std::string&, int) { dispatch_.Open(i); };
    wo.on_assign = [this, i](const std::string&, int) { dispatch_.Close(i); };
  }
  std::vector<double> Samples() { return dispatch_.Samples(); }
  std::vector<double> SlotIdle() { return idle_.Samples(); }

 private:
  GapSamples dispatch_, idle_;
};

// A scheduler on a free loopback port in a thread, and workers in threads.
class Harness {
 public:
  explicit Harness(int prefetch) : prefetch_(prefetch) {}
  Status Start(int workers, const HandlerRegistry* registry,
               std::function<void(worker::WorkerOptions&, int)> tune, bool curve) {
    dir_ = std::filesystem::temp_directory_path() / ("fleetcal-bench-" + RandomHex(4));
    std::filesystem::create_directories(dir_);
    scheduler::SchedulerOptions so;
    curve::ClientKeys worker_keys;
    if (curve) {
      // Fresh pairs: the scheduler admits the bench's worker and client keys.
      ASSIGN_OR_RETURN(curve::KeyPair server, curve::NewKeyPair());
      ASSIGN_OR_RETURN(worker_keys.own, curve::NewKeyPair());
      ASSIGN_OR_RETURN(client_keys_.own, curve::NewKeyPair());
      worker_keys.server_public = client_keys_.server_public = server.public_key;
      const std::string keys = (dir_ / "keys").string();
      RETURN_IF_ERROR(curve::WriteKeyPair(keys, "scheduler", server, false));
      RETURN_IF_ERROR(WriteFileAtomic(keys + "/allowed_keys", worker_keys.own.public_key + "\n" +
                                                              client_keys_.own.public_key + "\n"));
      so.secret_key_file = keys + "/scheduler.key_secret";
      so.allowed_keys_file = keys + "/allowed_keys";
    }
    so.db = (dir_ / "bench.db").string();
    so.bind = "tcp://127.0.0.1:0";
    so.heartbeat_ms = 500;
    so.lease_ms = 10'000;
    auto s = scheduler::Scheduler::Create(so, &clock_);
    if (!s.ok()) return s.status();
    scheduler_ = std::move(*s);
    endpoint_ = scheduler_->endpoint();
    sched_thread_ = std::thread([this] { (void)scheduler_->Run(stop_sched_); });
    workers_.Start(endpoint_, workers, registry, "bench-w", dir_,
                   [&](worker::WorkerOptions& wo, int i) {
                     wo.curve_keys = worker_keys;
                     wo.prefetch = prefetch_;
                     tune(wo, i);
                   });
    return Status::Ok();
  }
  // Submits `segments` fake scenes with the given kinds (in parts when the
  // list is long); returns the run id.
  StatusOr<std::string> Submit(int segments, const std::string& cal, const std::string& eval,
                               int priority = 0) {
    json body = {{"segments", json::array()}, {"tag", "bench"}, {"priority", priority},
                 {"idempotency_key", "bench-" + RandomHex(8)},
                 {"kinds", {{"calibrate", cal}, {"evaluate", eval}}}};
    for (int i = 0; i < segments; ++i) {
      body["segments"].push_back({{"scene", "s" + std::to_string(i)}, {"path", "/bench/none"}});
    }
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, 600'000, &client_keys_));
    ASSIGN_OR_RETURN(auto reply, scheduler::SendSubmit(*client, std::move(body)));
    return reply.body["run"].get<std::string>();
  }
  // Jobs of `run` still queued.
  StatusOr<int64_t> Queued(const std::string& run) {
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, 60'000, &client_keys_));
    ASSIGN_OR_RETURN(auto reply, client->Request(protocol::Make(
                                     protocol::Type::kStatus, {{"run", run}, {"jobs_limit", 0}})));
    return reply.body["counts"].value("queued", int64_t{0});
  }
  // Polls the run summary (cheap: counts kept by the table) every 5 ms until
  // the run ends.
  Status Wait(const std::string& run, int timeout_s) {
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, 60'000, &client_keys_));
    auto end = Clock::now() + std::chrono::seconds(timeout_s);
    while (Clock::now() < end) {
      ASSIGN_OR_RETURN(auto reply, client->Request(protocol::Make(protocol::Type::kStatus,
                                                                  {{"limit", 1}})));
      for (const auto& r : reply.body["runs"]) {
        if (r["run"] == run && r["state"] != "active") {
          if (r["state"] != "succeeded") return Internal("bench run ended " + r["state"].dump());
          return Status::Ok();
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return DeadlineExceeded("bench run did not finish in time");
  }
  ~Harness() {
    workers_.Stop();
    stop_sched_ = true;
    if (sched_thread_.joinable()) sched_thread_.join();
    scheduler_.reset();
    std::error_code ec;
    if (!dir_.empty()) std::filesystem::remove_all(dir_, ec);
  }

 private:
  SystemClock clock_;
  std::filesystem::path dir_;
  std::string endpoint_;
  curve::ClientKeys client_keys_;  // empty: no CURVE
  std::unique_ptr<scheduler::Scheduler> scheduler_;
  std::atomic<bool> stop_sched_{false};
  std::thread sched_thread_;
  BenchWorkers workers_;
  int prefetch_;
};

struct Throughput {
  double submit_s = 0, run_s = 0, tps = 0;
  double p50 = 0, p99 = 0, idle50 = 0, idle99 = 0;
  size_t samples = 0;
};

// One run of `jobs` no-op jobs from submit to its end, with the probe's
// samples of that run only.
StatusOr<Throughput> MeasureRun(Harness& h, LatencyProbe& probe, int jobs) {
  const size_t dispatch_before = probe.Samples().size(), idle_before = probe.SlotIdle().size();
  auto t0 = Clock::now();
  ASSIGN_OR_RETURN(auto run, h.Submit(jobs, "noop", ""));
  auto t_submitted = Clock::now();
  RETURN_IF_ERROR(h.Wait(run, 600));
  auto t1 = Clock::now();
  Throughput t;
  t.submit_s = std::chrono::duration<double>(t_submitted - t0).count();
  t.run_s = std::chrono::duration<double>(t1 - t_submitted).count();
  t.tps = 2.0 * jobs / t.run_s;
  std::vector<double> latencies = probe.Samples(), idle = probe.SlotIdle();
  latencies.erase(latencies.begin(), latencies.begin() + dispatch_before);
  idle.erase(idle.begin(), idle.begin() + idle_before);
  t.p50 = Percentile(latencies, 0.50);
  t.p99 = Percentile(latencies, 0.99);
  t.idle50 = Percentile(idle, 0.50);
  t.idle99 = Percentile(idle, 0.99);
  t.samples = latencies.size();
  return t;
}

void PrintThroughput(const Throughput& t, const BenchOptions& o) {
  std::printf("  submit (one transaction):   %.3f s\n", t.submit_s);
  std::printf("  run:                        %.3f s\n", t.run_s);
  std::printf("  persisted transitions/s:    %.0f  (goal >= 5000; Slurm: 500 jobs/s)\n", t.tps);
  std::printf("  dispatch latency p50 / p99: %.3f / %.3f ms  (goal p99 <= 5 ms; %zu samples;\n"
              "                              from a result to the worker's next ASSIGN)\n",
              t.p50, t.p99, t.samples);
  std::printf("  slot idle p50 / p99:        %.3f / %.3f ms  (a handler's return to the next "
              "one's start; prefetch %d)\n",
              t.idle50, t.idle99, o.prefetch);
}

int RunThroughput(const BenchOptions& o) {
  HandlerRegistry registry;
  registry.Register("noop", [](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
    return JobResult{};
  });
  LatencyProbe probe(o.workers);
  Harness h(o.prefetch);
  Status st = h.Start(o.workers, &registry,
                      [&](worker::WorkerOptions& wo, int i) { probe.Attach(wo, i); }, o.curve);
  if (!st.ok()) {
    std::cerr << "bench scheduler: " << st.ToString() << "\n";
    return kExitFailed;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // workers say HELLO
  auto base = MeasureRun(h, probe, o.jobs);
  if (!base.ok()) {
    std::cerr << "bench scheduler: " << base.status().ToString() << "\n";
    return kExitFailed;
  }
  // The same measurement again, in the same process, with a backlog of
  // lower priority queued behind the measured jobs (a fleet's large run):
  // dispatch must not slow down with the queue's length.
  StatusOr<Throughput> full = Internal("not measured");
  int64_t behind = 0;
  if (o.queued > 0) {
    auto parked = h.Submit(o.queued, "noop", "", /*priority=*/-1);
    if (parked.ok()) {
      auto q = h.Queued(*parked);
      behind = q.ok() ? *q : 0;
      full = MeasureRun(h, probe, o.jobs);
    } else {
      full = parked.status();
    }
    if (!full.ok()) {
      std::cerr << "bench scheduler --queued: " << full.status().ToString() << "\n";
      return kExitFailed;
    }
  }
  if (o.json) {
    // The three figures; with --queued the same with the backlog.
    json out = {{"transitions_per_s", base->tps}, {"dispatch_p50_ms", base->p50},
                {"dispatch_p99_ms", base->p99}};
    if (o.queued > 0) {
      out["queued_behind"] = behind;
      out["queued_transitions_per_s"] = full->tps;
      out["queued_dispatch_p50_ms"] = full->p50;
      out["queued_dispatch_p99_ms"] = full->p99;
      out["throughput_ratio"] = full->tps / base->tps;
    }
    std::cout << out.dump() << "\n";
  } else {
    std::printf("bench scheduler: %d no-op jobs, %d single-slot workers, persisted store\n",
                o.jobs, o.workers);
    PrintThroughput(*base, o);
    if (o.queued > 0) {
      std::printf("the same with %lld jobs queued behind them:\n", static_cast<long long>(behind));
      PrintThroughput(*full, o);
      std::printf("  throughput with the backlog / without: %.2f\n", full->tps / base->tps);
    }
  }
  return kExitOk;
}

int RunFleet(const BenchOptions& o) {
  HandlerRegistry registry;
  // Where the makespan goes: the handlers' own time (the sleeps and their
  // overshoot), the first start after the submit and the last end.
  std::mutex busy_mu;
  double busy_s = 0;
  Clock::time_point first_start = Clock::time_point::max(), last_end{};
  auto sleeper = [&](int ms) {
    return [&, ms](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
      auto start = Clock::now();
      std::this_thread::sleep_for(std::chrono::milliseconds(ms));
      auto end = Clock::now();
      std::lock_guard<std::mutex> l(busy_mu);
      busy_s += std::chrono::duration<double>(end - start).count();
      first_start = std::min(first_start, start);
      last_end = std::max(last_end, end);
      return JobResult{};
    };
  };
  const int cal_ms = o.fleet_sleep_ms, eval_ms = o.fleet_sleep_ms / 5;
  registry.Register("fleet_calibrate", sleeper(cal_ms));
  registry.Register("fleet_evaluate", sleeper(eval_ms));
  LatencyProbe probe(o.fleet_workers);
  Harness h(o.prefetch);
  Status st = h.Start(o.fleet_workers, &registry,
                      [&](worker::WorkerOptions& wo, int i) { probe.Attach(wo, i); }, o.curve);
  if (!st.ok()) {
    std::cerr << "bench scheduler --fleet: " << st.ToString() << "\n";
    return kExitFailed;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  auto t0 = Clock::now();
  auto run = h.Submit(o.fleet_segments, "fleet_calibrate", "fleet_evaluate");
  if (run.ok()) st = h.Wait(*run, 600);
  auto t1 = Clock::now();
  if (!run.ok() || !st.ok()) {
    std::cerr << "bench scheduler --fleet: " << (run.ok() ? st : run.status()).ToString() << "\n";
    return kExitFailed;
  }
  double makespan = std::chrono::duration<double>(t1 - t0).count();
  double ideal = o.fleet_segments * (cal_ms + eval_ms) / 1000.0 / o.fleet_workers;
  double pct = 100.0 * ideal / makespan;
  std::vector<double> gaps = probe.Samples();
  double gap_p50 = Percentile(gaps, 0.50), gap_p99 = Percentile(gaps, 0.99);
  double gap_mean = 0;
  for (double g : gaps) gap_mean += g / std::max<size_t>(1, gaps.size());
  std::lock_guard<std::mutex> l(busy_mu);
  const double head_s = std::chrono::duration<double>(first_start - t0).count();
  const double tail_s = std::chrono::duration<double>(t1 - last_end).count();
  // Worker-seconds in the makespan that no handler used, per worker.
  const double idle_s = makespan - busy_s / o.fleet_workers;
  if (o.json) {
    std::cout << json{{"makespan_s", makespan}, {"ideal_s", ideal}, {"makespan_pct_of_ideal", pct},
                      {"dispatch_p50_ms", gap_p50}, {"dispatch_p99_ms", gap_p99},
                      {"dispatch_mean_ms", gap_mean}, {"handler_busy_s", busy_s},
                      {"first_start_s", head_s}, {"after_last_end_s", tail_s},
                      {"idle_per_worker_s", idle_s},
                      {"segments", o.fleet_segments}, {"workers", o.fleet_workers}, {"prefetch", o.prefetch},
                      {"calibrate_ms", cal_ms}, {"evaluate_ms", eval_ms}}
                     .dump()
              << "\n";
  } else {
    std::printf("bench scheduler --fleet: %d segments (calibrate %d ms -> evaluate %d ms), "
                "%d single-slot workers, prefetch %d\n",
                o.fleet_segments, cal_ms, eval_ms, o.fleet_workers, o.prefetch);
    std::printf("  makespan %.3f s, ideal %.3f s: %.1f %% of ideal (goal >= 98 %%)\n", makespan,
                ideal, pct);
    std::printf("  result -> next assignment p50 / p99 / mean: %.3f / %.3f / %.3f ms\n", gap_p50,
                gap_p99, gap_mean);
    std::printf("  handlers busy %.3f s per worker (sleep overshoot %.3f s); idle %.3f s per "
                "worker, of which %.3f s before the first start and %.3f s after the last end\n",
                busy_s / o.fleet_workers, busy_s / o.fleet_workers - ideal, idle_s, head_s, tail_s);
  }
  return kExitOk;
}

Command kBenchScheduler("bench scheduler",
                        "Scheduler throughput and dispatch latency (--fleet: a fleet night)",
                        [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<BenchOptions>();
  app->add_option("--jobs", o->jobs, "no-op jobs")->capture_default_str();
  app->add_option("--workers", o->workers, "in-process single-slot workers")
      ->capture_default_str();
  app->add_flag("--json", o->json, "print one JSON object");
  app->add_flag("--fleet", o->fleet, "simulate a fleet night instead");
  app->add_flag("--curve", o->curve, "CURVE keys on every socket (fresh pairs, ZAP allowlist)");
  app->add_option("--fleet-segments", o->fleet_segments, "segments for --fleet")
      ->capture_default_str();
  app->add_option("--fleet-workers", o->fleet_workers, "workers for --fleet")
      ->capture_default_str();
  app->add_option("--prefetch", o->prefetch, "jobs each worker holds beyond its slot")
      ->capture_default_str();
  app->add_option("--fleet-sleep-ms", o->fleet_sleep_ms, "calibrate job length for --fleet")
      ->capture_default_str();
  app->add_option("--queued", o->queued,
                  "measure again with this many jobs queued behind (lower priority)")
      ->capture_default_str();
  return [o] {
    spdlog::set_level(spdlog::level::warn);
    return o->fleet ? RunFleet(*o) : RunThroughput(*o);
  };
});

}  // namespace
}  // namespace fleetcal::tools
