// The scheduler's operations side, owned by its event loop: Prometheus
// metrics recorded at the loop's events, the Snapshot published for the HTTP
// thread a few times a second, and the HTTP server itself (when --http is
// given). The loop calls the On*/Publish hooks; nothing here reaches back
// into the loop, so the loop's state stays single-threaded.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "scheduler/http_server.h"
#include "scheduler/metrics.h"
#include "scheduler/snapshot.h"

namespace fleetcal::scheduler {

struct Assignment;
class JobTable;

class Ops {
 public:
  // Starts the HTTP server when `http` (an --http address) is not empty.
  static StatusOr<std::unique_ptr<Ops>> Start(const std::string& http, const std::string& db,
                                              const std::string& endpoint);
  ~Ops();  // stops the HTTP server first: it reads board_ and metrics_

  // --- loop thread ------------------------------------------------------
  void OnDispatch(const std::vector<Assignment>& assignments);
  void OnLeaseExpiries(int64_t n) { metrics_.ObserveLeaseExpiries(n); }
  void OnSucceeded(const storage::JobRecord& job) { metrics_.ObserveSucceeded(job); }
  // Publishes a fresh snapshot when the last one is older than kPublishMs.
  void MaybePublish(const JobTable& table, int64_t now_ms);

  // --- any thread -------------------------------------------------------
  const SnapshotBoard& board() const { return board_; }
  Metrics& metrics() { return metrics_; }
  const HttpServer* http() const { return http_.get(); }  // null without --http

  // Often enough for a page that refreshes every second or two and for stage
  // durations at heartbeat granularity; a snapshot of a few hundred running
  // jobs costs microseconds.
  static constexpr int64_t kPublishMs = 200;

 private:
  Ops(std::string endpoint) : endpoint_(std::move(endpoint)) {}

  std::string endpoint_;
  Metrics metrics_;
  SnapshotBoard board_;
  int64_t last_publish_ms_ = 0;
  std::unique_ptr<HttpServer> http_;  // last member: destroyed first
};

}  // namespace fleetcal::scheduler
