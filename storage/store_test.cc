// Runs, scenes, jobs, logs and opening behaviour of the store.
#include "storage/store.h"

#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <thread>

#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

std::string RawPragma(const std::string& db_path, const std::string& pragma) {
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  std::string value;
  if (sqlite3_prepare_v2(db, ("PRAGMA " + pragma).c_str(), -1, &stmt, nullptr) == SQLITE_OK &&
      sqlite3_step(stmt) == SQLITE_ROW) {
    value = reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0));
  }
  sqlite3_finalize(stmt);
  sqlite3_close(db);
  return value;
}

TEST_F(StoreTest, FreshStoreIsAtLatestSchemaInWalMode) {
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(store->SchemaVersion(), Store::LatestSchemaVersion());
  EXPECT_GE(Store::LatestSchemaVersion(), 2);
  // journal_mode=WAL is a property of the file: another connection sees it.
  EXPECT_EQ(RawPragma(db_path_, "journal_mode"), "wal");
  EXPECT_EQ(RawPragma(db_path_, "user_version"), std::to_string(Store::LatestSchemaVersion()));
  EXPECT_TRUE(std::filesystem::is_directory(db_path_ + ".blobs"));
}

TEST_F(StoreTest, JobStateNamesRoundTrip) {
  for (JobState s : {JobState::kPending, JobState::kQueued, JobState::kRunning,
                     JobState::kSucceeded, JobState::kFailed, JobState::kCancelled}) {
    auto parsed = ParseJobState(JobStateName(s));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, s);
  }
  EXPECT_FALSE(ParseJobState("done").ok());
  EXPECT_TRUE(IsTerminal(JobState::kCancelled));
  EXPECT_FALSE(IsTerminal(JobState::kRunning));
}

