// A worker process for the integration tests: the real fleetcal_worker with a
// test-only "sleep" kind, so that the product binary carries no fake kinds.
// The sleep handler sleeps --sleep-ms (in steps, honouring cancel),
// logs, reports progress, and returns one adapter blob naming the job and
// attempt (spec.config.blob_bytes pads it, to exercise chunked uploads) and a
// metric.
#include <atomic>
#include <chrono>
#include <csignal>
#include <thread>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "common/job.h"
#include "common/logging.h"
#include "tools/child_process.h"
#include "worker/worker.h"

namespace {

std::atomic<bool> g_stop{false};
int64_t g_sleep_ms = 50;  // --sleep-ms; spec.config.sleep_ms wins when present
void OnSignal(int) { g_stop = true; }

fleetcal::StatusOr<fleetcal::JobResult> Sleep(const fleetcal::JobSpec& spec,
                                              fleetcal::JobContext& ctx) {
  const nlohmann::json config = spec.spec.value("config", nlohmann::json::object());
  const int64_t ms = config.value("sleep_ms", g_sleep_ms);
  const int64_t pad = config.value("blob_bytes", 0);
  ctx.Log("sleeping " + std::to_string(ms) + " ms, attempt " + std::to_string(spec.attempt));
  // spec.config.fail_attempts: the first N attempts fail (retryable), for
  // tests of retries and of the logs of failed attempts.
  if (spec.attempt <= config.value("fail_attempts", 0)) {
    ctx.Log("attempt " + std::to_string(spec.attempt) + " fails on purpose");
    return fleetcal::Unavailable("test: attempt " + std::to_string(spec.attempt) + " failed");
  }
  auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
  while (std::chrono::steady_clock::now() < end) {
    if (ctx.cancelled()) return fleetcal::Cancelled("job " + spec.job + " cancelled");
    ctx.Progress("sleep", 0.5);
    std::this_thread::sleep_for(std::chrono::milliseconds(std::min<int64_t>(ms, 20)));
  }
  fleetcal::JobResult r;
  fleetcal::JobArtifact a;
  a.kind = "adapter";
  a.name = "adapter.bin";
  a.bytes = "job=" + spec.job + " attempt=" + std::to_string(spec.attempt) + "\n";
  for (int64_t i = 0; i < pad; ++i) a.bytes.push_back(static_cast<char>((i * 131 + 7) & 0xff));
  a.scenes = spec.scenes;
  r.artifacts.push_back(std::move(a));
  r.metrics.push_back({spec.scenes.empty() ? "" : spec.scenes[0], "test", "sleep_ms",
                       static_cast<double>(ms)});
  ctx.Log("done");
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  fleetcal::tools::CatchStopSignals(OnSignal);  // spawned with both blocked
  CLI::App app{"fleetcal test worker (sleep kind)"};
  fleetcal::worker::WorkerOptions o;
  app.add_option("--connect", o.connect);
  app.add_option("--id", o.id);
  app.add_option("--slots", o.slots);
  app.add_option("--heartbeat-ms", o.heartbeat_ms);
  app.add_option("--liveness", o.liveness);
  app.add_option("--result-retry-ms", o.result_retry_ms);
  app.add_option("--reconnect-max-ms", o.reconnect_max_ms);
  app.add_option("--scratch", o.scratch_root);
  app.add_option("--drain-timeout-ms", o.drain_timeout_ms, "on SIGTERM: wait this long for jobs");
  app.add_option("--sleep-ms", g_sleep_ms, "how long a sleep job sleeps");
  std::vector<std::string> kinds = {"sleep"};
  app.add_option("--kinds", kinds, "kinds the sleep handler takes (default: sleep)")->delimiter(',');
  CLI11_PARSE(app, argc, argv);
  (void)fleetcal::InitLogging("info", false, "test-worker");
  fleetcal::HandlerRegistry registry;
  for (const auto& kind : kinds) registry.Register(kind, Sleep);
  fleetcal::worker::Worker w(o, &registry);
  auto st = w.Run(g_stop);
  if (!st.ok()) {
    spdlog::error("{}", st.ToString());
    return 1;
  }
  return 0;
}
