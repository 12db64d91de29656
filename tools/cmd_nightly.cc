// `fleetcal nightly --suite suite.txt [--report report.html]`: submits the suite
// as a run tagged "nightly", waits, compares each scene's calibrated metrics
// with the last successful nightly (all jobs succeeded, no regression found;
// see ReferenceNightly) and shows them against the pretrained model, writes an
// HTML report with inline SVG plots and a JSON summary, and exits 1 on a
// regression or a failed job. With --promote, each scene that passed the gate
// (nightly_promotion.h) gets this nightly's adapter as champion, all scenes in
// one store transaction; the others keep theirs.
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>

#include "common/fs.h"
#include "common/segment_list.h"
#include "scheduler/trajectory_view.h"
#include "tools/client_cli.h"
#include "tools/command.h"
#include "tools/nightly_promotion.h"
#include "tools/nightly_report.h"
#include "tools/run_client.h"
#include "tools/threshold_options.h"

namespace fleetcal::tools {
namespace {

using nlohmann::json;

struct NightlyOptions {
  std::string suite;
  std::string report;
  std::string summary;  // JSON summary file (default: beside the report)
  std::string config;
  std::string tag = "nightly";
  std::string connect;
  double timeout_min = 120;
  int history = 14;
  RegressionThresholds thresholds;
  bool fail_on_pretrained = false;
  bool promote = false;
  bool json_out = false;
};

// The scenes of the jobs of a run that did not succeed.
std::set<std::string> ScenesOfFailedJobs(const json& status) {
  std::set<std::string> scenes;
  for (const auto& j : status["jobs"]) {
    if (j["state"] == "succeeded") continue;
    for (const auto& s : j["scenes"]) scenes.insert(s.get<std::string>());
  }
  return scenes;
}

// Moves the champions of the scenes that passed to this run's adapters, in
// one PROMOTE (one store transaction). Returns the decisions, or an error.
StatusOr<std::vector<ScenePromotion>> PromotePassingScenes(scheduler::Client& client, const std::string& run,
                                                           const NightlySnapshot& current,
                                                           const std::vector<Finding>& gate_findings,
                                                           const json& final_status) {
  std::vector<ScenePromotion> decisions = DecidePromotions(current, gate_findings, ScenesOfFailedJobs(final_status));
  json promotions = json::array();
  for (const auto& d : decisions)
    if (d.promote) promotions.push_back({{"scene", d.scene}, {"run", run}});
  if (!promotions.empty()) RETURN_IF_ERROR(PromoteAdapters(client, promotions, "nightly " + run).status());
  return decisions;
}

// The trajectories of each scene's evaluate job, aligned as the scene page
// aligns them (the report draws them for the regressed scenes).
void AttachTrajectories(scheduler::Client& client, const json& status, NightlySnapshot* snap) {
  for (const auto& j : status["jobs"]) {
    if (j["kind"] != "evaluate" || j["state"] != "succeeded" || j["scenes"].empty()) continue;
    std::string scene = j["scenes"][0].get<std::string>();
    SceneResult* sr = nullptr;
    for (auto& s : snap->scenes)
      if (s.scene == scene) sr = &s;
    if (!sr) continue;
    auto arts = ListJobArtifacts(client, j["id"].get<std::string>());
    if (!arts.ok()) continue;
    std::map<std::string, std::string> texts;
    for (const auto& a : *arts) {
      if (a["kind"] != "trajectory") continue;
      auto bytes = PullBytes(client, {{"job", j["id"]}, {"artifact", a["id"]}}, nullptr);
      if (bytes.ok()) texts[a["name"].get<std::string>()] = std::move(*bytes);
    }
    sr->trajectories = scheduler::web::TrajectoryViewOfTexts(j["id"].get<std::string>(), texts);
  }
}

int RunNightly(const NightlyOptions& o) {
  auto segments = ReadSegmentList(o.suite);
  if (!segments.ok()) {
    std::cerr << "fleetcal nightly: " << segments.status().message() << "\n";
    return kExitUsage;
  }
  json config = json::object();
  if (!o.config.empty()) {
    auto text = ReadFile(o.config);
    config = text.ok() ? json::parse(*text, nullptr, false) : json();
    if (!config.is_object()) {
      std::cerr << "fleetcal nightly: run config " << o.config << " is not a readable JSON object\n";
      return kExitUsage;
    }
  }
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect), 30'000);
  if (!client.ok()) {
    std::cerr << "fleetcal nightly: " << client.status().message() << "\n";
    return kExitFailed;
  }
  // What fails a nightly: a metric worse than the reference nightly's (and,
  // when asked, worse than the pretrained model's).
  RegressionThresholds failing = o.thresholds;
  failing.versus_pretrained = o.fail_on_pretrained;
  // The nightlies so far whose jobs all succeeded, oldest first; the reference
  // is the newest of them that passed (ReferenceNightly), not merely the newest.
  std::vector<NightlySnapshot> history;
  std::vector<json> history_status;
  std::optional<NightlySnapshot> previous;
  auto runs = ListRuns(**client, o.tag, o.history);
  if (!runs.ok()) {
    std::cerr << "fleetcal nightly: " << runs.status().message() << "\n";
    return kExitFailed;
  }
  for (const auto& r : *runs) {
    if (r.value("state", std::string()) != "succeeded") continue;
    auto st = RunStatus(**client, r["run"].get<std::string>(), true);
    if (!st.ok()) continue;
    history.insert(history.begin(), SnapshotFromStatus(*st));
    history_status.insert(history_status.begin(), std::move(*st));
  }
  const int reference = ReferenceNightly(history, failing);
  if (reference >= 0) {
    previous = history[size_t(reference)];
    AttachTrajectories(**client, history_status[size_t(reference)], &*previous);
  }

