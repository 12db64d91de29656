// The run page a page at a time (filters by state and scene), and the counts
// of the index and /metrics from the loop's tally rather than the jobs'
// rows: a store written in the test, a Snapshot published by it, the server
// on a free loopback port.
#include <map>

#include "scheduler/http_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

using nlohmann::json;
using storage::JobRecord;
using storage::JobState;

constexpr int kJobs = 250;

// Job i of run `run`: kind by i % 2, state by i % 6, scene by i / 2 (a
// calibrate and an evaluate job per scene).
JobState StateOf(int i) { return static_cast<JobState>(i % 6); }

class RunPageTest : public HttpTestBase {
 protected:
  void MakeRun(const std::string& run_id, int jobs, const std::string& status = "active") {
    storage::RunRecord run;
    run.id = run_id;
    std::vector<storage::SceneRecord> scenes;
    std::vector<JobRecord> records;
    for (int i = 0; i < jobs; ++i) {
      const std::string scene = run_id + "-s" + std::to_string(i / 2);
      if (i % 2 == 0) scenes.push_back({scene, "/d/" + scene, {}});
      JobRecord j;
      j.id = run_id + ".j" + std::to_string(1000 + i);
      j.run = run_id;
      j.kind = i % 2 ? "evaluate" : "calibrate";
      j.scenes = {scene};
      j.state = StateOf(i);
      records.push_back(j);
    }
    ASSERT_TRUE(store_->CreateRun(run, scenes, records).ok());
    if (status != "active") ASSERT_TRUE(store_->SetRunStatus(run_id, status).ok());
  }

  std::map<std::string, double> Scrape() {
    auto r = Get("/metrics");
    if (!r) return {};
    auto m = ParsePrometheusText(r->body);
    return m.ok() ? *m : std::map<std::string, double>{};
  }

};

std::vector<std::string> Ids(const json& view) {
  std::vector<std::string> ids;
  for (const auto& j : view["jobs"]) ids.push_back(j["id"]);
  return ids;
}

std::string JobId(int i) { return "run-p.j" + std::to_string(1000 + i); }

TEST_F(RunPageTest, PagesWalkTheRunInSubmitOrder) {
  MakeRun("run-p", kJobs);
  Serve(Snapshot{});
  json first = GetJson("/api/runs/run-p");
  ASSERT_TRUE(first.is_object());
  EXPECT_EQ(first["jobs_total"], kJobs);
  ASSERT_EQ(first["jobs"].size(), 100u);
  EXPECT_EQ(first["jobs"][0]["id"], JobId(0));
  EXPECT_EQ(first["page"]["matched"], kJobs);
  EXPECT_TRUE(first["page"]["has_next"].get<bool>());
  json last = GetJson("/api/runs/run-p?page=3");
  ASSERT_EQ(last["jobs"].size(), 50u);
  EXPECT_EQ(last["jobs"][0]["id"], JobId(200));
  EXPECT_FALSE(last["page"]["has_next"].get<bool>());
  json small = GetJson("/api/runs/run-p?per_page=7&page=2");
  ASSERT_EQ(small["jobs"].size(), 7u);
  EXPECT_EQ(small["jobs"][0]["id"], JobId(7));
  // The counts are of the whole run, whatever the page.
  EXPECT_EQ(last["counts"]["failed"], first["counts"]["failed"]);
  int failed = 0;
  for (int i = 0; i < kJobs; ++i) failed += StateOf(i) == JobState::kFailed;
  EXPECT_EQ(first["counts"]["failed"], failed);
}

