#include "scheduler/metrics.h"

#include <algorithm>
#include <set>
#include <sstream>

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>

#include "scheduler/snapshot.h"

namespace fleetcal::scheduler {

namespace {

// Queue waits range from milliseconds (idle fleet) to hours (a big backlog).
const prometheus::Histogram::BucketBoundaries kLatencyBuckets = {
    0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 300, 900, 3600};
// A calibrate job is minutes on a GPU, tens of minutes on a CPU.
const prometheus::Histogram::BucketBoundaries kDurationBuckets = {
    0.1, 0.5, 1, 5, 10, 30, 60, 120, 300, 600, 1200, 1800, 3600, 7200};

double Seconds(int64_t ms) { return static_cast<double>(std::max<int64_t>(ms, 0)) / 1000.0; }

int64_t Timing(const storage::JobRecord& job, const char* key) {
  if (!job.timings.is_object() || !job.timings.contains(key)) return 0;
  const auto& v = job.timings[key];
  return v.is_number() ? v.get<int64_t>() : 0;
}

}  // namespace

Metrics::Metrics() : registry_(std::make_shared<prometheus::Registry>()) {
  jobs_ = &prometheus::BuildGauge()
               .Name("fleetcal_jobs")
               .Help("Jobs in the store by kind and state")
               .Register(*registry_);
  workers_ = &prometheus::BuildGauge()
                  .Name("fleetcal_workers_connected")
                  .Help("Workers that said HELLO and have not gone silent")
                  .Register(*registry_)
                  .Add({});
  slots_ = &prometheus::BuildGauge()
                .Name("fleetcal_worker_slots")
                .Help("Job slots of the connected workers")
                .Register(*registry_)
                .Add({});
  ready_ = &prometheus::BuildGauge()
                .Name("fleetcal_jobs_ready")
                .Help("Queued jobs waiting for a free slot (retry backoff over)")
                .Register(*registry_)
                .Add({});
  artifact_bytes_ = &prometheus::BuildGauge()
                         .Name("fleetcal_artifact_bytes_stored")
                         .Help("Bytes of all stored artifacts")
                         .Register(*registry_)
                         .Add({});
  dispatch_latency_ = &prometheus::BuildHistogram()
                           .Name("fleetcal_dispatch_latency_seconds")
                           .Help("Time from a job becoming ready to its assignment to a worker")
                           .Register(*registry_)
                           .Add({}, kLatencyBuckets);
  duration_ = &prometheus::BuildHistogram()
                   .Name("fleetcal_job_duration_seconds")
                   .Help("Assignment to stored result of succeeded attempts, by kind")
                   .Register(*registry_);
  stage_duration_ = &prometheus::BuildHistogram()
                         .Name("fleetcal_job_stage_duration_seconds")
                         .Help("Time attempts spent in each reported stage, by kind and stage")
                         .Register(*registry_);
  retries_ = &prometheus::BuildCounter()
                  .Name("fleetcal_job_retries_total")
                  .Help("Attempts dispatched after the first (failures, lost leases, retries)")
                  .Register(*registry_);
  dispatched_ = &prometheus::BuildCounter()
                     .Name("fleetcal_jobs_dispatched_total")
                     .Help("Attempts assigned to workers, by kind")
                     .Register(*registry_);
  lease_expiries_ = &prometheus::BuildCounter()
                         .Name("fleetcal_lease_expiries_total")
                         .Help("Running attempts whose lease expired (worker silent)")
                         .Register(*registry_)
                         .Add({});
}

Metrics::~Metrics() = default;

void Metrics::ObserveDispatch(const storage::JobRecord& job) {
  const int64_t started = Timing(job, "started");
  // Ready is when it was queued, or when its retry backoff ended.
  const int64_t ready = std::max(Timing(job, "queued"), job.not_before_ms);
  if (started > 0 && ready > 0) dispatch_latency_->Observe(Seconds(started - ready));
  dispatched_->Add({{"kind", job.kind}}).Increment();
  // Always create the series so a dashboard sees 0 rather than nothing.
  auto& retries = retries_->Add({{"kind", job.kind}});
  if (job.attempt > 1) retries.Increment();
}

void Metrics::ObserveLeaseExpiries(int64_t n) {
  if (n > 0) lease_expiries_->Increment(static_cast<double>(n));
}

void Metrics::ObserveSucceeded(const storage::JobRecord& job) {
  const int64_t started = Timing(job, "started");
  const int64_t finished = Timing(job, "finished");
  if (started > 0 && finished >= started) {
    duration_->Add({{"kind", job.kind}}, kDurationBuckets).Observe(Seconds(finished - started));
  }
}

prometheus::Histogram& Metrics::StageHistogram(const std::string& kind, const std::string& stage) {
  return stage_duration_->Add({{"kind", kind}, {"stage", stage}}, kDurationBuckets);
}

void Metrics::TrackStages(const Snapshot& snapshot) {
  std::set<std::string> live;
  for (const auto& [id, job] : snapshot.running) {
    const std::string key = id + "#" + std::to_string(job.attempt);
    live.insert(key);
    if (job.stage.empty()) continue;
    auto it = stages_.find(key);
    if (it == stages_.end()) {
      const int64_t since = job.started_ms > 0 ? job.started_ms : snapshot.time_ms;
      stages_.emplace(key, StageSeen{job.kind, job.stage, since});
    } else if (it->second.stage != job.stage) {
      StageHistogram(it->second.kind, it->second.stage)
          .Observe(Seconds(snapshot.time_ms - it->second.since_ms));
      it->second.stage = job.stage;
      it->second.since_ms = snapshot.time_ms;
    }
  }
  for (auto it = stages_.begin(); it != stages_.end();) {
    if (live.count(it->first)) {
      ++it;
      continue;
    }
    StageHistogram(it->second.kind, it->second.stage)
        .Observe(Seconds(snapshot.time_ms - it->second.since_ms));
    it = stages_.erase(it);
  }
}

std::string Metrics::Render(const ScrapeState& state) {
  std::lock_guard<std::mutex> l(render_mu_);
  // A (kind, state) pair that emptied keeps its series at 0.
  for (auto& [key, gauge] : job_gauges_) gauge->Set(0);
  for (const auto& [key, n] : state.jobs) {
    auto& g = job_gauges_[key];
    if (g == nullptr) g = &jobs_->Add({{"kind", key.first}, {"state", key.second}});
    g->Set(static_cast<double>(n));
  }
  workers_->Set(static_cast<double>(state.workers_connected));
  slots_->Set(static_cast<double>(state.worker_slots));
  ready_->Set(static_cast<double>(state.jobs_ready));
  artifact_bytes_->Set(static_cast<double>(state.artifact_bytes));
  prometheus::TextSerializer serializer;
  std::ostringstream out;
  serializer.Serialize(out, registry_->Collect());
  return out.str();
}

StatusOr<std::map<std::string, double>> ParsePrometheusText(const std::string& text) {
  std::map<std::string, double> out;
  std::set<std::string> typed;  // metric families with a TYPE line
  std::istringstream in(text);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty()) continue;
    const std::string where = "metrics line " + std::to_string(n) + ": ";
    if (line[0] == '#') {
      std::istringstream h(line);
      std::string hash, what, name, type;
      h >> hash >> what >> name >> type;
      if (what == "TYPE") {
        static const std::set<std::string> kTypes = {"counter", "gauge", "histogram", "summary",
                                                     "untyped"};
        if (!kTypes.count(type)) return InvalidArgument(where + "unknown type '" + type + "'");
        typed.insert(name);
      }
      continue;
    }
    // name{labels} value [timestamp]; label values may hold spaces and escapes.
    size_t i = 0;
    while (i < line.size() && (std::isalnum(static_cast<unsigned char>(line[i])) ||
                               line[i] == '_' || line[i] == ':')) {
      ++i;
    }
    if (i == 0) return InvalidArgument(where + "no metric name");
    const std::string name = line.substr(0, i);
    size_t end = i;
    if (i < line.size() && line[i] == '{') {
      bool quoted = false;
      for (end = i + 1; end < line.size(); ++end) {
        if (quoted && line[end] == '\\') {
          ++end;
        } else if (line[end] == '"') {
          quoted = !quoted;
        } else if (!quoted && line[end] == '}') {
          break;
        }
      }
      if (end >= line.size()) return InvalidArgument(where + "unterminated labels");
      ++end;
    }
    const std::string key = line.substr(0, end);
    std::istringstream v(line.substr(end));
    std::string value;
    if (!(v >> value)) return InvalidArgument(where + "no value");
    double d = 0;
    try {
      size_t used = 0;
      if (value == "+Inf") d = HUGE_VAL;
      else if (value == "-Inf") d = -HUGE_VAL;
      else d = std::stod(value, &used);
      if (value != "+Inf" && value != "-Inf" && value != "NaN" && used != value.size()) {
        return InvalidArgument(where + "bad value '" + value + "'");
      }
    } catch (const std::exception&) {
      return InvalidArgument(where + "bad value '" + value + "'");
    }
    // A histogram's samples carry suffixes of the family's name.
    std::string family = name;
    for (const char* suffix : {"_bucket", "_sum", "_count"}) {
      const std::string s = suffix;
      if (!typed.count(family) && family.size() > s.size() &&
          family.compare(family.size() - s.size(), s.size(), s) == 0) {
        family = family.substr(0, family.size() - s.size());
      }
    }
    if (!typed.count(family)) return InvalidArgument(where + "sample " + name + " has no TYPE");
    if (out.count(key)) return InvalidArgument(where + "duplicate sample " + key);
    out[key] = d;
  }
  return out;
}

}  // namespace fleetcal::scheduler