  SubmitRequest req;
  req.segments = *segments;
  req.config = config;
  req.tag = o.tag;
  auto run = SubmitRun(**client, req);
  if (!run.ok()) {
    std::cerr << "fleetcal nightly: " << run.status().message() << "\n";
    return run.status().code() == StatusCode::kInvalidArgument ? kExitUsage : kExitFailed;
  }
  std::cerr << "nightly: run " << *run << " submitted (" << segments->size() << " scenes)";
  if (previous) {
    std::cerr << ", comparing with " << previous->run;
    const size_t later = history.size() - 1 - size_t(reference);
    if (later > 0) std::cerr << " (the last nightly without a regression; " << later << " later one(s) regressed)";
  }
  std::cerr << "\n";
  auto final_status = WaitForRun(**client, *run, o.timeout_min * 60);
  if (!final_status.ok()) {
    std::cerr << "fleetcal nightly: " << final_status.status().message() << "\n";
    return kExitFailed;
  }
  NightlySnapshot current = SnapshotFromStatus(*final_status);
  AttachTrajectories(**client, *final_status, &current);

  RegressionThresholds vs_nightly = o.thresholds;
  vs_nightly.versus_pretrained = false;
  std::vector<Finding> findings = FindRegressions(current, previous ? &*previous : nullptr, vs_nightly);
  // Against the pretrained model: shown in the report, failing only when asked.
  std::vector<Finding> vs_pre;
  for (const auto& f : FindRegressions(current, nullptr, o.thresholds))
    if (f.versus == "pretrained") vs_pre.push_back(f);
  std::vector<Finding> shown = findings;
  shown.insert(shown.end(), vs_pre.begin(), vs_pre.end());
  if (o.fail_on_pretrained) findings = shown;

  std::vector<std::string> failed_jobs;
  for (const auto& j : (*final_status)["jobs"])
    if (j["state"] != "succeeded")
      failed_jobs.push_back(j["id"].get<std::string>() + " (" + j["state"].get<std::string>() + ")");

