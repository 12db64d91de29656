// Migrations from an empty file and from every earlier schema version, with
// the data written at that version surviving.
#include "storage/migrations.h"

#include "storage/store.h"
#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

using nlohmann::json;

class MigrationTest : public StoreTest, public ::testing::WithParamInterface<int> {};

// Before v5 a SUBMIT's jobs each held the run's config in their spec.
constexpr const char* kSpecWithRunConfig =
    R"({"calibrate_job":"old-job","config":{"lr":1e-07,"rank":8},"run":"old-run",)"
    R"("segments":[{"path":"/d/s","scene":"s"}]})";
// A spec whose config is not its run's (a job made by other means): kept.
constexpr const char* kSpecWithOwnConfig = R"({"config":{"sleep_ms":5},"run":"old-run"})";

// Rows as a binary at `version` would have written them (v1 has no
// not_before_ms, error_retryable, artifacts.attempt or logs).
void WriteRowsAtVersion(Db& db, int version) {
  if (version < 1) return;
  ASSERT_TRUE(db.Exec("INSERT INTO runs (id, created_ms, tag, status, config) "
                      "VALUES ('old-run', 100, 'legacy', 'active', "
                      "'{\"lr\":1e-07,\"rank\":8}')").ok());
  ASSERT_TRUE(db.Exec("INSERT INTO scenes (id, path, meta) VALUES ('s', '/d/s', '{}')").ok());
  ASSERT_TRUE(db.Exec("INSERT INTO jobs (id, run, kind, scenes, state, priority, attempt) "
                      "VALUES ('old-job', 'old-run', 'calibrate', '[\"s\"]', 'succeeded', 3, 1)")
                  .ok());
  ASSERT_TRUE(db.Exec(std::string("INSERT INTO jobs (id, run, kind, scenes, state, depends_on, spec) "
                                  "VALUES ('old-eval', 'old-run', 'evaluate', '[\"s\"]', 'queued', "
                                  "'[\"old-job\"]', '") + kSpecWithRunConfig + "')").ok());
  ASSERT_TRUE(db.Exec(std::string("INSERT INTO jobs (id, run, kind, state, spec) VALUES "
                                  "('old-other', 'old-run', 'sleep', 'queued', '") +
                      kSpecWithOwnConfig + "')").ok());
  ASSERT_TRUE(db.Exec("INSERT INTO artifacts (job, kind, name, sha256, bytes, created_ms) VALUES "
                      "('old-job', 'adapter', 'adapter.safetensors', '" + std::string(64, 'a') +
                      "', 10, 200)").ok());
  ASSERT_TRUE(db.Exec("INSERT INTO adapter_scenes (artifact, scene) VALUES (1, 's')").ok());
  ASSERT_TRUE(db.Exec("INSERT INTO metrics (run, job, scene, variant, name, value) VALUES "
                      "('old-run', 'old-job', 's', 'calibrated', 'ate_m', 0.5)").ok());
  if (version < 3) return;
  // From v3 on, a stored adapter becomes its scene's candidate (and champion
  // when the scene had none) as it is committed.
  ASSERT_TRUE(db.Exec("INSERT INTO aliases (scene, base_sha256, alias, artifact, set_ms) VALUES "
                      "('s', '', 'champion', 1, 200), ('s', '', 'candidate', 1, 200)").ok());
}

