// `fleetcal worker`: runs calibrate/evaluate jobs from the scheduler.
#include <cctype>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include <torch/torch.h>
#include <spdlog/spdlog.h>

#include "common/job.h"
#include "jobs/handlers/handlers.h"
#include "tools/client_cli.h"
#include "tools/command.h"
#include "worker/worker.h"

namespace fleetcal::tools {
namespace {

// Total memory of CUDA device N in MB as nvidia-smi reports it; 0 when it
// cannot tell (HELLO's gpu_mem_mb is informational).
double GpuMemoryMb(const std::string& device) {
  const size_t colon = device.find(':');
  const std::string index = colon == std::string::npos ? "0" : device.substr(colon + 1);
  for (char c : index)
    if (!std::isdigit(static_cast<unsigned char>(c))) return 0;
  const std::string cmd = "nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits -i " +
                          index + " 2>/dev/null";
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return 0;
  char buf[64] = {0};
  const bool got = std::fgets(buf, sizeof(buf), p) != nullptr;
  ::pclose(p);
  return got ? std::atof(buf) : 0;
}

int RunWorker(worker::WorkerOptions o, double drain_s) {
  if (o.device == "auto") o.device = torch::cuda::is_available() ? "cuda:0" : "cpu";
  if (o.device != "cpu" && o.device.rfind("cuda", 0) != 0) {
    spdlog::error("worker: --device must be auto, cpu or cuda[:N], not '{}'", o.device);
    return kExitUsage;
  }
  o.drain_timeout_ms = static_cast<int64_t>(drain_s * 1000);
  o.build = BuildId();
  if (o.device != "cpu") o.gpu_mem_mb = GpuMemoryMb(o.device);
  if (Status st = o.Check(); !st.ok()) {
    spdlog::error("{}", st.message());
    return kExitUsage;
  }
  // SIGTERM drains: no new work, finish (or hand back) what runs, then exit
  // (a kDrain command: main() catches the signal from its first line).
  jobs::RegisterJobHandlers(ProductHandlers());
  worker::Worker w(o, &ProductHandlers());
  Status st = w.Run(StopRequested());
  if (!st.ok()) {
    spdlog::error("{}", st.ToString());
    return kExitFailed;
  }
  return kExitOk;
}

Command kWorker("worker", "Run a worker that takes jobs from the scheduler",
                [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<worker::WorkerOptions>();
  // 60 s, as deploy/ assumes: its units SIGKILL 90 s after SIGTERM, and a
  // worker killed mid-drain hands nothing back (its jobs wait for lease expiry).
  auto drain_s = std::make_shared<double>(60);
  o->connect = "";
  app->add_option("--connect", o->connect,
                  "scheduler endpoint (default: $FLEETCAL_SCHEDULER or tcp://127.0.0.1:5555)");
  app->add_option("--device", o->device, "auto, cpu or cuda:N")->capture_default_str();
  app->add_option("--slots", o->slots, "jobs run at once")->capture_default_str();
  app->add_option("--prefetch", o->prefetch,
                  "jobs held beyond the slots, started as a slot frees (0: none)")
      ->capture_default_str();
  app->add_option("--id", o->id, "worker name (default host-pid-random)");
  app->add_option("--heartbeat-ms", o->heartbeat_ms, "heartbeat interval")->capture_default_str();
  auto stall_s = std::make_shared<double>(o->stall_timeout_ms / 1000.0);
  app->add_option("--stall-timeout", *stall_s,
                  "seconds a job may report nothing before its handler counts as hung: the job "
                  "is let go and the worker exits 1 for its supervisor to restart (0: never)")
      ->capture_default_str();
  app->add_option("--liveness", o->liveness, "silent heartbeats before reconnecting")
      ->capture_default_str();
  app->add_option("--drain-timeout", *drain_s, "seconds to finish jobs after SIGTERM")
      ->capture_default_str();
  app->add_option("--scratch", o->scratch_root, "scratch folder root");
  auto keys = std::make_shared<curve::KeyFiles>();
  AddKeyOptions(app, keys.get(), "worker");
  return [o, drain_s, stall_s, keys] {
    worker::WorkerOptions opts = *o;
    opts.stall_timeout_ms = static_cast<int64_t>(*stall_s * 1000);
    if (opts.connect.empty()) {
      const char* env = std::getenv("FLEETCAL_SCHEDULER");
      opts.connect = env && *env ? env : "tcp://127.0.0.1:5555";
    }
    curve::KeyFiles files = *keys;
    if (files.empty()) files.dir = curve::KeysDirFromEnvironment();
    auto loaded = curve::LoadClientKeys(files, "worker");
    if (!loaded.ok()) {
      spdlog::error("worker: {}", loaded.status().message());
      return kExitUsage;
    }
    opts.curve_keys = std::move(*loaded);
    return RunWorker(opts, *drain_s);
  };
}, OnStopSignal::kDrain);

}  // namespace
}  // namespace fleetcal::tools
