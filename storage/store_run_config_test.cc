// Jobs that take their run's config (JobRecord::spec_has_run_config): the
// config is stored once, in the run's row, and every read of a job's spec
// has it back, as the handler needs it.
#include "storage/sqlite_db.h"
#include "storage/store.h"
#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

using nlohmann::json;

class RunConfigTest : public StoreTest {
 protected:
  // A run with a config of floats and nesting, and `jobs` jobs taking it.
  static RunRecord RunWithConfig(const std::string& id) {
    RunRecord run;
    run.id = id;
    run.config = {{"lora", {{"rank", 8}, {"lr", 1e-07}}}, {"keep", 0.3}, {"name", "a\u00e9"}};
    return run;
  }
  static JobRecord TakingRunConfig(const std::string& id, const std::string& run) {
    JobRecord job = MakeJob(id, run);
    job.spec = {{"run", run}, {"segments", json::array({{{"scene", "s"}, {"path", "/d/s"}}})}};
    job.spec_has_run_config = true;
    return job;
  }
  // The jobs table's spec column of `job`, as stored.
  std::string StoredSpecText(const std::string& job) {
    Db db;
    EXPECT_TRUE(db.Open(db_path_, SQLITE_OPEN_READONLY).ok());
    auto stmt = db.Prepare("SELECT spec FROM jobs WHERE id = ?");
    EXPECT_TRUE(stmt.ok());
    auto row = stmt->Bind(1, job).Step();
    EXPECT_TRUE(row.ok() && *row) << job;
    return row.ok() && *row ? stmt->Text(0) : "";
  }
};

TEST_F(RunConfigTest, AJobTakingTheRunsConfigIsStoredWithoutItAndReadWithIt) {
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  const RunRecord run = RunWithConfig("r1");
  JobRecord cal = TakingRunConfig("r1.c0000", "r1");
  JobRecord own = MakeJob("r1.x0000", "r1");  // a config of its own: kept as given
  own.spec = {{"config", {{"sleep_ms", 5}}}};
  ASSERT_TRUE(store->CreateRun(run, {{"s", "/d/s", {}}}, {cal, own}).ok());

  EXPECT_EQ(StoredSpecText("r1.c0000").find("config"), std::string::npos)
      << StoredSpecText("r1.c0000");
  json expected = cal.spec;
  expected["config"] = run.config;
  auto got = store->GetJob("r1.c0000");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->spec, expected);
  EXPECT_TRUE(got->spec_has_run_config);
  EXPECT_EQ(store->GetJob("r1.x0000")->spec, own.spec);
  EXPECT_FALSE(store->GetJob("r1.x0000")->spec_has_run_config);

  auto listed = store->ListJobs("r1");
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->size(), 2u);
  EXPECT_EQ(listed->at(0).spec, expected);
  EXPECT_EQ(listed->at(1).spec, own.spec);
  auto as_stored = store->ListJobs("r1", RunConfigInSpec::kLeftOut);
  ASSERT_TRUE(as_stored.ok()) << as_stored.status();
  EXPECT_EQ(as_stored->at(0).spec, cal.spec);
  auto queued = store->ListJobsInStates({JobState::kQueued});
  ASSERT_TRUE(queued.ok()) << queued.status();
  ASSERT_EQ(queued->size(), 2u);
  EXPECT_EQ(queued->at(0).spec, expected);
}

TEST_F(RunConfigTest, EachJobReadsItsOwnRunsConfig) {
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  RunRecord a = RunWithConfig("ra"), b = RunWithConfig("rb");
  b.config["lora"]["rank"] = 16;
  ASSERT_TRUE(store->CreateRun(a, {}, {TakingRunConfig("ra.c0", "ra")}).ok());
  ASSERT_TRUE(store->CreateRun(b, {}, {TakingRunConfig("rb.c0", "rb")}).ok());
  // Alternating between the runs: no config of one run is served for the other.
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(store->GetJob("ra.c0")->spec["config"], a.config);
    EXPECT_EQ(store->GetJob("rb.c0")->spec["config"], b.config);
  }
  auto both = store->ListJobsInStates({JobState::kQueued});
  ASSERT_TRUE(both.ok()) << both.status();
  for (const JobRecord& j : *both) {
    EXPECT_EQ(j.spec["config"], j.run == "ra" ? a.config : b.config) << j.id;
  }
}

TEST_F(RunConfigTest, AJobWhoseSpecContradictsTheRunsConfigIsRefusedAndNothingStored) {
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  const RunRecord run = RunWithConfig("r2");
  JobRecord same = TakingRunConfig("r2.c0000", "r2");
  same.spec["config"] = run.config;  // the run's own: fine, stored once
  JobRecord other = TakingRunConfig("r2.c0001", "r2");
  other.spec["config"] = {{"lora", {{"rank", 4}}}};
  Status st = store->CreateRun(run, {}, {same, other});
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << st;
  EXPECT_NE(st.message().find("r2.c0001"), std::string::npos) << st;
  EXPECT_EQ(store->GetRun("r2").status().code(), StatusCode::kNotFound);

  ASSERT_TRUE(store->CreateRun(run, {}, {same}).ok());
  EXPECT_EQ(StoredSpecText("r2.c0000").find("config"), std::string::npos);
  EXPECT_EQ(store->GetJob("r2.c0000")->spec, same.spec);
}

}  // namespace
}  // namespace fleetcal::storage
