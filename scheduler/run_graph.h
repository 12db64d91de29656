// Sharding a submitted segment list into the calibrate -> evaluate graph: per
// group of K scenes one calibrate job (K = 1 by default), then one evaluate job
// per scene that depends on its own group's calibrate job only (no barrier over
// the run, DESIGN.md "Store").
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"
#include "storage/store.h"

namespace fleetcal::scheduler {

struct RunGraph {
  storage::RunRecord run;
  std::vector<storage::SceneRecord> scenes;
  std::vector<storage::JobRecord> jobs;
};

// `submit`: a validated SUBMIT body {segments:[{scene,path}], tag, priority,
// config, group_size, max_attempts, kinds:{calibrate, evaluate}}. An empty
// evaluate kind means calibrate jobs only (tests and benchmarks). When a kind
// is a product one (calibrate, evaluate), `config` must be a valid run config
// (jobs/run_config.h; InvalidArgument naming the field) and the graph carries
// its canonical form. The run carries the config; every job takes it
// (spec_has_run_config) rather than a copy in its spec.
StatusOr<RunGraph> BuildRunGraph(const nlohmann::json& submit, const std::string& run_id,
                                 int64_t now_ms, int default_max_attempts);

}  // namespace fleetcal::scheduler