  json summary = NightlySummaryJson(current, previous ? &*previous : nullptr, findings);
  summary["versus_pretrained"] = json::array();
  for (const auto& f : vs_pre)
    summary["versus_pretrained"].push_back({{"scene", f.scene}, {"metric", f.metric}, {"before", f.before}, {"now", f.now}});
  summary["failed_jobs"] = failed_jobs;
  summary["thresholds"] = {{"relative", o.thresholds.relative}, {"abs_ate_m", o.thresholds.abs_ate_m},
                           {"abs_afe_pct", o.thresholds.abs_afe_pct}, {"abs_point_err", o.thresholds.abs_point_err}};
  std::vector<ScenePromotion> promotions;
  if (o.promote) {
    auto decided = PromotePassingScenes(**client, *run, current, shown, *final_status);
    if (!decided.ok()) {
      std::cerr << "fleetcal nightly: promotion failed, no champion changed: " << decided.status().message() << "\n";
      return kExitFailed;
    }
    promotions = std::move(*decided);
    summary["promotion"] = PromotionJson(promotions);
  }
  if (!o.report.empty()) {
    std::string html = RenderNightlyHtml(current, previous ? &*previous : nullptr, history, shown,
                                         o.promote ? PromotionHtml(promotions) : "");
    if (Status st = WriteFileAtomic(o.report, html); !st.ok()) {
      std::cerr << "fleetcal nightly: " << st.message() << "\n";
      return kExitFailed;
    }
    std::cerr << "nightly: report " << o.report << "\n";
  }
  std::string summary_path = o.summary;
  if (summary_path.empty() && !o.report.empty())
    summary_path = std::filesystem::path(o.report).replace_extension(".json").string();
  if (!summary_path.empty()) (void)WriteFileAtomic(summary_path, summary.dump(2) + "\n");
  if (o.json_out) std::cout << summary.dump() << "\n";

  for (const auto& f : findings) std::cout << "REGRESSION " << f.ToString() << "\n";
  for (const auto& f : vs_pre)
    if (!o.fail_on_pretrained) std::cout << "note: " << f.ToString() << "\n";
  for (const auto& j : failed_jobs) std::cout << "FAILED job " << j << "\n";
  for (const auto& p : promotions) {
    if (p.promote) {
      std::cout << "PROMOTED " << p.scene << ": champion is now this nightly's adapter\n";
    } else {
      std::cout << "HELD BACK " << p.scene << ": keeps its champion\n";
    }
  }
  if (findings.empty() && failed_jobs.empty()) {
    std::cout << "nightly " << *run << ": no regression over " << current.scenes.size() << " scenes"
              << (previous ? " (vs " + previous->run + ")" : std::string(" (first nightly)")) << "\n";
    return kExitOk;
  }
  return kExitFailed;
}

Command kNightly("nightly", "Run the nightly suite, compare with the last nightly, report, exit 1 on a regression",
                 [](CLI::App* app) -> RunFn {
                   auto o = std::make_shared<NightlyOptions>();
                   app->add_option("--suite", o->suite, "segment list of the suite")->required();
                   app->add_option("--report", o->report, "HTML report to write");
                   app->add_option("--summary", o->summary, "JSON summary to write (default: report with .json)");
                   app->add_option("--config", o->config, "run config JSON");
                   app->add_option("--tag", o->tag, "run tag that marks nightlies")->capture_default_str();
                   app->add_option("--timeout-min", o->timeout_min, "give up after this long")->capture_default_str();
                   AddThresholdOptions(app, &o->thresholds);
                   app->add_flag("--fail-on-pretrained", o->fail_on_pretrained,
                                 "also fail when calibrated is worse than pretrained");
                   app->add_flag("--promote", o->promote,
                                 "make each scene's new adapter its champion where the scene passed the gate "
                                 "(not worse than the reference nightly nor than pretrained)");
                   app->add_flag("--json", o->json_out, "print the JSON summary");
                   AddConnectOption(app, &o->connect);  // --connect and the CURVE keys
                   return [o] { return RunNightly(*o); };
                 });

}  // namespace
}  // namespace fleetcal::tools