TEST_F(RunPageTest, FiltersByStateAndSceneAndRefusesBadParameters) {
  MakeRun("run-p", kJobs);
  Serve(Snapshot{});
  json failed = GetJson("/api/runs/run-p?state=failed&per_page=1000");
  std::vector<std::string> want;
  for (int i = 0; i < kJobs; ++i) {
    if (StateOf(i) == JobState::kFailed) want.push_back(JobId(i));
  }
  EXPECT_EQ(Ids(failed), want);
  EXPECT_EQ(failed["page"]["matched"], want.size());
  json two = GetJson("/api/runs/run-p?state=failed,cancelled&per_page=1000");
  for (const auto& j : two["jobs"]) EXPECT_TRUE(j["state"] == "failed" || j["state"] == "cancelled");
  EXPECT_GT(two["jobs"].size(), want.size());
  json scene = GetJson("/api/runs/run-p?scene=run-p-s12");  // not run-p-s120..
  EXPECT_EQ(Ids(scene), (std::vector<std::string>{JobId(24), JobId(25)}));
  EXPECT_TRUE(scene["page"]["matched"].is_null());
  EXPECT_FALSE(scene["page"]["has_next"].get<bool>());
  for (const char* bad : {"?page=0", "?page=x", "?per_page=1001", "?state=done"}) {
    auto r = Get(std::string("/api/runs/run-p") + bad);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400) << bad;
  }
  auto r = Get("/api/runs/run-p?state=done");
  EXPECT_NE(r->body.find("'state'"), std::string::npos) << r->body;
  // The page: only the page's rows, the filter kept in the pager's links.
  auto html = Get("/runs/run-p?state=queued");
  ASSERT_TRUE(html);
  EXPECT_EQ(html->status, 200);
  EXPECT_NE(html->body.find("data-job=\"" + JobId(1) + "\""), std::string::npos);
  EXPECT_EQ(html->body.find("data-job=\"" + JobId(0) + "\""), std::string::npos);
  EXPECT_NE(html->body.find("id=\"job-filter\""), std::string::npos);
  auto page1 = Get("/runs/run-p");
  EXPECT_NE(page1->body.find("href=\"/runs/run-p?page=2\""), std::string::npos);
  EXPECT_EQ(page1->body.find("data-job=\"" + JobId(100) + "\""), std::string::npos);
  auto page2 = Get("/runs/run-p?state=pending&per_page=10&page=2");
  EXPECT_NE(page2->body.find("href=\"/runs/run-p?state=pending&amp;per_page=10&amp;page=3\""),
            std::string::npos);
  EXPECT_NE(page2->body.find("href=\"/runs/run-p?state=pending&amp;per_page=10\""),
            std::string::npos);
}

TEST_F(RunPageTest, ARunInTheSnapshotIsCountedByItsTallyOthersByTheStore) {
  MakeRun("run-live", 12);
  MakeRun("run-done", 12, "failed");
  // The loop's counters, ahead of the rows it has not written yet.
  Snapshot s;
  s.table_loads = 1;
  RunTally t;
  t.state = "active";
  t.by_kind["calibrate"] = {0, 40, 2, 0, 0, 0};
  s.runs["run-live"] = t;
  Serve(s);
  auto m = Scrape();
  EXPECT_EQ(m["fleetcal_jobs{kind=\"calibrate\",state=\"queued\"}"], 40);  // run-done has none
  EXPECT_EQ(m["fleetcal_jobs{kind=\"calibrate\",state=\"running\"}"], 2 + 2);
  json runs = GetJson("/api/runs");
  for (const auto& r : runs["runs"]) {
    EXPECT_EQ(r["jobs_total"], r["run"] == "run-live" ? 42 : 12) << r["run"];
  }
  EXPECT_EQ(GetJson("/api/runs/run-live")["counts"]["queued"], 40);

  // A run that ended after the snapshot was taken: the store says so first,
  // and its counts are the store's, not the snapshot's older tally.
  MakeRun("run-ended", 6, "succeeded");
  RunTally before_end;
  before_end.state = "active";
  before_end.by_kind["evaluate"] = {0, 0, 3, 0, 0, 0};
  s.runs["run-ended"] = before_end;
  board_.Publish(std::make_shared<Snapshot>(s));
  json ended = GetJson("/api/runs/run-ended")["counts"];
  EXPECT_EQ(ended["running"], 1) << ended;  // job 2 of StateOf, not the tally's 3
  EXPECT_EQ(ended["succeeded"], 1) << ended;
  m = Scrape();
  EXPECT_EQ(m["fleetcal_jobs{kind=\"evaluate\",state=\"running\"}"], 0);
  s.runs.erase("run-ended");

  // A finished run changes only through a RETRY, which loads it into the
  // table: its count is kept while table_loads stays, read again once it moves.
  JobRecord j = *store_->GetJob("run-done.j1000");
  j.state = JobState::kSucceeded;
  ASSERT_TRUE(store_->UpdateJob(j, "changed behind the reader").ok());
  m = Scrape();
  EXPECT_EQ(m["fleetcal_jobs{kind=\"calibrate\",state=\"succeeded\"}"], 0);
  s.table_loads = 2;
  board_.Publish(std::make_shared<Snapshot>(s));
  m = Scrape();
  EXPECT_EQ(m["fleetcal_jobs{kind=\"calibrate\",state=\"succeeded\"}"], 1);
}

}  // namespace
}  // namespace fleetcal::scheduler
