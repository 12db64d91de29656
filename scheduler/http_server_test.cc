// The HTTP side in-process: a store written as the scheduler would, a
// published Snapshot, and the server on a free loopback port, read with
// cpp-httplib's client.
#include "scheduler/http_server.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "common/sha256.h"
#include "scheduler/http_test_fixture.h"
#include "scheduler/metrics.h"
#include "scheduler/snapshot.h"
#include "scheduler/web_page.h"
#include "storage/store.h"

namespace fleetcal::scheduler {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using storage::JobRecord;
using storage::JobState;

TEST(ParseHttpAddressTest, LoopbackUnlessAHostIsGiven) {
  auto a = ParseHttpAddress("8080");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->first, "127.0.0.1");
  EXPECT_EQ(a->second, 8080);
  a = ParseHttpAddress(":0");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->first, "127.0.0.1");
  EXPECT_EQ(a->second, 0);
  a = ParseHttpAddress("0.0.0.0:9000");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->first, "0.0.0.0");
  a = ParseHttpAddress("[::1]:81");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->first, "::1");
  EXPECT_EQ(a->second, 81);
  EXPECT_FALSE(ParseHttpAddress("localhost").ok());
  EXPECT_FALSE(ParseHttpAddress("127.0.0.1:70000").ok());
  EXPECT_FALSE(ParseHttpAddress("127.0.0.1:80x").ok());
}

class HttpServerTest : public HttpTestBase {
 protected:
  static JobRecord Job(const std::string& id, const std::string& run, const std::string& kind,
                       const std::string& scene, JobState state) {
    JobRecord j;
    j.id = id;
    j.run = run;
    j.kind = kind;
    j.scenes = {scene};
    j.state = state;
    j.attempt = state == JobState::kQueued ? 0 : 1;
    if (state == JobState::kRunning) j.lease_owner = "w1";
    return j;
  }

  // A run as the scheduler leaves it mid-way: the calibrate job succeeded
  // (adapter + metrics stored through CommitResult), the evaluate job runs.
  void MakeRun(const std::string& run_id, const std::string& tag, double ate_calibrated) {
    storage::RunRecord run;
    run.id = run_id;
    run.tag = tag;
    const std::string scene = "scene-" + run_id;
    JobRecord cal = Job(run_id + "-cal", run_id, "calibrate", scene, JobState::kRunning);
    JobRecord ev = Job(run_id + "-eval", run_id, "evaluate", scene, JobState::kRunning);
    ev.lease_owner = "w2";
    ev.depends_on = {cal.id};
    ASSERT_TRUE(store_->CreateRun(run, {{scene, "/data/" + scene, {}}}, {cal, ev}).ok());
    storage::ArtifactInput a;
    a.kind = "adapter";
    a.name = "adapter.safetensors";
    a.bytes = "adapter bytes of " + run_id;
    a.sha256 = Sha256Hex(a.bytes);
    a.scenes = {scene};
    adapter_bytes_ = a.bytes;
    std::vector<storage::MetricRecord> metrics = {
        {run_id, cal.id, scene, "pretrained", "ate_m", 0.5},
        {run_id, cal.id, scene, "calibrated", "ate_m", ate_calibrated}};
    JobRecord done = cal;
    done.state = JobState::kSucceeded;
    done.lease_owner.clear();
    ASSERT_TRUE(store_->CommitResult(done, {a}, metrics).ok());
  }

  static Snapshot LiveSnapshot(const std::string& run) {
    Snapshot s;
    s.time_ms = 1'700'000'003'000;
    s.endpoint = "tcp://127.0.0.1:5555";
    s.workers.push_back({"w1", "host-a", "cuda:0", 2, false, 1'700'000'002'500, {}});
    s.workers.push_back({"w2", "host-b", "cpu", 1, false, 1'700'000'002'900, {run + "-eval"}});
    LiveJob j;
    j.id = run + "-eval";
    j.run = run;
    j.kind = "evaluate";
    j.worker = "w2";
    j.attempt = 1;
    j.stage = "align";
    j.progress = 0.25;
    s.running[j.id] = j;
    return s;
  }

  std::string adapter_bytes_;
};

