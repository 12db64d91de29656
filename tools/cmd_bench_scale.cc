// `fleetcal bench scale [--segments N] [--json]`: one scheduler with a run of
// N segments queued (2N jobs), as a fleet's archive makes it.
//
// The scheduler is a child process (`fleetcal scheduler` on loopback, with
// its web page), so its memory is its own; nothing takes the run's jobs.
// Printed:
// - submit: `fleetcal submit LIST` of N lines, each pointing at one folder,
//   as a user runs it (process start included);
// - the scheduler's RSS before and after the submit, and its peak (VmHWM);
// - the time /metrics, /, the run page (first page, a state filter, a late
//   page) are served in (best of --repeats, one connection per request);
// - `fleetcal status`, `status RUN`, `status RUN --json`, process start
//   included (best of --repeats);
// - dispatch throughput: --jobs no-op jobs through --workers in-process
//   single-slot workers, before the submit (the queue empty) and after it
//   (2N jobs queued ahead of them that no worker takes), in the same
//   scheduler process, and their ratio.
#include <cctype>
#include <chrono>
#include <filesystem>
#include <functional>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "common/fs.h"
#include "common/ids.h"
#include "common/job.h"
#include "scheduler/client.h"
#include "scheduler/submit_request.h"
#include "tools/bench_workers.h"
#include "tools/child_process.h"
#include "tools/command.h"
#include "tools/local_cluster.h"
#include "tools/proc_status.h"

namespace fleetcal::tools {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

struct ScaleOptions {
  int segments = 10'000;
  int jobs = 1000;     // no-op jobs per dispatch measurement
  int workers = 4;     // in-process single-slot workers for them
  int repeats = 3;     // each latency: the best of this many
  bool json = false;
  int timeout_s = 3600;
};

struct ScaleFigures {
  double submit_s = 0;
  double rss_before_mb = 0, rss_after_mb = 0, peak_rss_mb = 0;
  // Served in (ms): /metrics, /, the run page's first page, ?state=failed, a late page.
  double metrics_ms = 0, index_ms = 0, run_page_ms = 0, run_page_failed_ms = 0,
         run_page_late_ms = 0;
  // Process start included (ms).
  double status_ms = 0, status_run_ms = 0, status_run_json_ms = 0;
  int64_t queued_jobs = 0;  // of the run, as the scheduler counts them
  double empty_queue_tps = 0, full_queue_tps = 0;
};

constexpr char kNoopKind[] = "bench_scale_noop";

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

double MbOfKb(int64_t kb) { return static_cast<double>(kb) / 1024.0; }

// The least of `repeats` runs of `once` (ms), or its first error.
StatusOr<double> BestMs(int repeats, const std::function<StatusOr<double>()>& once) {
  double best = -1;
  for (int i = 0; i < repeats; ++i) {
    ASSIGN_OR_RETURN(double ms, once());
    if (best < 0 || ms < best) best = ms;
  }
  return best;
}

// N lines "scene-000001<TAB>DIR/segment", all naming one real folder.
StatusOr<std::string> WriteSegmentList(const fs::path& dir, int segments) {
  const fs::path segment = dir / "segment";
  RETURN_IF_ERROR(MakeDirs(segment.string()));
  std::string text;
  text.reserve(static_cast<size_t>(segments) * (segment.string().size() + 14));
  char scene[32];
  for (int i = 1; i <= segments; ++i) {
    std::snprintf(scene, sizeof(scene), "scene-%06d\t", i);
    text += scene;
    text += segment.string();
    text += '\n';
  }
  const std::string list = (dir / "list.txt").string();
  RETURN_IF_ERROR(WriteFileAtomic(list, text));
  return list;
}

// Runs `args` to its end (stdout to `out`); its wall time in ms. An exit
// other than 0 is an error naming the command and its output file.
StatusOr<double> RunChildMs(const std::vector<std::string>& args, const std::string& out,
                            int timeout_s) {
  std::error_code ec;
  fs::remove(out, ec);
  ChildProcess child;
  const auto t0 = Clock::now();
  RETURN_IF_ERROR(child.Start(args, out, out + ".err"));
  const int code = child.Wait(timeout_s * 1000);
  const double ms = Seconds(t0) * 1000;
  if (code != 0) {
    return Internal("`" + args[1] + "` exited " + std::to_string(code) + "; see " + out + ".err");
  }
  return ms;
}

// One GET on a fresh connection, as a scraper or a browser's first request
// makes it; its time in ms. Anything but 200 is an error naming the path.
StatusOr<double> GetMs(int port, const std::string& path) {
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(60, 0);
  const auto t0 = Clock::now();
  auto res = client.Get(path.c_str());
  const double ms = Seconds(t0) * 1000;
  if (!res) return Unavailable("GET " + path + ": " + httplib::to_string(res.error()));
  if (res->status != 200) {
    return Internal("GET " + path + " answered " + std::to_string(res->status));
  }
  return ms;
}

// A run's counts and state from a STATUS that lists none of its jobs.
StatusOr<json> RunCounts(scheduler::Client& client, const std::string& run) {
  ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(
                                   protocol::Type::kStatus, {{"run", run}, {"jobs_limit", 0}})));
  return reply.body;
}

