// `fleetcal scheduler`: the broker process.
#include <csignal>

#include <spdlog/spdlog.h>

#include "common/curve.h"
#include "scheduler/scheduler.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

int RunScheduler(const scheduler::SchedulerOptions& o) {
  // SIGTERM: stop accepting, persist, exit 0 (a kDrain command).
  SystemClock clock;
  auto s = scheduler::Scheduler::Create(o, &clock);
  if (!s.ok()) {
    spdlog::error("{}", s.status().ToString());
    return s.status().code() == StatusCode::kInvalidArgument ? kExitUsage : kExitFailed;
  }
  Status st = (*s)->Run(StopRequested());
  if (!st.ok()) {
    spdlog::error("{}", st.ToString());
    return kExitFailed;
  }
  return kExitOk;
}

Command kScheduler("scheduler", "Run the job scheduler (ZeroMQ ROUTER + SQLite store)",
                   [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<scheduler::SchedulerOptions>();
  app->add_option("--db", o->db, "SQLite database (blobs go beside it)")->capture_default_str();
  app->add_option("--bind", o->bind, "endpoint to listen on (port 0: any free port)")
      ->capture_default_str();
  app->add_option("--http", o->http, "web page, JSON API, /metrics (HOST:PORT; PORT: loopback)");
  app->add_flag("--insecure", o->insecure, "allow a non-loopback bind without CURVE keys");
  app->add_flag("--http-public", o->http_public,
                "serve --http beyond loopback (it has no authentication: put it behind one)");
  auto keys = std::make_shared<curve::KeyFiles>();
  app->add_option("--keys", keys->dir,
                  "CURVE key folder holding scheduler.key_secret and allowed_keys "
                  "(default: $FLEETCAL_KEYS_DIR; none: no CURVE, loopback only)");
  app->add_option("--secret-key", keys->secret_key,
                  "the scheduler's CURVE secret key file (overrides --keys)");
  app->add_option("--allowed-keys", keys->allowed_keys,
                  "the public keys admitted, one Z85 key per line (overrides --keys)");
  app->add_option("--heartbeat-ms", o->heartbeat_ms, "worker heartbeat interval")
      ->capture_default_str();
  app->add_option("--lease-ms", o->lease_ms, "a worker silent this long loses its jobs")
      ->capture_default_str();
  app->add_option("--max-attempts", o->max_attempts, "attempts per job unless the run says")
      ->capture_default_str();
  app->add_option("--backoff-ms", o->backoff_base_ms, "first retry delay (doubles, jittered)")
      ->capture_default_str();
  app->add_option("--backoff-max-ms", o->backoff_max_ms, "longest retry delay")
      ->capture_default_str();
  app->add_option("--credit", o->credit_chunks, "upload chunks in flight per artifact")
      ->capture_default_str();
  app->add_option("--max-uploads", o->max_active_uploads,
                  "chunked uploads receiving credit at once (bounds memory)")
      ->capture_default_str();
  app->add_option("--endpoint-file", o->endpoint_file, "write the bound endpoint to this file");
  return [o, keys] {
    curve::KeyFiles files = *keys;
    if (files.empty()) files.dir = curve::KeysDirFromEnvironment();
    files = curve::ResolveKeyFiles(files, "scheduler");
    scheduler::SchedulerOptions opts = *o;
    opts.secret_key_file = files.secret_key;
    opts.allowed_keys_file = files.allowed_keys;
    return RunScheduler(opts);
  };
}, OnStopSignal::kDrain);

}  // namespace
}  // namespace fleetcal::tools
