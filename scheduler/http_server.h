// The scheduler's read-only HTTP side (cpp-httplib): the web page, the JSON
// API, Prometheus /metrics and checksum-verified artifact downloads. It runs
// in its own thread (plus a small handler pool) and touches nothing of the
// event loop: it reads the loop's published Snapshot and its own read-only
// Store connection, so a slow browser never delays a dispatch.
//
// Routes (GET only):
//   /                 runs with progress bars, running jobs, workers, nightly trends
//   /runs/ID          a run's jobs with state, attempt, worker, stage and progress
//   /jobs/ID          a job's events, artifacts and log lines
//   /scenes/ID        pretrained vs calibrated metrics, adapter download link
//   /compare?a=RUN_A&b=RUN_B   two runs' metrics per scene against the nightly tolerances
//   /artifacts/ID     the artifact's bytes, sent only after its SHA-256 checks out
//   /api/runs, /api/runs/ID, /api/jobs/ID, /api/scenes/ID, /api/trends   JSON
//   /api/jobs/ID/cloud?max_points=N   the job's point cloud, at most N points (point_cloud_view.h)
//   /api/compare?a=RUN_A&b=RUN_B   the compare page's JSON
//   /metrics          Prometheus text exposition
//   /healthz          "ok"
#pragma once

#include <memory>
#include <string>
#include <utility>

#include "common/status.h"

namespace fleetcal::scheduler {

class Metrics;
class SnapshotBoard;

struct HttpOptions {
  // "HOST:PORT"; "PORT" or ":PORT" bind loopback. Port 0: any free port.
  std::string address;
  std::string db;          // the store, opened read-only
  int refresh_s = 2;       // pages that change reload themselves this often
  int threads = 2;         // request handlers
  int runs_on_page = 50;   // newest runs listed on / and /api/runs
  int log_lines = 2000;    // newest log lines on a job's page
  Status Check() const;
};

// Splits an --http address into (host, port); loopback when no host is given.
StatusOr<std::pair<std::string, int>> ParseHttpAddress(const std::string& address);

class HttpServer {
 public:
  // Binds and starts serving; returns once the server accepts connections.
  // `board` and `metrics` must outlive the server.
  static StatusOr<std::unique_ptr<HttpServer>> Start(const HttpOptions& options,
                                                     const SnapshotBoard* board, Metrics* metrics);
  ~HttpServer();  // stops serving and joins the thread
  int port() const;
  std::string url() const;  // http://HOST:PORT

  struct Impl;

 private:
  explicit HttpServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace fleetcal::scheduler
