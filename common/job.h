// The job-handler interface shared by the worker and jobs/. A handler turns a
// JobSpec into a JobResult; it knows nothing of sockets, leases or the store.
// jobs/ registers the product kinds ("calibrate", "evaluate"); tests, `fleetcal
// bench` and `fleetcal chaos` register their own kinds in their own registry.
#pragma once

#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace fleetcal {

struct JobSpec {
  std::string job;                  // job id
  int attempt = 0;                  // 1 for the first attempt
  std::string kind;                 // "calibrate", "evaluate", ...
  std::vector<std::string> scenes;  // one scene, or a group (multi-scene calibration)
  nlohmann::json spec = nlohmann::json::object();  // segments, run config, ...
};

// What a running handler may tell the world. Implementations are thread-safe:
// the worker's heartbeat thread reads progress while the handler writes it.
class JobContext {
 public:
  virtual ~JobContext() = default;
  // Stage name ("predict", "align", "train", ...) and fraction in [0, 1];
  // travels with the next heartbeat.
  virtual void Progress(const std::string& stage, double fraction) = 0;
  // One log line, stored per attempt (`fleetcal logs JOB`).
  virtual void Log(const std::string& line) = 0;
  // True once the scheduler cancelled the job or the worker is shutting down;
  // long handlers poll it between steps and return Cancelled.
  virtual bool cancelled() const = 0;
  // A folder private to this attempt, removed after the result is uploaded.
  virtual const std::string& scratch_dir() const = 0;
};

struct JobMetric {
  std::string scene;
  std::string variant;  // "pretrained", "calibrated", ...
  std::string name;     // "ate_m", "afe_pct", ...
  double value = 0;
};

struct JobArtifact {
  std::string kind;  // "adapter", "trajectory", "ply", "diagnostics", ...
  std::string name;  // plain file name
  // Exactly one of bytes / path: small artifacts in memory, large ones as a
  // file (in scratch_dir) that the worker streams in chunks.
  std::string bytes;
  std::string path;
  std::vector<std::string> scenes;  // adapters: the scenes they were trained on
};

struct JobResult {
  std::vector<JobMetric> metrics;
  std::vector<JobArtifact> artifacts;
};

// Returns the result, or a Status whose retryable() says whether another
// attempt could succeed (out of memory: yes; a corrupt segment: no).
using JobHandler = std::function<StatusOr<JobResult>(const JobSpec&, JobContext&)>;

class HandlerRegistry {
 public:
  void Register(const std::string& kind, JobHandler handler) {
    std::lock_guard<std::mutex> lock(mu_);
    handlers_[kind] = std::move(handler);
  }
  // nullptr-like empty function when the kind is unknown.
  JobHandler Find(const std::string& kind) const {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = handlers_.find(kind);
    return it == handlers_.end() ? JobHandler() : it->second;
  }
  std::vector<std::string> Kinds() const {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<std::string> out;
    for (const auto& [k, h] : handlers_) out.push_back(k);
    return out;
  }

 private:
  mutable std::mutex mu_;
  std::map<std::string, JobHandler> handlers_;
};

// The product registry: jobs/ registers calibrate and evaluate here (from a
// static registrar or an explicit RegisterJobHandlers call).
inline HandlerRegistry& ProductHandlers() {
  static HandlerRegistry registry;
  return registry;
}

}  // namespace fleetcal