TEST_F(StoreTest, CreateRunRoundTripsEveryField) {
  auto store = OpenStore();
  RunRecord run;
  run.id = "run-a";
  run.tag = "nightly";
  run.config = {{"rank", 16}};
  JobRecord cal = MakeJob("cal", "run-a");
  cal.scenes = {"s1", "s2"};
  cal.max_attempts = 5;
  cal.priority = 7;
  JobRecord eval = MakeJob("eval", "", JobState::kPending);
  eval.depends_on = {"cal"};
  eval.kind = "evaluate";
  ASSERT_TRUE(store->CreateRun(run, {{"s1", "/d/s1", {{"fps", 10}}}, {"s2", "/d/s2", {}}},
                               {cal, eval}).ok());

  auto got_run = store->GetRun("run-a");
  ASSERT_TRUE(got_run.ok()) << got_run.status();
  EXPECT_EQ(got_run->tag, "nightly");
  EXPECT_EQ(got_run->status, "active");
  EXPECT_EQ(got_run->config["rank"], 16);
  EXPECT_GT(got_run->created_ms, 0);

  auto jobs = store->ListJobs("run-a");
  ASSERT_TRUE(jobs.ok());
  ASSERT_EQ(jobs->size(), 2u);
  const JobRecord& j0 = (*jobs)[0];
  EXPECT_EQ(j0.id, "cal");
  EXPECT_EQ(j0.run, "run-a");
  EXPECT_EQ(j0.scenes, (std::vector<std::string>{"s1", "s2"}));
  EXPECT_EQ(j0.max_attempts, 5);
  EXPECT_EQ(j0.priority, 7);
  EXPECT_EQ(j0.spec["segment"], "/data/cal");
  EXPECT_TRUE(j0.timings.contains("created"));
  const JobRecord& j1 = (*jobs)[1];
  EXPECT_EQ(j1.run, "run-a");  // filled in from the run
  EXPECT_EQ(j1.state, JobState::kPending);
  EXPECT_EQ(j1.depends_on, std::vector<std::string>{"cal"});
  EXPECT_LT(j0.seq, j1.seq);

  auto scene = store->GetScene("s1");
  ASSERT_TRUE(scene.ok());
  EXPECT_EQ(scene->path, "/d/s1");
  EXPECT_EQ(scene->meta["fps"], 10);
  EXPECT_EQ(store->GetScene("nope").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(store->GetRun("nope").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(store->GetJob("nope").status().code(), StatusCode::kNotFound);
}

TEST_F(StoreTest, CreateRunIsAllOrNothing) {
  auto store = OpenStore();
  MakeRun(*store, "run-1", 2);
  RunRecord run;
  run.id = "run-2";
  // The third job collides with a job of run-1: nothing of run-2 may remain.
  std::vector<JobRecord> jobs = {MakeJob("a", "run-2"), MakeJob("b", "run-2"),
                                 MakeJob("run-1-j0", "run-2")};
  Status status = store->CreateRun(run, {{"new-scene", "/d/new", {}}}, jobs);
  EXPECT_EQ(status.code(), StatusCode::kAlreadyExists) << status;
  EXPECT_EQ(store->GetRun("run-2").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(store->GetJob("a").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(store->GetScene("new-scene").status().code(), StatusCode::kNotFound);
  EXPECT_TRUE(store->ListEvents("a")->empty());
  EXPECT_EQ(store->GetJob("run-1-j0")->run, "run-1");

  // A dependency on a job that exists nowhere is refused the same way.
  JobRecord dangling = MakeJob("c", "run-2");
  dangling.depends_on = {"ghost"};
  status = store->CreateRun(run, {}, {MakeJob("d", "run-2"), dangling});
  EXPECT_EQ(status.code(), StatusCode::kInvalidArgument) << status;
  EXPECT_EQ(store->GetJob("d").status().code(), StatusCode::kNotFound);

  // A duplicate run id is refused and the first run is untouched.
  RunRecord again;
  again.id = "run-1";
  again.tag = "other";
  EXPECT_EQ(store->CreateRun(again, {}, {MakeJob("e", "run-1")}).code(),
            StatusCode::kAlreadyExists);
  EXPECT_EQ(store->GetRun("run-1")->tag, "test");
  EXPECT_EQ(store->ListJobs("run-1")->size(), 2u);

  // And then a correct run-2 goes in whole.
  ASSERT_TRUE(store->CreateRun(run, {}, {MakeJob("a", "run-2"), MakeJob("b", "run-2")}).ok());
  EXPECT_EQ(store->ListJobs("run-2")->size(), 2u);
}

TEST_F(StoreTest, ListJobsInStatesOrdersByPriorityThenInsertion) {
  auto store = OpenStore();
  RunRecord run;
  run.id = "r";
  ASSERT_TRUE(store->CreateRun(run, {},
                               {MakeJob("low1", "r", JobState::kQueued, 0),
                                MakeJob("high1", "r", JobState::kQueued, 5),
                                MakeJob("low2", "r", JobState::kQueued, 0),
                                MakeJob("done", "r", JobState::kSucceeded, 9),
                                MakeJob("high2", "r", JobState::kRunning, 5)}).ok());
  auto jobs = store->ListJobsInStates({JobState::kQueued, JobState::kRunning});
  ASSERT_TRUE(jobs.ok());
  std::vector<std::string> ids;
  for (const auto& j : *jobs) ids.push_back(j.id);
  EXPECT_EQ(ids, (std::vector<std::string>{"high1", "high2", "low1", "low2"}));
  EXPECT_TRUE(store->ListJobsInStates({})->empty());
}

TEST_F(StoreTest, UpdateJobsWritesFieldsAndEventsAtomically) {
  auto store = OpenStore();
  MakeRun(*store, "r", 2);
  JobRecord a = *store->GetJob("r-j0");
  a.state = JobState::kQueued;
  a.attempt = 2;
  a.not_before_ms = 999;
  a.error = "lost worker \xff";  // invalid UTF-8 must not break the JSON or the row
  a.error_retryable = true;
  a.timings["queued"] = 42;
  a.max_attempts = 7;  // `fleetcal retry` raises it
  ASSERT_TRUE(store->UpdateJobs({{a, "requeued"}}).ok());
  JobRecord got = *store->GetJob("r-j0");
  EXPECT_EQ(got.attempt, 2);
  EXPECT_EQ(got.max_attempts, 7);
  EXPECT_EQ(got.not_before_ms, 999);
  EXPECT_TRUE(got.error_retryable);
  EXPECT_EQ(got.error, a.error);
  EXPECT_EQ(got.timings["queued"], 42);
  auto events = store->ListEvents("r-j0");
  ASSERT_TRUE(events.ok());
  ASSERT_EQ(events->size(), 2u);  // created, requeued
  EXPECT_EQ(events->back().what, "requeued");

  // One unknown job fails the batch, and the batch's other rows roll back.
  JobRecord b = *store->GetJob("r-j1");
  b.state = JobState::kRunning;
  JobRecord ghost = MakeJob("ghost", "r");
  EXPECT_EQ(store->UpdateJobs({{b, "assigned"}, {ghost, "x"}}).code(), StatusCode::kNotFound);
  EXPECT_EQ(store->GetJob("r-j1")->state, JobState::kQueued);
  EXPECT_EQ(store->ListEvents("r-j1")->size(), 1u);
}

TEST_F(StoreTest, CountJobsCountsByState) {
  auto store = OpenStore();
  MakeRun(*store, "r", 3);
  MakeRun(*store, "other", 2);
  JobRecord a = *store->GetJob("r-j0");
  a.state = JobState::kFailed;
  ASSERT_TRUE(store->UpdateJob(a, "failed").ok());
  auto c = store->CountJobs("r");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ((*c)[static_cast<size_t>(JobState::kQueued)], 2);
  EXPECT_EQ((*c)[static_cast<size_t>(JobState::kFailed)], 1);
  EXPECT_EQ((*c)[static_cast<size_t>(JobState::kRunning)], 0);
  auto none = store->CountJobs("no-such-run");
  ASSERT_TRUE(none.ok());
  for (int64_t n : *none) EXPECT_EQ(n, 0);
}

TEST_F(StoreTest, RunsListNewestFirstWithTagAndLimit) {
  auto store = OpenStore();
  for (int i = 0; i < 4; ++i) {
    RunRecord run;
    run.id = "run-" + std::to_string(i);
    run.created_ms = 1000 + i;
    run.tag = i % 2 ? "nightly" : "adhoc";
    ASSERT_TRUE(store->CreateRun(run, {}, {}).ok());
  }
  auto all = store->ListRuns();
  ASSERT_EQ(all->size(), 4u);
  EXPECT_EQ((*all)[0].id, "run-3");
  auto nightly = store->ListRuns("nightly", 1);
  ASSERT_EQ(nightly->size(), 1u);
  EXPECT_EQ((*nightly)[0].id, "run-3");
  ASSERT_TRUE(store->SetRunStatus("run-1", "succeeded").ok());
  EXPECT_EQ(store->GetRun("run-1")->status, "succeeded");
  EXPECT_EQ(store->SetRunStatus("run-1", "great").code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(store->SetRunStatus("ghost", "failed").code(), StatusCode::kNotFound);
}

TEST_F(StoreTest, LogsArePerAttemptAndFollowable) {
  auto store = OpenStore();
  ASSERT_TRUE(store->AppendLogs("j", 1, {"a1", "a2"}).ok());
  ASSERT_TRUE(store->AppendLogs("j", 2, {"b1"}).ok());
  ASSERT_TRUE(store->AppendLogs("other", 1, {"x"}).ok());
  auto all = store->GetLogs("j");
  ASSERT_EQ(all->size(), 3u);
  EXPECT_EQ((*all)[0].line, "a1");
  EXPECT_EQ((*all)[2].attempt, 2);
  auto first = store->GetLogs("j", 1);
  ASSERT_EQ(first->size(), 2u);
  auto after = store->GetLogs("j", -1, (*all)[1].seq);
  ASSERT_EQ(after->size(), 1u);
  EXPECT_EQ((*after)[0].line, "b1");
}

TEST_F(StoreTest, BusyTimeoutWaitsForAnotherWriter) {
  auto store = OpenStore();
  MakeRun(*store, "r", 1);
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(db_path_.c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  // The other writer lets go after a moment; with a busy timeout our write
  // waits for it instead of failing at once with SQLITE_BUSY.
  std::thread release([other] {
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
    sqlite3_exec(other, "COMMIT", nullptr, nullptr, nullptr);
  });
  JobRecord job = *store->GetJob("r-j0");
  job.state = JobState::kRunning;
  Status status = store->UpdateJob(job, "assigned");
  release.join();
  sqlite3_close(other);
  EXPECT_TRUE(status.ok()) << status;
  EXPECT_EQ(store->GetJob("r-j0")->state, JobState::kRunning);
}

TEST_F(StoreTest, WriterHeldTooLongIsUnavailable) {
  StoreOptions options;
  options.path = db_path_;
  options.busy_timeout_ms = 50;
  auto store = OpenStore(options);
  MakeRun(*store, "r", 1);
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(db_path_.c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  JobRecord job = *store->GetJob("r-j0");
  job.state = JobState::kRunning;
  Status status = store->UpdateJob(job, "assigned");
  sqlite3_exec(other, "ROLLBACK", nullptr, nullptr, nullptr);
  sqlite3_close(other);
  EXPECT_EQ(status.code(), StatusCode::kUnavailable) << status;
  EXPECT_TRUE(status.retryable());
}

TEST_F(StoreTest, ReaderDoesNotBlockTheWriter) {
  StoreOptions options;
  options.path = db_path_;
  options.busy_timeout_ms = 50;
  auto writer = OpenStore(options);
  MakeRun(*writer, "r", 1);
  options.read_only = true;
  auto reader = OpenStore(options);
  // A reader in the middle of a read transaction (as `store check` or a web
  // page would be): in WAL mode the writer still commits at once.
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open_v2(db_path_.c_str(), &raw, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "BEGIN; SELECT count(*) FROM jobs;", nullptr, nullptr, nullptr),
            SQLITE_OK);
  JobRecord job = *writer->GetJob("r-j0");
  job.state = JobState::kRunning;
  Status status = writer->UpdateJob(job, "assigned");
  sqlite3_exec(raw, "COMMIT", nullptr, nullptr, nullptr);
  sqlite3_close(raw);
  EXPECT_TRUE(status.ok()) << status;
  EXPECT_EQ(reader->GetJob("r-j0")->state, JobState::kRunning);  // and sees the commit
}

TEST_F(StoreTest, CheckReportsRowsThatDoNotParse) {
  auto store = OpenStore();
  MakeRun(*store, "r", 1);
  EXPECT_TRUE(store->Check()->ok());
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(db_path_.c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "UPDATE jobs SET timings = '{broken' WHERE id = 'r-j0'", nullptr,
                         nullptr, nullptr), SQLITE_OK);
  sqlite3_close(raw);
  EXPECT_EQ(store->GetJob("r-j0").status().code(), StatusCode::kDataLoss);
  auto report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_FALSE(report->ok());
  ASSERT_EQ(report->problems.size(), 1u);
  EXPECT_NE(report->problems[0].find("r-j0"), std::string::npos) << report->problems[0];
}

TEST_F(StoreTest, ReadOnlyStoreReadsButRefusesWrites) {
  { auto store = OpenStore(); MakeRun(*store, "r", 1); }
  StoreOptions options;
  options.path = db_path_;
  options.read_only = true;
  auto store = OpenStore(options);
  ASSERT_NE(store, nullptr);
  EXPECT_TRUE(store->GetJob("r-j0").ok());
  JobRecord job = *store->GetJob("r-j0");
  Status status = store->UpdateJob(job, "x");
  EXPECT_EQ(status.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(status.message().find("read-only"), std::string::npos) << status;
  EXPECT_EQ(store->AppendLogs("r-j0", 1, {"x"}).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(store->PutBlob("x").status().code(), StatusCode::kFailedPrecondition);
}

TEST_F(StoreTest, MissingOrUnwritableLocationsGiveClearErrors) {
  StoreOptions options;
  options.path = (dir_ / "absent.db").string();
  options.read_only = true;
  auto missing = Store::Open(options);
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("absent.db"), std::string::npos);

  // A database "inside" a regular file can never be created.
  std::ofstream(dir_ / "plain") << "x";
  options.path = (dir_ / "plain" / "fleetcal.db").string();
  options.read_only = false;
  auto bad_parent = Store::Open(options);
  EXPECT_FALSE(bad_parent.ok());
  EXPECT_NE(bad_parent.status().message().find("plain"), std::string::npos) << bad_parent.status();

  options.path = dir_.string();  // a folder
  EXPECT_EQ(Store::Open(options).status().code(), StatusCode::kInvalidArgument);

  std::ofstream(dir_ / "junk.db") << "this is not a database, just forty-odd bytes of text";
  options.path = (dir_ / "junk.db").string();
  EXPECT_EQ(Store::Open(options).status().code(), StatusCode::kDataLoss);

  options.path = "";
  EXPECT_EQ(Store::Open(options).status().code(), StatusCode::kInvalidArgument);
}

TEST_F(StoreTest, PermissionDeniedDatabaseIsRefusedClearly) {
  if (geteuid() == 0) GTEST_SKIP() << "root ignores file permissions";
  { auto store = OpenStore(); }
  std::filesystem::permissions(db_path_, std::filesystem::perms::owner_read |
                                             std::filesystem::perms::group_read);
  StoreOptions options;
  options.path = db_path_;
  auto store = Store::Open(options);
  EXPECT_EQ(store.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(store.status().message().find("not writable"), std::string::npos) << store.status();
}

}  // namespace
}  // namespace fleetcal::storage
