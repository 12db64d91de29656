// The web page, /metrics and `fleetcal logs` against real processes on
// loopback: `fleetcal scheduler --http`, two test workers (the real worker plus
// a "sleep" kind whose first attempt fails on purpose), headless Chromium for
// the page, and the CLI for what the page and the metrics must agree with.
#include "tests/web_test_fixture.h"

namespace fleetcal {
namespace {

TEST_F(WebTest, PageMetricsAndLogsAgreeWithTheCli) {
  StartScheduler();
  StartWorker("web-wa", 2);
  StartWorker("web-wb", 2);
  // 3 calibrate + 3 evaluate jobs; each fails its first attempt, then sleeps.
  const std::string run = Submit(3, {{"sleep_ms", 2500}, {"fail_attempts", 1}});
  ASSERT_FALSE(run.empty());

  // Both workers are in (the page shows live workers only).
  for (int i = 0; i < 100; ++i) {
    json s = CliJson({"status", "--json"});
    if (s.is_object() && s["workers"].size() == 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  json status = CliJson({"status", run, "--json"});
  ASSERT_TRUE(status.is_object());
  ASSERT_EQ(status["jobs"].size(), 6u);

  const std::string chromium = FindChromium();
  const std::string base = "http://127.0.0.1:" + std::to_string(http_port_);
  if (!chromium.empty()) {
    // The page as a browser renders it: the run, its jobs and the workers.
    std::string dom;
    ASSERT_EQ(Chromium(chromium, "--dump-dom", base + "/runs/" + run, &dom), 0) << dom;
    EXPECT_NE(dom.find("id=\"run-id\">" + run + "<"), std::string::npos) << dom;
    for (const auto& j : status["jobs"]) {
      EXPECT_NE(dom.find("data-job=\"" + j["id"].get<std::string>() + "\""), std::string::npos)
          << j["id"];
    }
    EXPECT_NE(dom.find("data-worker=\"web-wa\""), std::string::npos);
    EXPECT_NE(dom.find("data-worker=\"web-wb\""), std::string::npos);
    // And a screenshot of the front page.
    const fs::path png = dir_ / "index.png";
    std::string out;
    EXPECT_EQ(Chromium(chromium, "--screenshot=" + png.string(), base + "/", &out), 0) << out;
    ASSERT_TRUE(fs::exists(png)) << out;
    const std::string bytes = ReadAll(png);
    EXPECT_GT(bytes.size(), 1000u);
    EXPECT_EQ(bytes.substr(1, 3), "PNG");
  }

  json done = WaitRun(run, 60);
  ASSERT_TRUE(done.is_object());
  EXPECT_EQ(done["state"], "succeeded") << done.dump();

  // /metrics: standard text, and the numbers `fleetcal status --json` shows.
  int code = 0;
  const std::string text = HttpGet("/metrics", &code);
  EXPECT_EQ(code, 200);
  auto m = scheduler::ParsePrometheusText(text);
  ASSERT_TRUE(m.ok()) << m.status() << "\n" << text;
  std::map<std::string, int> by_state;
  std::map<std::string, int> attempts_by_kind, succeeded_by_kind;
  for (const auto& j : done["jobs"]) {
    ++by_state[j["state"].get<std::string>()];
    attempts_by_kind[j["kind"].get<std::string>()] += j["attempt"].get<int>();
    if (j["state"] == "succeeded") ++succeeded_by_kind[j["kind"].get<std::string>()];
  }
  for (const auto& [state, n] : done["counts"].items()) {
    double sum = 0;
    for (const auto& [key, v] : *m) {
      if (key.rfind("fleetcal_jobs{", 0) == 0 &&
          key.find("state=\"" + state + "\"") != std::string::npos) {
        sum += v;
      }
    }
    EXPECT_EQ(sum, n.get<int>()) << state;
  }
  for (const auto& [kind, n] : attempts_by_kind) {
    const std::string k = "{kind=\"" + kind + "\"}";
    EXPECT_EQ((*m)["fleetcal_jobs_dispatched_total" + k], n) << kind;
    EXPECT_EQ((*m)["fleetcal_job_retries_total" + k], n - succeeded_by_kind[kind]) << kind;
    EXPECT_EQ((*m)["fleetcal_job_duration_seconds_count" + k], succeeded_by_kind[kind]) << kind;
    EXPECT_GE((*m)["fleetcal_job_duration_seconds_sum" + k], 2.5 * succeeded_by_kind[kind]);
  }
  int attempts = 0;
  for (const auto& [kind, n] : attempts_by_kind) attempts += n;
  EXPECT_GE(attempts, 12);  // 6 jobs, each failed once
  EXPECT_EQ((*m)["fleetcal_dispatch_latency_seconds_count"], attempts);
  EXPECT_TRUE(m->count("fleetcal_lease_expiries_total"));
  EXPECT_GT((*m)["fleetcal_job_stage_duration_seconds_count{kind=\"sleep\",stage=\"sleep\"}"], 0);
  json all = CliJson({"status", "--json"});
  ASSERT_TRUE(all.is_object());
  EXPECT_EQ((*m)["fleetcal_workers_connected"], all["workers"].size());
  EXPECT_GT((*m)["fleetcal_artifact_bytes_stored"], 0);

  // The JSON API mirrors the CLI.
  json api = json::parse(HttpGet("/api/runs/" + run), nullptr, false);
  ASSERT_TRUE(api.is_object());
  EXPECT_EQ(api["counts"], done["counts"]);
  EXPECT_EQ(api["state"], done["state"]);

  // `fleetcal logs`: every attempt by default, the failed one included.
  const std::string job = done["jobs"][0]["id"];
  std::string logs;
  EXPECT_EQ(Cli({"logs", job}, &logs), 0);
  EXPECT_NE(logs.find("[1] sleeping 2500 ms, attempt 1"), std::string::npos) << logs;
  EXPECT_NE(logs.find("[1] attempt 1 fails on purpose"), std::string::npos) << logs;
  EXPECT_NE(logs.find("[2] sleeping 2500 ms, attempt 2"), std::string::npos) << logs;
  EXPECT_NE(logs.find("[2] done"), std::string::npos) << logs;
  std::string first;
  EXPECT_EQ(Cli({"logs", job, "--attempt", "1"}, &first), 0);
  EXPECT_NE(first.find("fails on purpose"), std::string::npos) << first;
  EXPECT_EQ(first.find("[2]"), std::string::npos) << first;
  // --follow on a finished job prints everything once and returns.
  std::string followed;
  EXPECT_EQ(Cli({"logs", job, "--follow"}, &followed), 0);
  EXPECT_EQ(followed, logs);
  // The job page shows the same lines.
  EXPECT_NE(HttpGet("/jobs/" + job).find("attempt 1 fails on purpose"), std::string::npos);

  for (auto& [id, w] : workers_) {
    w->Signal(SIGTERM);
    EXPECT_EQ(w->Wait(10'000), 0) << id;
  }
  scheduler_->Signal(SIGTERM);
  EXPECT_EQ(scheduler_->Wait(10'000), 0);
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed: the browser part did not run";
}

// The scene page after a run whose jobs report like the real handlers: the
// trajectory plot holds the stored TUM trajectories aligned exactly as the
// ATE aligns them, the metrics sit in their own tables, and the run page names
// the worker of every finished job.
TEST_F(WebTest, ScenePageDrawsTheAlignedTrajectoriesAndTheRunPageItsWorkers) {
  const std::string chromium = FindChromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed";
  StartScheduler();
  StartWorker("web-wa", 1);
  StartWorker("web-wb", 1);
  constexpr int kFrames = 12;
  const std::string run = Submit(2, {{"sleep_ms", 300}, {"trajectory_frames", kFrames}});
  ASSERT_FALSE(run.empty());
  json done = WaitRun(run, 60);
  ASSERT_EQ(done["state"], "succeeded") << done.dump();
  const std::string base = "http://127.0.0.1:" + std::to_string(http_port_);

  std::string dom;
  ASSERT_EQ(Chromium(chromium, "--dump-dom", base + "/runs/" + run, &dom), 0) << dom;
  for (const auto& j : done["jobs"]) {
    ASSERT_TRUE(j["worker"].is_string()) << j.dump();
    EXPECT_NE(JobRowHtml(dom, j["id"]).find("<td class=\"worker\">" + j["worker"].get<std::string>() + "</td>"),
              std::string::npos) << JobRowHtml(dom, j["id"]);
  }

  std::string eval_job;
  for (const auto& j : done["jobs"]) {
    if (j["scenes"] == json::array({"seg0"}) && j["id"].get<std::string>().find(".e") != std::string::npos) {
      eval_job = j["id"];
    }
  }
  ASSERT_FALSE(eval_job.empty()) << done.dump();
  // The stored artifacts, read back as a client would, aligned by the ATE's own code.
  json job = json::parse(HttpGet("/api/jobs/" + eval_job), nullptr, false);
  ASSERT_TRUE(job.is_object());
  std::map<std::string, std::vector<Eigen::Matrix4d>> poses;
  for (const auto& a : job["artifacts"]) {
    if (a["kind"] != "trajectory") continue;
    auto parsed = eval::ParseTumTrajectory(HttpGet(a["url"]));
    ASSERT_TRUE(parsed.ok()) << parsed.status();
    for (const auto& p : *parsed) poses[a["name"]].push_back(p.world_from_cam);
  }
  ASSERT_EQ(poses["trajectory_gt.txt"].size(), static_cast<size_t>(kFrames));

  ASSERT_EQ(Chromium(chromium, "--dump-dom", base + "/scenes/seg0", &dom), 0) << dom;
  auto lines = Polylines(dom, "trajectory");
  ASSERT_EQ(lines.size(), 3u) << dom;
  for (const char* series : {"gt", "pretrained", "calibrated"}) {
    ASSERT_EQ(lines[series].size(), static_cast<size_t>(kFrames)) << series;
    const auto& gt = poses["trajectory_gt.txt"];
    Sim3d align;  // identity for the truth
    if (std::string(series) != "gt") {
      auto ate = eval::ComputeAteFromPoses(poses[std::string("trajectory_") + series + ".txt"], gt);
      ASSERT_TRUE(ate.ok()) << ate.status();
      align = ate->gt_from_est;
    }
    const auto& est = std::string(series) == "gt" ? gt : poses[std::string("trajectory_") + series + ".txt"];
    for (int k = 0; k < kFrames; ++k) {
      const Eigen::Vector3d c = align * Eigen::Vector3d(est[k].topRightCorner<3, 1>());
      EXPECT_NEAR(lines[series][k].first, c.z(), 1e-3) << series << " frame " << k;
      EXPECT_NEAR(lines[series][k].second, c.x(), 1e-3) << series << " frame " << k;
    }
  }
  EXPECT_EQ(Polylines(dom, "error").size(), 2u);
  EXPECT_NE(dom.find("ground truth"), std::string::npos);
  // Evaluation metrics compare; calibration diagnostics have their own table.
  const size_t compare = dom.find("id=\"compare\""), calibration = dom.find("id=\"calibration\"");
  ASSERT_NE(compare, std::string::npos);
  ASSERT_NE(calibration, std::string::npos);
  const std::string compare_html = dom.substr(compare, dom.find("</table>", compare) - compare);
  EXPECT_NE(compare_html.find("data-metric=\"ate_m\""), std::string::npos);
  EXPECT_NE(compare_html.find("-75.0%"), std::string::npos) << compare_html;  // AFE 12% -> 3%
  EXPECT_EQ(compare_html.find("pseudo_coverage"), std::string::npos);
  const std::string cal_html = dom.substr(calibration, dom.find("</table>", calibration) - calibration);
  EXPECT_NE(cal_html.find("data-metric=\"pseudo_coverage_view2\""), std::string::npos) << cal_html;
  if (const char* png = std::getenv("FLEETCAL_SCENE_SCREENSHOT"); png && *png) {
    std::string out;
    EXPECT_EQ(Chromium(chromium, "--screenshot=" + std::string(png), base + "/scenes/seg0", &out), 0);
  }
}

// A running run's page follows the run in place: the same document (a marker
// set in it survives) shows new counts, with no reload; scripts off, the
// <noscript> refresh remains.
TEST_F(WebTest, RunPageUpdatesItsCountsWithoutANavigation) {
  const std::string chromium = FindChromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed";
  StartScheduler();
  StartWorker("web-wa", 1);
  const std::string run = Submit(2, {{"sleep_ms", 2000}});
  ASSERT_FALSE(run.empty());
  const std::string html = HttpGet("/runs/" + run);
  EXPECT_NE(html.find("<noscript><meta http-equiv=\"refresh\""), std::string::npos) << html;
  EXPECT_EQ(html.find("<meta http-equiv=\"refresh\""), html.find("<noscript>") + 10);

  testing::CdpBrowser browser;
  const std::string session = OpenPage(&browser, chromium, "/runs/" + run);
  ASSERT_FALSE(session.empty()) << "the page did not load; see " << dir_ / "cdp.log";
  const json first = browser.Evaluate(
      session, "window.fleetcalMarker = 1, document.getElementById('counts-text').textContent");
  ASSERT_TRUE(first.is_string());
  const json changed = WaitForValue(
      browser, session, "document.getElementById('counts-text').textContent !== " + first.dump(), 30'000);
  EXPECT_EQ(changed, true) << "the counts never changed from " << first;
  EXPECT_EQ(browser.Evaluate(session, "window.fleetcalMarker || 0"), 1) << "the page was reloaded";
  EXPECT_GE(browser.Evaluate(session, "+document.body.dataset.updates || 0").get<int>(), 1);
  json done = WaitRun(run, 60);
  EXPECT_EQ(done["state"], "succeeded");
}

}  // namespace
}  // namespace fleetcal