// Until the scheduler lists `count` workers named "<prefix>N".
Status WaitForWorkers(scheduler::Client& client, const std::string& prefix, int count,
                      int timeout_s) {
  const auto t0 = Clock::now();
  while (Seconds(t0) < timeout_s) {
    ASSIGN_OR_RETURN(auto reply, client.Request(protocol::Make(protocol::Type::kStatus,
                                                               {{"limit", 1}})));
    int seen = 0;
    for (const auto& w : reply.body["workers"]) {
      if (w.value("id", "").rfind(prefix, 0) == 0) ++seen;
    }
    if (seen >= count) return Status::Ok();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return DeadlineExceeded("the bench's workers did not all join in " + std::to_string(timeout_s) +
                          " s");
}

// `jobs` no-op jobs from their submit to the run's end, through `workers`
// fresh in-process workers named "<prefix>N" that run only the no-op kind
// (their HELLO lists it, so the scheduler hands them nothing else):
// persisted transitions per second (two per job: dispatch and commit).
// Fresh workers for each measurement: a worker that sat through a long
// SUBMIT (the loop busy for seconds) reconnects with a backoff, which would
// be measured as dispatch time.
StatusOr<double> NoopThroughput(const ScaleOptions& o, const std::string& endpoint,
                                const std::string& prefix, const fs::path& dir) {
  HandlerRegistry registry;
  registry.Register(kNoopKind, [](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
    return JobResult{};
  });
  BenchWorkers workers;
  workers.Start(endpoint, o.workers, &registry, prefix, dir);
  const int jobs = o.jobs, timeout_s = o.timeout_s;
  ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint, 600'000));
  RETURN_IF_ERROR(WaitForWorkers(*client, prefix, o.workers, timeout_s));
  json body = {{"segments", json::array()}, {"tag", "bench-scale-dispatch"},
               {"kinds", {{"calibrate", kNoopKind}, {"evaluate", ""}}}};
  for (int i = 0; i < jobs; ++i) {
    body["segments"].push_back({{"scene", "noop-" + RandomHex(6)}, {"path", "/bench/none"}});
  }
  ASSIGN_OR_RETURN(auto reply, scheduler::SendSubmit(*client, std::move(body)));
  const std::string run = reply.body["run"].get<std::string>();
  const auto t0 = Clock::now();
  while (Seconds(t0) < timeout_s) {
    ASSIGN_OR_RETURN(json status, RunCounts(*client, run));
    if (status.value("state", "") == "succeeded") return 2.0 * jobs / Seconds(t0);
    if (status.value("state", "active") != "active") {
      return Internal("the no-op run ended " + status.value("state", std::string("?")));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return DeadlineExceeded("the no-op run did not finish in " + std::to_string(timeout_s) + " s");
}

// `fleetcal submit LIST` as a user runs it: its run id, and the time it took.
StatusOr<std::string> SubmitList(const std::string& list, const std::string& endpoint,
                                 const fs::path& dir, int timeout_s, double* seconds) {
  const std::string out = (dir / "submit.out").string();
  ASSIGN_OR_RETURN(double ms, RunChildMs({SelfExe(), "submit", list, "--connect", endpoint,
                                          "--log-level", "warn"},
                                         out, timeout_s));
  *seconds = ms / 1000;
  ASSIGN_OR_RETURN(std::string printed, ReadFile(out));
  while (!printed.empty() && std::isspace(static_cast<unsigned char>(printed.back()))) {
    printed.pop_back();
  }
  if (printed.rfind("run-", 0) != 0) return Internal("fleetcal submit printed '" + printed + "'");
  return printed;
}

// The web page's and the CLI's latencies with the run queued.
Status MeasureReads(const ScaleOptions& o, int http_port, const std::string& endpoint,
                    const std::string& run, const fs::path& dir, ScaleFigures* f) {
  auto get = [&](const std::string& path) {
    return BestMs(o.repeats, [&] { return GetMs(http_port, path); });
  };
  ASSIGN_OR_RETURN(f->metrics_ms, get("/metrics"));
  ASSIGN_OR_RETURN(f->index_ms, get("/"));
  ASSIGN_OR_RETURN(f->run_page_ms, get("/runs/" + run));
  ASSIGN_OR_RETURN(f->run_page_failed_ms, get("/runs/" + run + "?state=failed"));
  ASSIGN_OR_RETURN(f->run_page_late_ms, get("/runs/" + run + "?page=1000"));
  const std::string out = (dir / "status.out").string();
  auto cli = [&](std::vector<std::string> args) {
    args.insert(args.begin(), {SelfExe(), "status"});
    for (const char* a : {"--connect", endpoint.c_str(), "--log-level", "warn"}) args.push_back(a);
    return BestMs(o.repeats, [&] { return RunChildMs(args, out, o.timeout_s); });
  };
  ASSIGN_OR_RETURN(f->status_ms, cli({}));
  ASSIGN_OR_RETURN(f->status_run_ms, cli({run}));
  ASSIGN_OR_RETURN(f->status_run_json_ms, cli({run, "--json"}));
  return Status::Ok();
}

StatusOr<ScaleFigures> MeasureScale(const ScaleOptions& o, const fs::path& dir) {
  ScaleFigures f;
  ASSIGN_OR_RETURN(const std::string list, WriteSegmentList(dir, o.segments));
  const int http_port = FreeLoopbackPort();
  if (http_port == 0) return Unavailable("no free loopback port for the web page");
  LocalClusterOptions co;
  co.dir = (dir / "cluster").string();
  co.workers = 0;
  co.http = "127.0.0.1:" + std::to_string(http_port);
  co.extra_scheduler_args = {"--log-level", "warn"};
  LocalCluster cluster(co);
  RETURN_IF_ERROR(cluster.Start());
  const pid_t sched = cluster.scheduler_pid();
  ASSIGN_OR_RETURN(f.empty_queue_tps, NoopThroughput(o, cluster.endpoint(), "empty-w", dir));

  f.rss_before_mb = MbOfKb(ProcStatusKb(sched, "VmRSS:"));
  ASSIGN_OR_RETURN(const std::string run,
                   SubmitList(list, cluster.endpoint(), dir, o.timeout_s, &f.submit_s));
  f.rss_after_mb = MbOfKb(ProcStatusKb(sched, "VmRSS:"));
  f.peak_rss_mb = MbOfKb(ProcStatusKb(sched, "VmHWM:"));
  {
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(cluster.endpoint(), 60'000));
    ASSIGN_OR_RETURN(json status, RunCounts(*client, run));
    f.queued_jobs = status["counts"].value("queued", int64_t{0});
  }
  RETURN_IF_ERROR(MeasureReads(o, http_port, cluster.endpoint(), run, dir, &f));
  ASSIGN_OR_RETURN(f.full_queue_tps, NoopThroughput(o, cluster.endpoint(), "full-w", dir));
  cluster.Stop();
  return f;
}

void PrintJson(const ScaleOptions& o, const ScaleFigures& f) {
  std::cout << json{{"segments", o.segments},
                    {"submit_s", f.submit_s},
                    {"scheduler_rss_before_mb", f.rss_before_mb},
                    {"scheduler_rss_after_submit_mb", f.rss_after_mb},
                    {"scheduler_peak_rss_mb", f.peak_rss_mb},
                    {"metrics_ms", f.metrics_ms},
                    {"index_ms", f.index_ms},
                    {"run_page_ms", f.run_page_ms},
                    {"run_page_failed_ms", f.run_page_failed_ms},
                    {"run_page_late_ms", f.run_page_late_ms},
                    {"status_ms", f.status_ms},
                    {"status_run_ms", f.status_run_ms},
                    {"status_run_json_ms", f.status_run_json_ms},
                    {"queued_jobs", f.queued_jobs},
                    {"dispatch_jobs", o.jobs},
                    {"empty_queue_transitions_per_s", f.empty_queue_tps},
                    {"full_queue_transitions_per_s", f.full_queue_tps},
                    {"full_to_empty_queue_ratio", f.full_queue_tps / f.empty_queue_tps}}
                   .dump()
            << "\n";
}

void PrintText(const ScaleOptions& o, const ScaleFigures& f) {
  std::printf("bench scale: %d segments queued on one scheduler (no worker takes them)\n",
              o.segments);
  std::printf("  fleetcal submit:          %.2f s\n", f.submit_s);
  std::printf("  scheduler RSS:            %.0f MB before, %.0f MB after the submit, "
              "%.0f MB at its peak (VmHWM)\n",
              f.rss_before_mb, f.rss_after_mb, f.peak_rss_mb);
  std::printf("  served in (best of %d):    /metrics %.1f ms, / %.1f ms, /runs/RUN %.1f ms, "
              "?state=failed %.1f ms, ?page=1000 %.1f ms\n",
              o.repeats, f.metrics_ms, f.index_ms, f.run_page_ms, f.run_page_failed_ms,
              f.run_page_late_ms);
  std::printf("  CLI, process start included: status %.0f ms, status RUN %.0f ms, "
              "status RUN --json %.0f ms\n",
              f.status_ms, f.status_run_ms, f.status_run_json_ms);
  std::printf("  dispatch, %d no-op jobs on %d workers: %.0f transitions/s with the queue empty, "
              "%.0f with %lld jobs queued ahead: ratio %.2f\n",
              o.jobs, o.workers, f.empty_queue_tps, f.full_queue_tps,
              static_cast<long long>(f.queued_jobs), f.full_queue_tps / f.empty_queue_tps);
}

int RunScale(const ScaleOptions& o) {
  if (o.segments < 1 || o.jobs < 1 || o.workers < 1 || o.repeats < 1) {
    std::cerr << "bench scale: --segments, --jobs, --workers and --repeats must be >= 1\n";
    return kExitUsage;
  }
  const fs::path dir = fs::temp_directory_path() / ("fleetcal-bench-scale-" + RandomHex(4));
  std::error_code ec;
  fs::create_directories(dir, ec);
  auto figures = MeasureScale(o, dir);
  if (!figures.ok()) {
    std::cerr << "bench scale: " << figures.status().ToString() << " (files kept in "
              << dir.string() << ")\n";
    return kExitFailed;
  }
  fs::remove_all(dir, ec);
  if (o.json) {
    PrintJson(o, *figures);
  } else {
    PrintText(o, *figures);
  }
  return kExitOk;
}

Command kBenchScale("bench scale",
                    "One scheduler with N segments queued: submit, memory, page, status and "
                    "dispatch figures",
                    [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<ScaleOptions>();
  app->add_option("--segments", o->segments, "segments in the queued run")->capture_default_str();
  app->add_option("--jobs", o->jobs, "no-op jobs per dispatch measurement")->capture_default_str();
  app->add_option("--workers", o->workers, "in-process single-slot workers for them")
      ->capture_default_str();
  app->add_option("--repeats", o->repeats, "each latency is the best of this many")
      ->capture_default_str();
  app->add_option("--timeout-s", o->timeout_s, "give up on a step after this long")
      ->capture_default_str();
  app->add_flag("--json", o->json, "print one JSON object");
  return [o] {
    spdlog::set_level(spdlog::level::warn);
    return RunScale(*o);
  };
});

}  // namespace
}  // namespace fleetcal::tools
