// The broker: one ZeroMQ ROUTER for workers and clients, the JobTable state
// machine, and the store. One thread runs the loop; each iteration drains the
// socket, persists the iteration's transitions in one transaction
// (Store::UpdateJobs), commits results, dispatches, persists again, and only
// then sends: a worker never runs a job whose assignment is not durable.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "common/status.h"
#include "common/clock.h"

namespace fleetcal::scheduler {

// Messages one iteration of the loop reads before it persists and sends:
// bounded so that timers still run under a flood. The replies to them wait,
// built, until the iteration sends them.
inline constexpr int kMessagesPerIteration = 2000;

struct SchedulerOptions {
  std::string db = "fleetcal.db";
  std::string bind = "tcp://127.0.0.1:5555";
  std::string http;                 // HOST:PORT of the web page, JSON API, /metrics; empty: off
  bool insecure = false;            // allow a non-loopback bind without CURVE keys
  bool http_public = false;         // allow --http beyond loopback (it has no authentication)
  // CURVE (deploy/README.md "Keys"): this scheduler's secret key file
  // (scheduler.key_secret) and the allowlist of the public keys it admits
  // (allowed_keys). Both or neither; with them every peer must be listed.
  std::string secret_key_file;
  std::string allowed_keys_file;
  int64_t heartbeat_ms = 1000;      // told to workers in WELCOME
  int64_t lease_ms = 10'000;        // a worker silent this long loses its jobs
  int64_t backoff_base_ms = 2000;
  int64_t backoff_max_ms = 300'000;
  int max_attempts = 3;             // default per job; SUBMIT may override
  int credit_chunks = 4;            // chunks in flight per upload (credit window)
  int max_active_uploads = 16;      // chunked uploads receiving credit at once
  // Send and receive high-water marks, messages per peer: what a peer that
  // never reads can make the scheduler hold is at most this many replies (of
  // at most one 64 KiB PULL slice each: ~64 MiB per peer), and while an
  // iteration runs the replies it builds (kMessagesPerIteration at most; the
  // budgets below make most of a flood's replies small errors). Not much
  // lower: a worker with many slots gets one ASSIGN per slot in one
  // dispatch, and an ASSIGN that does not fit counts the worker as gone
  // (`bench memory` runs 100-slot workers, whose dispatch alone is 100
  // ASSIGNs at once).
  int hwm = 1000;
  // Client requests answered per peer: on average per second, and at once.
  // Past that a request gets a small "rate_limited" error. Workers' own
  // messages are never limited; a worker fetching an evaluate job's adapter
  // (PULL, on a connection of its own) is a client here and waits such an
  // error out, as the CLI does.
  double client_requests_per_s = 1000;
  double client_request_burst = 1000;
  // Artifact bytes sent to one client in PULL replies, per second and at
  // once (at least one chunk). Past it a PULL gets "rate_limited", which the
  // client waits out; a 20 MB adapter fits in the burst.
  double client_pull_bytes_per_s = 64 << 20;
  double client_pull_burst_bytes = 32 << 20;
  std::string endpoint_file;        // when set: the bound endpoint is written here
  uint64_t seed = 0;                // jitter seed; 0: random
  // A failed store write is retried after 100 ms, doubling up to this (and
  // to two heartbeats); the scheduler sends nothing meanwhile but heartbeat
  // replies, and keeps going (a full disk, a lock).
  int64_t store_retry_max_ms = 2000;
  // Tests only: the store's fault hook (storage::StoreOptions::fault_hook).
  std::function<Status(const std::string& point)> store_fault_hook;
  bool curve() const { return !secret_key_file.empty() || !allowed_keys_file.empty(); }
  Status Check() const;
};

class Scheduler {
 public:
  // Opens the store, recovers every unfinished job, binds the socket.
  static StatusOr<std::unique_ptr<Scheduler>> Create(const SchedulerOptions& options,
                                                     const Clock* clock);
  ~Scheduler();
  // Runs until `stop` becomes true. Store write failures are retried with
  // backoff for as long as they last; an error is returned only when the
  // final write at stop fails, or the socket does.
  Status Run(const std::atomic<bool>& stop);
  // The endpoint actually bound (tcp://127.0.0.1:PORT when the port was 0 or *).
  std::string endpoint() const;

  struct Impl;

 private:
  explicit Scheduler(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Whether `endpoint` listens on loopback (or ipc/inproc) only.
bool IsLoopbackEndpoint(const std::string& endpoint);

}  // namespace fleetcal::scheduler