TEST_F(HttpServerTest, ApiMirrorsTheStoreAndTheLiveSnapshot) {
  MakeRun("run-a", "test", 0.2);
  Serve(LiveSnapshot("run-a"));

  json runs = GetJson("/api/runs");
  ASSERT_TRUE(runs.is_object());
  ASSERT_EQ(runs["runs"].size(), 1u);
  EXPECT_EQ(runs["runs"][0]["run"], "run-a");
  EXPECT_EQ(runs["runs"][0]["counts"]["succeeded"], 1);
  EXPECT_EQ(runs["runs"][0]["counts"]["running"], 1);
  ASSERT_EQ(runs["workers"].size(), 2u);
  EXPECT_EQ(runs["workers"][1]["device"], "cpu");
  EXPECT_DOUBLE_EQ(runs["workers"][1]["last_heartbeat_age_s"].get<double>(), 0.1);

  json run = GetJson("/api/runs/run-a");
  ASSERT_TRUE(run.is_object());
  EXPECT_EQ(run["state"], "active");
  ASSERT_EQ(run["jobs"].size(), 2u);
  for (const auto& j : run["jobs"]) {
    if (j["kind"] == "evaluate") {
      EXPECT_EQ(j["state"], "running");
      EXPECT_EQ(j["worker"], "w2");
      EXPECT_EQ(j["stage"], "align");  // from the snapshot, not the store
      EXPECT_DOUBLE_EQ(j["progress"].get<double>(), 0.25);
    } else {
      EXPECT_EQ(j["state"], "succeeded");
      EXPECT_FALSE(j.contains("stage"));
    }
  }

  json job = GetJson("/api/jobs/run-a-cal");
  ASSERT_TRUE(job.is_object());
  ASSERT_EQ(job["artifacts"].size(), 1u);
  EXPECT_FALSE(job["events"].empty());

  json scene = GetJson("/api/scenes/scene-run-a");
  ASSERT_TRUE(scene.is_object());
  ASSERT_EQ(scene["compare"].size(), 1u);
  EXPECT_DOUBLE_EQ(scene["compare"][0]["pretrained"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(scene["compare"][0]["calibrated"].get<double>(), 0.2);
  ASSERT_TRUE(scene["adapter"].is_object());

  // Unknown ids are 404 with a JSON error, pages too.
  auto missing = Get("/api/runs/run-nope");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  EXPECT_TRUE(json::parse(missing->body)["error"].is_object());
  EXPECT_EQ(Get("/jobs/nope")->status, 404);
  // Read-only: no route writes.
  auto post = client_->Post("/api/runs", "{}", "application/json");
  ASSERT_TRUE(post);
  EXPECT_GE(post->status, 400);
}

TEST_F(HttpServerTest, PagesShowRunsJobsWorkersAndScenes) {
  MakeRun("run-a", "test", 0.2);
  Serve(LiveSnapshot("run-a"));
  auto index = Get("/");
  ASSERT_TRUE(index);
  EXPECT_EQ(index->status, 200);
  EXPECT_NE(index->body.find("data-run=\"run-a\""), std::string::npos);
  EXPECT_NE(index->body.find("http-equiv=\"refresh\""), std::string::npos);
  EXPECT_NE(index->body.find("data-worker=\"w1\""), std::string::npos);
  EXPECT_NE(index->body.find("<svg class=\"trend\""), std::string::npos);
  auto run = Get("/runs/run-a");
  ASSERT_TRUE(run);
  EXPECT_NE(run->body.find("data-job=\"run-a-cal\""), std::string::npos);
  EXPECT_NE(run->body.find("data-job=\"run-a-eval\""), std::string::npos);
  EXPECT_NE(run->body.find("align 25%"), std::string::npos);
  auto scene = Get("/scenes/scene-run-a");
  ASSERT_TRUE(scene);
  EXPECT_NE(scene->body.find("id=\"adapter\""), std::string::npos);
  EXPECT_NE(scene->body.find("-60.0%"), std::string::npos);  // 0.5 -> 0.2
}

TEST_F(HttpServerTest, AdapterDownloadIsVerifiedBeforeItIsSent) {
  MakeRun("run-a", "test", 0.2);
  Serve(LiveSnapshot("run-a"));
  json scene = GetJson("/api/scenes/scene-run-a");
  ASSERT_TRUE(scene["adapter"].is_object());
  const std::string url = scene["adapter"]["url"];
  auto ok = Get(url);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_EQ(ok->body, adapter_bytes_);
  EXPECT_EQ(ok->get_header_value("X-Fleetcal-SHA256"), Sha256Hex(adapter_bytes_));

  // Flip the stored bytes: the server refuses rather than sending them.
  const std::string blob = store_->BlobPath(Sha256Hex(adapter_bytes_));
  fs::permissions(blob, fs::perms::owner_write, fs::perm_options::add);
  {
    std::fstream f(blob, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(0);
    f.put('X');
  }
  auto bad = Get(url);
  ASSERT_TRUE(bad);
  EXPECT_EQ(bad->status, 500);
  EXPECT_EQ(bad->body.find("adapter bytes"), std::string::npos);
  EXPECT_EQ(Get("/artifacts/999")->status, 404);
  EXPECT_EQ(Get("/artifacts/abc")->status, 400);
}

TEST_F(HttpServerTest, MetricsParseAndCountTheStoreAndSnapshot) {
  MakeRun("run-a", "test", 0.2);
  MakeRun("run-b", "nightly", 0.3);
  Serve(LiveSnapshot("run-b"));
  auto r = Get("/metrics");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_NE(r->get_header_value("Content-Type").find("text/plain"), std::string::npos);
  auto m = ParsePrometheusText(r->body);
  ASSERT_TRUE(m.ok()) << m.status() << "\n" << r->body;
  EXPECT_EQ((*m)["fleetcal_jobs{kind=\"calibrate\",state=\"succeeded\"}"], 2);
  EXPECT_EQ((*m)["fleetcal_jobs{kind=\"evaluate\",state=\"running\"}"], 2);
  EXPECT_EQ((*m)["fleetcal_workers_connected"], 2);
  EXPECT_EQ((*m)["fleetcal_worker_slots"], 3);
  auto bytes = store_->ArtifactBytes();
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ((*m)["fleetcal_artifact_bytes_stored"], static_cast<double>(*bytes));
  EXPECT_GT(*bytes, 0);
  EXPECT_TRUE(m->count("fleetcal_dispatch_latency_seconds_count"));
  EXPECT_TRUE(m->count("fleetcal_lease_expiries_total"));
  EXPECT_NE(r->body.find("# HELP fleetcal_jobs "), std::string::npos);
  EXPECT_NE(r->body.find("# TYPE fleetcal_dispatch_latency_seconds histogram"),
            std::string::npos);

  // Unfinished runs are read again at every scrape.
  auto eval = store_->GetJob("run-b-eval");
  ASSERT_TRUE(eval.ok());
  eval->state = JobState::kFailed;
  eval->lease_owner.clear();
  ASSERT_TRUE(store_->UpdateJob(*eval, "failed").ok());
  m = ParsePrometheusText(Get("/metrics")->body);
  ASSERT_TRUE(m.ok());
  EXPECT_EQ((*m)["fleetcal_jobs{kind=\"evaluate\",state=\"running\"}"], 1);
  EXPECT_EQ((*m)["fleetcal_jobs{kind=\"evaluate\",state=\"failed\"}"], 1);
  EXPECT_EQ(GetJson("/api/runs")["runs"][0]["counts"]["failed"], 1);  // newest first

  // The nightly run shows in the trends.
  json trends = GetJson("/api/trends");
  ASSERT_EQ(trends["runs"].size(), 1u);
  EXPECT_DOUBLE_EQ(trends["runs"][0]["means"]["calibrated/ate_m"].get<double>(), 0.3);
}

TEST(MetricsTest, EventsBecomeCountersAndHistograms) {
  Metrics metrics;
  JobRecord j;
  j.id = "j1";
  j.kind = "calibrate";
  j.attempt = 1;
  j.timings = {{"queued", 1000}, {"started", 1500}};
  metrics.ObserveDispatch(j);
  j.attempt = 2;  // a retry, whose backoff ended at 3000
  j.not_before_ms = 3000;
  j.timings = {{"queued", 2000}, {"started", 3250}};
  metrics.ObserveDispatch(j);
  metrics.ObserveLeaseExpiries(3);
  j.timings["finished"] = 63'250;
  metrics.ObserveSucceeded(j);

  // Stages: predict seen from the start (t=3250) until t=5000, then align
  // until the attempt is gone at t=9000.
  Snapshot s;
  LiveJob live;
  live.id = "j1";
  live.kind = "calibrate";
  live.attempt = 2;
  live.started_ms = 3250;
  live.stage = "predict";
  s.time_ms = 4000;
  s.running["j1"] = live;
  metrics.TrackStages(s);
  s.time_ms = 5000;
  s.running["j1"].stage = "align";
  metrics.TrackStages(s);
  s.time_ms = 9000;
  s.running.clear();
  metrics.TrackStages(s);

  auto m = ParsePrometheusText(metrics.Render({}));
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ((*m)["fleetcal_job_retries_total{kind=\"calibrate\"}"], 1);
  EXPECT_EQ((*m)["fleetcal_jobs_dispatched_total{kind=\"calibrate\"}"], 2);
  EXPECT_EQ((*m)["fleetcal_lease_expiries_total"], 3);
  EXPECT_EQ((*m)["fleetcal_dispatch_latency_seconds_count"], 2);
  EXPECT_DOUBLE_EQ((*m)["fleetcal_dispatch_latency_seconds_sum"], 0.5 + 0.25);
  EXPECT_EQ((*m)["fleetcal_dispatch_latency_seconds_bucket{le=\"0.25\"}"], 1);
  EXPECT_EQ((*m)["fleetcal_dispatch_latency_seconds_bucket{le=\"+Inf\"}"], 2);
  EXPECT_DOUBLE_EQ((*m)["fleetcal_job_duration_seconds_sum{kind=\"calibrate\"}"], 60);
  EXPECT_DOUBLE_EQ(
      (*m)["fleetcal_job_stage_duration_seconds_sum{kind=\"calibrate\",stage=\"predict\"}"], 1.75);
  EXPECT_DOUBLE_EQ(
      (*m)["fleetcal_job_stage_duration_seconds_sum{kind=\"calibrate\",stage=\"align\"}"], 4);
  EXPECT_EQ((*m)["fleetcal_job_stage_duration_seconds_count{kind=\"calibrate\",stage=\"align\"}"],
            1);

  // A (kind, state) series that empties stays, at 0.
  ScrapeState state;
  state.jobs[{"calibrate", "queued"}] = 4;
  m = ParsePrometheusText(metrics.Render(state));
  ASSERT_TRUE(m.ok());
  EXPECT_EQ((*m)["fleetcal_jobs{kind=\"calibrate\",state=\"queued\"}"], 4);
  m = ParsePrometheusText(metrics.Render({}));
  ASSERT_TRUE(m.ok());
  ASSERT_TRUE(m->count("fleetcal_jobs{kind=\"calibrate\",state=\"queued\"}"));
  EXPECT_EQ((*m)["fleetcal_jobs{kind=\"calibrate\",state=\"queued\"}"], 0);
}

TEST(ParsePrometheusTextTest, RejectsWhatAScraperWouldReject) {
  EXPECT_TRUE(ParsePrometheusText("# TYPE a gauge\na 1\na{x=\"y z\\\"}\"} 2\n").ok());
  EXPECT_FALSE(ParsePrometheusText("a 1\n").ok());                      // no TYPE
  EXPECT_FALSE(ParsePrometheusText("# TYPE a gauge\na one\n").ok());    // bad value
  EXPECT_FALSE(ParsePrometheusText("# TYPE a gauge\na{x=\"1} 1\n").ok());  // unterminated
  EXPECT_FALSE(ParsePrometheusText("# TYPE a gauge\na 1\na 2\n").ok());  // duplicate
  EXPECT_FALSE(ParsePrometheusText("# TYPE a gauge\n{x=\"1\"} 1\n").ok());  // no name
}

TEST(WebPageTest, TrendPlotHasOnePointPerNightlyRunAndEscapes) {
  json trends = {{"runs", json::array({{{"run", "r1"}, {"means", {{"calibrated/ate_m", 0.3},
                                                                  {"pretrained/ate_m", 0.5}}}},
                                       {{"run", "r2"}, {"means", {{"calibrated/ate_m", 0.2},
                                                                  {"pretrained/ate_m", 0.5}}}}})}};
  std::string svg = web::RenderTrendSvg(trends, "ate_m");
  EXPECT_NE(svg.find("data-series=\"calibrated\""), std::string::npos);
  EXPECT_NE(svg.find("data-series=\"pretrained\""), std::string::npos);
  size_t circles = 0;
  for (size_t p = svg.find("<circle"); p != std::string::npos; p = svg.find("<circle", p + 1)) {
    ++circles;
  }
  EXPECT_EQ(circles, 4u);
  EXPECT_NE(web::RenderTrendSvg(trends, "afe_pct").find("no nightly runs"), std::string::npos);
  EXPECT_EQ(web::EscapeHtml("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
}

}  // namespace
}  // namespace fleetcal::scheduler
