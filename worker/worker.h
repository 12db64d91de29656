// The worker: a ZeroMQ DEALER that introduces itself (HELLO), beats its heart
// from the I/O thread (never the compute threads, so a long step does not
// stop the beats), runs up to `slots` jobs from a HandlerRegistry,
// uploads results (SHA-256, chunks under the scheduler's credit) and resends
// them until they are acknowledged. When the scheduler goes silent it
// reconnects with backoff (Paranoid Pirate, ZeroMQ Guide ch. 4) while its jobs
// keep running. On stop (SIGTERM) it takes no new work, finishes or hands back
// what it runs, and says BYE.
//
// A hung handler: the beats come from the I/O thread, so they alone cannot
// tell (as ZMTP pings cannot, DESIGN.md "Liveness"). Every handler reports
// progress or log lines; one silent for `stall_timeout_ms` is taken as hung:
// the worker lets that job go (it is no longer listed, so the scheduler
// requeues it), drains the others and exits with an error for its
// supervisor to restart it, since the stuck thread holds its slot for good.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/clock.h"
#include "common/curve.h"
#include "common/job.h"
#include "common/status.h"

namespace fleetcal::worker {

struct WorkerOptions {
  std::string connect = "tcp://127.0.0.1:5555";
  std::string id;                      // routing id; default "<host>-<pid>-<hex>"
  std::string device = "cpu";
  double gpu_mem_mb = 0;               // the device's memory, told in HELLO (0: no GPU)
  std::string build = "fleetcal";      // told in HELLO: version and commit
  int slots = 1;
  // Jobs the scheduler may assign beyond the slots, held here unstarted and
  // started the moment a slot frees (no round trip between two short jobs).
  // The scheduler uses it only while its queue holds a job for every worker,
  // so a held job never waits while another worker idles for lack of work.
  int prefetch = 1;
  int64_t heartbeat_ms = 1000;
  int liveness = 5;                    // silent heartbeat periods before reconnecting
  int64_t reconnect_initial_ms = 250;  // backoff doubles up to the max, with jitter
  int64_t reconnect_max_ms = 8000;
  int64_t result_retry_ms = 5000;      // resend a result not acknowledged by then
  int64_t drain_timeout_ms = 60'000;   // on stop: wait this long for running jobs
  // A handler without a progress report or a log line for this long is hung
  // (see above); 0: never. The shipped handlers report at least every
  // training step and every stage, seconds apart even on CPU.
  int64_t stall_timeout_ms = 30 * 60'000;
  std::string scratch_root;            // default: $TMPDIR/fleetcal-<id>
  int hwm = 10'000;
  curve::ClientKeys curve_keys;        // the scheduler's key and ours; empty: no CURVE
  // The time of the heartbeats, reconnect backoff, result resends, drain and
  // stall watchdog; null: a steady clock. Tests pass a FakeClock and move it.
  // Must outlive the worker.
  const Clock* clock = nullptr;
  // Test and benchmark hooks, called on the I/O thread.
  std::function<void(const std::string& job, int attempt)> on_assign;
  std::function<void(const std::string& job, int attempt)> on_result_sent;
  // Benchmark hooks on the compute thread, just before and after the handler.
  std::function<void(const std::string& job, int attempt)> on_handler_start;
  std::function<void(const std::string& job, int attempt)> on_handler_end;
  Status Check() const;
};

class Worker {
 public:
  // `registry` must outlive the worker; the kinds it holds are advertised.
  Worker(WorkerOptions options, const HandlerRegistry* registry);
  ~Worker();
  // Runs until `stop` turns true and the drain ends. Errors for setup
  // failures (a bad endpoint) and after a hung handler (kDeadlineExceeded, once the
  // others drained); a missing scheduler is waited for.
  Status Run(const std::atomic<bool>& stop);
  const std::string& id() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// "<hostname>-<pid>-<4 hex>".
std::string DefaultWorkerId();

}  // namespace fleetcal::worker
