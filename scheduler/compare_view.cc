// The web's run comparison (`fleetcal compare` as a page): the
// same tools::CompareRuns over the same per-scene metrics, read from the
// HTTP side's store instead of a STATUS reply.
#include "scheduler/web_page.h"
#include "tools/run_comparison.h"

namespace fleetcal::scheduler::web {

namespace {

// The run's metrics in the shape of a STATUS reply asked with metrics, which
// tools::SnapshotFromStatus reads.
StatusOr<json> RunWithMetrics(storage::Store& store, const std::string& id) {
  ASSIGN_OR_RETURN(auto run, store.GetRun(id));
  ASSIGN_OR_RETURN(auto metrics, store.ListMetrics(id));
  return json{{"run", run.id}, {"tag", run.tag}, {"created", run.created_ms}, {"metrics", MetricsJson(metrics)}};
}

}  // namespace

StatusOr<json> CompareView(storage::Store& store, const std::string& run_a, const std::string& run_b) {
  if (run_a.empty() || run_b.empty()) {
    return InvalidArgument(std::string("compare: the query parameter '") + (run_a.empty() ? "a" : "b") +
                           "' (a run id) is missing: /compare?a=RUN_A&b=RUN_B");
  }
  ASSIGN_OR_RETURN(json a, RunWithMetrics(store, run_a));
  ASSIGN_OR_RETURN(json b, RunWithMetrics(store, run_b));
  const tools::RegressionThresholds t;  // the nightly's defaults
  json view = tools::RunComparisonJson(
      tools::CompareRuns(tools::SnapshotFromStatus(a), tools::SnapshotFromStatus(b), t));
  view["tag_a"] = a["tag"];
  view["tag_b"] = b["tag"];
  view["thresholds"] = {{"relative", t.relative},
                        {"abs_ate_m", t.abs_ate_m},
                        {"abs_afe_pct", t.abs_afe_pct},
                        {"abs_point_err", t.abs_point_err}};
  return view;
}

}  // namespace fleetcal::scheduler::web
