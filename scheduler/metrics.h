// Prometheus metrics of the scheduler (prometheus-cpp's core: its registry,
// thread-safe counters/histograms and the standard text exposition format;
// its HTTP exposer is not used, the scheduler's own HTTP server serves
// /metrics).
//
// Events are recorded on the loop thread (a dispatch, a lease expiry, a
// success, the stages seen in a snapshot); the gauges that describe state
// (jobs by state and kind, workers connected, artifact bytes) are set at
// scrape time on the HTTP thread from the store and the newest snapshot, so
// they are never staler than one snapshot (Ops::kPublishMs), and a run the
// store calls finished is counted as finished.
//
// Series:
//   fleetcal_jobs{kind,state}                       gauge
//   fleetcal_workers_connected                      gauge
//   fleetcal_worker_slots                           gauge (sum over connected workers)
//   fleetcal_jobs_ready                             gauge (queued, backoff over)
//   fleetcal_artifact_bytes_stored                  gauge
//   fleetcal_dispatch_latency_seconds               histogram (ready -> assigned)
//   fleetcal_job_duration_seconds{kind}             histogram (succeeded attempts)
//   fleetcal_job_stage_duration_seconds{kind,stage} histogram
//   fleetcal_job_retries_total{kind}                counter (attempts after the first)
//   fleetcal_lease_expiries_total                   counter
//   fleetcal_jobs_dispatched_total{kind}            counter
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include "storage/store.h"

namespace prometheus {
class Registry;
class Counter;
class Gauge;
class Histogram;
template <typename T>
class Family;
}  // namespace prometheus

namespace fleetcal::scheduler {

struct Snapshot;

// What a scrape reads from the store and the snapshot.
struct ScrapeState {
  std::map<std::pair<std::string, std::string>, int64_t> jobs;  // (kind, state) -> count
  int64_t workers_connected = 0;
  int64_t worker_slots = 0;
  int64_t jobs_ready = 0;
  int64_t artifact_bytes = 0;
};

class Metrics {
 public:
  Metrics();
  ~Metrics();
  Metrics(const Metrics&) = delete;
  Metrics& operator=(const Metrics&) = delete;

  // --- loop thread ------------------------------------------------------
  // `job` as assigned (running, new attempt, timings.started set).
  void ObserveDispatch(const storage::JobRecord& job);
  void ObserveLeaseExpiries(int64_t n);
  // `job` as committed (succeeded, timings.started and .finished set).
  void ObserveSucceeded(const storage::JobRecord& job);
  // Stage durations, measured at snapshot granularity: a stage starts when a
  // snapshot first shows it (the first one at the attempt's start) and ends
  // when a later snapshot shows another stage or the attempt gone.
  void TrackStages(const Snapshot& snapshot);

  // --- any thread -------------------------------------------------------
  // Sets the state gauges and returns the text exposition (format 0.0.4).
  std::string Render(const ScrapeState& state);

 private:
  struct StageSeen {
    std::string kind;
    std::string stage;
    int64_t since_ms = 0;
  };
  prometheus::Histogram& StageHistogram(const std::string& kind, const std::string& stage);

  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Gauge>* jobs_ = nullptr;
  prometheus::Gauge* workers_ = nullptr;
  prometheus::Gauge* slots_ = nullptr;
  prometheus::Gauge* ready_ = nullptr;
  prometheus::Gauge* artifact_bytes_ = nullptr;
  prometheus::Histogram* dispatch_latency_ = nullptr;
  prometheus::Family<prometheus::Histogram>* duration_ = nullptr;
  prometheus::Family<prometheus::Histogram>* stage_duration_ = nullptr;
  prometheus::Family<prometheus::Counter>* retries_ = nullptr;
  prometheus::Family<prometheus::Counter>* dispatched_ = nullptr;
  prometheus::Counter* lease_expiries_ = nullptr;

  std::map<std::string, StageSeen> stages_;  // "job#attempt" -> current stage; loop thread only

  std::mutex render_mu_;  // one scrape sets the job gauges at a time
  std::map<std::pair<std::string, std::string>, prometheus::Gauge*> job_gauges_;  // GUARDED_BY(render_mu_)
};

// Parses the Prometheus text format (what Render writes; also what tests
// check it against): sample name with labels -> value, e.g.
// `fleetcal_jobs{kind="calibrate",state="queued"}` with labels in the order
// written. InvalidArgument on a malformed line or a sample without TYPE.
StatusOr<std::map<std::string, double>> ParsePrometheusText(const std::string& text);

}  // namespace fleetcal::scheduler
