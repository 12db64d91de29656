// Client-side steps shared by the commands that drive whole runs (demo,
// nightly, artifacts): submit, wait, read metrics, download artifacts.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/segment_list.h"
#include "common/status.h"
#include "scheduler/client.h"
#include "scheduler/submit_request.h"

namespace fleetcal::tools {

struct SubmitRequest {
  std::vector<SegmentEntry> segments;
  nlohmann::json config = nlohmann::json::object();  // validated and made canonical here
  std::string tag;
  int group_size = 1;
  int priority = 0;
};
using scheduler::SendSubmit;
// Validates the run config (jobs::RunConfig) before anything is queued.
StatusOr<std::string> SubmitRun(scheduler::Client& client, const SubmitRequest& request);

// STATUS of a run with every job (fetched a page at a time); with_metrics
// adds its metrics.
StatusOr<nlohmann::json> RunStatus(scheduler::Client& client, const std::string& run, bool with_metrics);
// STATUS of a run with its running jobs only (at most 100): state, counts,
// jobs_total and what runs now, however large the run.
StatusOr<nlohmann::json> RunProgressStatus(scheduler::Client& client, const std::string& run);

// Polls until the run leaves "active" (every job terminal) or `timeout_s`
// passes (DeadlineExceeded), then returns RunStatus with metrics. on_update
// sees every poll's RunProgressStatus.
StatusOr<nlohmann::json> WaitForRun(scheduler::Client& client, const std::string& run, double timeout_s,
                                    const std::function<void(const nlohmann::json&)>& on_update = {});

// Runs with this tag, newest first.
StatusOr<std::vector<nlohmann::json>> ListRuns(scheduler::Client& client, const std::string& tag, int limit = 50);

// Downloads one artifact by PULL request (scene, job+artifact, ...), chunk by
// chunk, and verifies its checksum. `artifact_out` gets its description.
StatusOr<std::string> PullBytes(scheduler::Client& client, nlohmann::json request, nlohmann::json* artifact_out);

// The artifacts of a job: [{id, kind, name, sha256, bytes, ...}].
StatusOr<std::vector<nlohmann::json>> ListJobArtifacts(scheduler::Client& client, const std::string& job);

// Moves the champion of each scene: `promotions` is [{scene, run | artifact}],
// all in one store transaction; `by` is recorded as what promoted them.
// Returns the reply's [{scene, artifact}].
StatusOr<nlohmann::json> PromoteAdapters(scheduler::Client& client, const nlohmann::json& promotions,
                                         const std::string& by);

}  // namespace fleetcal::tools