TEST_P(MigrationTest, OpensAndMigratesFromVersion) {
  const int from = GetParam();
  {
    Db db;
    ASSERT_TRUE(db.Open(db_path_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE).ok());
    if (from > 0) ASSERT_TRUE(MigrateTo(db, from).ok());
    EXPECT_EQ(*ReadSchemaVersion(db), from);
    WriteRowsAtVersion(db, from);
  }
  if (from > 0 && from < Store::LatestSchemaVersion()) {
    // A read-only open cannot migrate, and says how to.
    StoreOptions ro;
    ro.path = db_path_;
    ro.read_only = true;
    auto refused = Store::Open(ro);
    EXPECT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(refused.status().message().find("migrate"), std::string::npos) << refused.status();
  }
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(store->SchemaVersion(), Store::LatestSchemaVersion());

  if (from >= 1) {
    auto run = store->GetRun("old-run");
    ASSERT_TRUE(run.ok()) << run.status();
    EXPECT_EQ(run->config, json({{"lr", 1e-07}, {"rank", 8}}));
    auto job = store->GetJob("old-job");
    ASSERT_TRUE(job.ok()) << job.status();
    EXPECT_EQ(job->state, JobState::kSucceeded);
    EXPECT_EQ(job->priority, 3);
    EXPECT_EQ(job->not_before_ms, 0);  // v2 default
    EXPECT_FALSE(job->error_retryable);
    // v5: the run's config, stored once, is in the spec as before; a config
    // of the job's own is its own.
    auto eval = store->GetJob("old-eval");
    ASSERT_TRUE(eval.ok()) << eval.status();
    EXPECT_EQ(eval->spec, json::parse(kSpecWithRunConfig));
    EXPECT_TRUE(eval->spec_has_run_config);
    EXPECT_EQ(store->ListJobs("old-run", RunConfigInSpec::kLeftOut)->at(1).spec.count("config"), 0u);
    auto other = store->GetJob("old-other");
    ASSERT_TRUE(other.ok()) << other.status();
    EXPECT_EQ(other->spec, json::parse(kSpecWithOwnConfig));
    EXPECT_FALSE(other->spec_has_run_config);
    auto adapter = store->LatestAdapterForScene("s");
    ASSERT_TRUE(adapter.ok()) << adapter.status();
    EXPECT_EQ(adapter->attempt, 0);
    // Aliases begin with what PULL served before them: the newest adapter is
    // the scene's champion and candidate, on the unknown base.
    auto champion = store->AliasedAdapter("s", kChampion);
    ASSERT_TRUE(champion.ok()) << champion.status();
    EXPECT_EQ(champion->id, adapter->id);
    EXPECT_EQ(store->AliasedAdapter("s", kCandidate, "")->id, adapter->id);
    if (from < 3) {  // the aliases were made by migration 3
      EXPECT_NE(store->ListAdapters("s")->at(0).promoted_by.find("migration"), std::string::npos);
    }
    EXPECT_EQ(store->ListMetrics("old-run")->size(), 1u);
  }
  // Everything of the latest schema works on the migrated file.
  MakeRun(*store, "new-run", 1);
  JobRecord job = *store->GetJob("new-run-j0");
  job.not_before_ms = 77;
  ASSERT_TRUE(store->UpdateJob(job, "backoff").ok());
  EXPECT_EQ(store->GetJob("new-run-j0")->not_before_ms, 77);
  ASSERT_TRUE(store->AppendLogs("new-run-j0", 1, {"hello"}).ok());
  EXPECT_EQ(store->GetLogs("new-run-j0")->size(), 1u);
  auto report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->integrity_ok) << report->integrity_message;

  // Reopening an up-to-date store is a no-op.
  store.reset();
  auto again = OpenStore();
  EXPECT_EQ(again->SchemaVersion(), Store::LatestSchemaVersion());
  EXPECT_TRUE(again->GetJob("new-run-j0").ok());
}

std::vector<int> EarlierVersions() {
  std::vector<int> versions;
  for (int v = 0; v < LatestMigrationVersion(); ++v) versions.push_back(v);
  return versions;
}

INSTANTIATE_TEST_SUITE_P(EveryEarlierVersion, MigrationTest,
                         ::testing::ValuesIn(EarlierVersions()),
                         [](const auto& info) { return "FromV" + std::to_string(info.param); });

TEST_F(StoreTest, NewerSchemaThanThisBinaryIsRefused) {
  { auto store = OpenStore(); }
  {
    Db db;
    ASSERT_TRUE(db.Open(db_path_, SQLITE_OPEN_READWRITE).ok());
    ASSERT_TRUE(db.Exec("PRAGMA user_version = " +
                        std::to_string(Store::LatestSchemaVersion() + 1)).ok());
  }
  StoreOptions options;
  options.path = db_path_;
  auto store = Store::Open(options);
  EXPECT_EQ(store.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(store.status().message().find("newer"), std::string::npos) << store.status();
}

}  // namespace
}  // namespace fleetcal::storage
