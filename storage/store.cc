// Store: opening (pragmas, migrations) and the runs, scenes and jobs tables.
// Results, artifacts, metrics, events, logs and Check are in store_results.cc.
#include "storage/store.h"

#include <chrono>
#include <filesystem>
#include <set>
#include <system_error>

#include "common/fs.h"
#include "storage/migrations.h"
#include "storage/store_impl.h"

namespace fleetcal::storage {

namespace fs = std::filesystem;
using nlohmann::json;

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kPending: return "pending";
    case JobState::kQueued: return "queued";
    case JobState::kRunning: return "running";
    case JobState::kSucceeded: return "succeeded";
    case JobState::kFailed: return "failed";
    case JobState::kCancelled: return "cancelled";
  }
  return "unknown";
}

StatusOr<JobState> ParseJobState(const std::string& name) {
  for (JobState s : {JobState::kPending, JobState::kQueued, JobState::kRunning,
                     JobState::kSucceeded, JobState::kFailed, JobState::kCancelled}) {
    if (name == JobStateName(s)) return s;
  }
  return InvalidArgument("unknown job state '" + name +
                         "' (pending, queued, running, succeeded, failed, cancelled)");
}

bool IsTerminal(JobState state) {
  return state == JobState::kSucceeded || state == JobState::kFailed ||
         state == JobState::kCancelled;
}

Status StoreOptions::Check() const {
  if (path.empty()) return InvalidArgument("store: the database path is empty (--db)");
  if (background_checkpoint && checkpoint_interval_ms <= 0) {
    return InvalidArgument("store: checkpoint_interval_ms must be positive, got " +
                           std::to_string(checkpoint_interval_ms));
  }
  if (busy_timeout_ms < 0) {
    return InvalidArgument("store: busy_timeout_ms must be >= 0, got " +
                           std::to_string(busy_timeout_ms));
  }
  return Status::Ok();
}

// --- helpers shared with store_results.cc ----------------------------------

std::string JsonText(const json& value) {
  return value.dump(-1, ' ', false, json::error_handler_t::replace);
}

StatusOr<json> ParseJsonColumn(const std::string& text, const std::string& what) {
  json value = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (value.is_discarded()) return DataLoss(what + " is not valid JSON in the store");
  return value;
}

json StringArray(const std::vector<std::string>& items) {
  json array = json::array();
  for (const auto& item : items) array.push_back(item);
  return array;
}

StatusOr<std::vector<std::string>> ParseStringArray(const std::string& text,
                                                    const std::string& what) {
  ASSIGN_OR_RETURN(json value, ParseJsonColumn(text, what));
  if (!value.is_array()) return DataLoss(what + " is not a JSON array in the store");
  std::vector<std::string> items;
  for (const auto& item : value) {
    if (!item.is_string()) return DataLoss(what + " holds a non-string in the store");
    items.push_back(item.get<std::string>());
  }
  return items;
}

const char* const kJobColumns =
    "id, run, kind, scenes, state, priority, attempt, max_attempts, lease_owner, "
    "lease_expires_ms, depends_on, not_before_ms, timings, error, error_retryable, spec, seq, "
    "spec_has_run_config";

StatusOr<JobRecord> ReadJobRow(const Stmt& stmt) {
  JobRecord job;
  job.id = stmt.Text(0);
  job.run = stmt.Text(1);
  job.kind = stmt.Text(2);
  ASSIGN_OR_RETURN(job.scenes, ParseStringArray(stmt.Text(3), "job " + job.id + " scenes"));
  ASSIGN_OR_RETURN(job.state, ParseJobState(stmt.Text(4)));
  job.priority = static_cast<int>(stmt.Int(5));
  job.attempt = static_cast<int>(stmt.Int(6));
  job.max_attempts = static_cast<int>(stmt.Int(7));
  job.lease_owner = stmt.Text(8);
  job.lease_expires_ms = stmt.Int(9);
  ASSIGN_OR_RETURN(job.depends_on,
                   ParseStringArray(stmt.Text(10), "job " + job.id + " depends_on"));
  job.not_before_ms = stmt.Int(11);
  ASSIGN_OR_RETURN(job.timings, ParseJsonColumn(stmt.Text(12), "job " + job.id + " timings"));
  job.error = stmt.Text(13);
  job.error_retryable = stmt.Int(14) != 0;
  ASSIGN_OR_RETURN(job.spec, ParseJsonColumn(stmt.Text(15), "job " + job.id + " spec"));
  job.seq = stmt.Int(16);
  job.spec_has_run_config = stmt.Int(17) != 0;
  return job;
}

StatusOr<const json*> Store::Impl::RunConfig(const std::string& run) {
  if (run == config_run) return &config_of_run;
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("SELECT config FROM runs WHERE id = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, run).Step());
  if (!row) return DataLoss("run " + run + " is not in the store, and its jobs take its config");
  ASSIGN_OR_RETURN(config_of_run, ParseJsonColumn(stmt.Text(0), "run " + run + " config"));
  config_run = run;
  return &config_of_run;
}

Status Store::Impl::FillRunConfigs(std::vector<JobRecord>* jobs) {
  for (JobRecord& job : *jobs) {
    if (!job.spec_has_run_config) continue;
    if (!job.spec.is_object()) {
      return DataLoss("job " + job.id + " spec is not a JSON object in the store");
    }
    ASSIGN_OR_RETURN(const json* config, RunConfig(job.run));
    job.spec["config"] = *config;
  }
  return Status::Ok();
}

Status InsertEvent(Db& db, const std::string& job, const std::string& what, int64_t now_ms) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("INSERT INTO events (time_ms, job, what) VALUES (?, ?, ?)"));
  return stmt.Bind(1, now_ms).Bind(2, job).Bind(3, what).Run();
}

Status WriteJobUpdate(Db& db, const JobRecord& job, const std::string& event, int64_t now_ms) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
      "UPDATE jobs SET state = ?, attempt = ?, lease_owner = ?, lease_expires_ms = ?, "
      "not_before_ms = ?, timings = ?, error = ?, error_retryable = ?, max_attempts = ? "
      "WHERE id = ?"));
  RETURN_IF_ERROR(stmt.Bind(1, JobStateName(job.state))
                      .Bind(2, job.attempt)
                      .Bind(3, job.lease_owner)
                      .Bind(4, job.lease_expires_ms)
                      .Bind(5, job.not_before_ms)
                      .Bind(6, JsonText(job.timings))
                      .Bind(7, job.error)
                      .Bind(8, job.error_retryable ? 1 : 0)
                      .Bind(9, job.max_attempts)
                      .Bind(10, job.id)
                      .Run());
  if (db.Changes() == 0) return NotFound("job " + job.id + " is not in the store");
  if (event.empty()) return Status::Ok();
  return InsertEvent(db, job.id, event, now_ms);
}

// --- opening ----------------------------------------------------------------

Store::Store(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Store::~Store() = default;

Store::Impl::~Impl() { StopCheckpointer(); }

void Store::Impl::StopCheckpointer() {
  {
    std::lock_guard<std::mutex> l(checkpoint_mu);
    checkpoint_stop = true;
  }
  checkpoint_cv.notify_all();
  if (checkpointer.joinable()) checkpointer.join();
}

// A PASSIVE checkpoint copies what it can of the WAL into the database
// without taking the write lock and without waiting for readers; once it has
// copied everything, the next commit starts the WAL from its beginning.
Status Store::Impl::StartCheckpointer() {
  auto conn = std::make_shared<Db>();
  RETURN_IF_ERROR(conn->Open(options.path, SQLITE_OPEN_READWRITE));
  // A connection learns the journal mode on its first read; before that its
  // checkpoints are no-ops.
  ASSIGN_OR_RETURN(std::string mode, conn->QueryText("PRAGMA journal_mode"));
  if (mode != "wal") return Internal("store: checkpointer sees journal mode " + mode);
  RETURN_IF_ERROR(db.Exec("PRAGMA wal_autocheckpoint = 0"));
  checkpointer = std::thread([this, conn] {
    std::unique_lock<std::mutex> l(checkpoint_mu);
    while (!checkpoint_stop) {
      checkpoint_cv.wait_for(l, std::chrono::milliseconds(options.checkpoint_interval_ms));
      if (checkpoint_stop) break;
      l.unlock();
      int wal_frames = 0, copied = 0;
      int rc = sqlite3_wal_checkpoint_v2(conn->raw(), nullptr, SQLITE_CHECKPOINT_PASSIVE,
                                         &wal_frames, &copied);
      if (rc == SQLITE_OK && wal_frames > 0) checkpoints.fetch_add(1);
      l.lock();
    }
  });
  return Status::Ok();
}

int64_t Store::BackgroundCheckpoints() const { return impl_->checkpoints.load(); }

int Store::LatestSchemaVersion() { return LatestMigrationVersion(); }
int Store::SchemaVersion() const { return impl_->schema_version; }

namespace {

// Whether the database's -wal file holds frames (a reader must see them).
bool HasWalContent(const std::string& path) {
  std::error_code ec;
  auto size = fs::file_size(path + "-wal", ec);
  return !ec && size > 0;
}

}  // namespace

StatusOr<std::unique_ptr<Store>> Store::Open(const StoreOptions& options) {
  RETURN_IF_ERROR(options.Check());
  auto impl = std::make_unique<Impl>(options);
  const std::string& path = options.path;
  std::error_code ec;
  bool exists = fs::exists(path, ec);
  if (exists && fs::is_directory(path, ec)) {
    return InvalidArgument("store: " + path + " is a folder, not a database file");
  }
  int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
  if (options.read_only) {
    if (!exists) return NotFound("store: database " + path + " does not exist");
    flags = SQLITE_OPEN_READONLY;
  } else if (!exists) {
    fs::path parent = fs::path(path).parent_path();
    if (!parent.empty() && !fs::is_directory(parent, ec)) {
      return IoError("store: cannot create database " + path + ": folder " + parent.string() +
                     " does not exist or is not a folder");
    }
  }
  Db& db = impl->db;
  RETURN_IF_ERROR(db.Open(path, flags));
  sqlite3_busy_timeout(db.raw(), options.busy_timeout_ms);
  if (!options.read_only && sqlite3_db_readonly(db.raw(), "main") == 1) {
    return FailedPrecondition("store: database " + path + " is not writable by this user: fix "
                              "the permissions of the file and its folder, or open it read-only");
  }
  // Reading the header here turns "not a database" into an error at open.
  StatusOr<std::string> first_read = db.QueryText("PRAGMA journal_mode");
  if (!first_read.ok() && options.read_only && !HasWalContent(path)) {
    // A WAL database on a read-only folder or file system: SQLite cannot
    // create the -shm file a reader needs. With no WAL content (the last
    // writer checkpointed and closed) the file alone is the whole database,
    // and no writer can be at work where no -shm can be created: read it
    // as immutable.
    RETURN_IF_ERROR(db.OpenImmutable(path));
    first_read = db.QueryText("PRAGMA journal_mode");
  }
  if (!first_read.ok()) return first_read.status();
  std::string mode = *first_read;
  if (!options.read_only && mode != "wal") {
    // WAL: readers (status, the web page, store check) never block the writer.
    ASSIGN_OR_RETURN(mode, db.QueryText("PRAGMA journal_mode = WAL"));
    if (mode != "wal") {
      return FailedPrecondition("store: cannot put " + path + " in WAL mode (journal_mode is '" +
                                mode + "'); WAL needs shared memory, which some network file "
                                "systems lack: keep the database on a local disk");
    }
  }
  RETURN_IF_ERROR(db.Exec(options.synchronous_full ? "PRAGMA synchronous = FULL"
                                                   : "PRAGMA synchronous = NORMAL"));
  RETURN_IF_ERROR(db.Exec("PRAGMA foreign_keys = ON"));
  if (!options.read_only) {
    RETURN_IF_ERROR(MigrateTo(db).WithContext("store: migrating " + path));
    RETURN_IF_ERROR(MakeDirs(impl->blobs.root()));
    if (options.background_checkpoint) RETURN_IF_ERROR(impl->StartCheckpointer());
  }
  ASSIGN_OR_RETURN(impl->schema_version, ReadSchemaVersion(db));
  if (impl->schema_version != LatestMigrationVersion()) {
    return FailedPrecondition(
        "store: database " + path + " has schema version " +
        std::to_string(impl->schema_version) + " and this binary needs " +
        std::to_string(LatestMigrationVersion()) +
        (impl->schema_version < LatestMigrationVersion()
             ? ": open it read-write once (e.g. start the scheduler) to migrate it"
             : ": use a newer fleetcal"));
  }
  return std::unique_ptr<Store>(new Store(std::move(impl)));
}

// --- runs and scenes ----------------------------------------------------------

namespace {

// The spec as the jobs table keeps it: without the run's config when the
// job takes it (the runs row has it).
std::string StoredSpecText(const JobRecord& job) {
  if (!job.spec_has_run_config || !job.spec.is_object() || !job.spec.contains("config")) {
    return JsonText(job.spec);
  }
  json own = job.spec;
  own.erase("config");
  return JsonText(own);
}

Status InsertJob(Db& db, const JobRecord& job, const std::string& run, int64_t now_ms) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
      "INSERT INTO jobs (id, run, kind, scenes, state, priority, attempt, max_attempts, "
      "lease_owner, lease_expires_ms, depends_on, not_before_ms, timings, error, "
      "error_retryable, spec, spec_has_run_config) "
      "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  json timings = job.timings.is_object() ? job.timings : json::object();
  if (!timings.contains("created")) timings["created"] = now_ms;
  Status status = stmt.Bind(1, job.id)
                      .Bind(2, run)
                      .Bind(3, job.kind)
                      .Bind(4, JsonText(StringArray(job.scenes)))
                      .Bind(5, JobStateName(job.state))
                      .Bind(6, job.priority)
                      .Bind(7, job.attempt)
                      .Bind(8, job.max_attempts)
                      .Bind(9, job.lease_owner)
                      .Bind(10, job.lease_expires_ms)
                      .Bind(11, JsonText(StringArray(job.depends_on)))
                      .Bind(12, job.not_before_ms)
                      .Bind(13, JsonText(timings))
                      .Bind(14, job.error)
                      .Bind(15, job.error_retryable ? 1 : 0)
                      .Bind(16, StoredSpecText(job))
                      .Bind(17, job.spec_has_run_config ? 1 : 0)
                      .Run();
  if (status.code() == StatusCode::kAlreadyExists) {
    return AlreadyExists("job " + job.id + " already exists: job ids must be unique");
  }
  return status;
}

StatusOr<RunRecord> ReadRunRow(const Stmt& stmt) {
  RunRecord run;
  run.id = stmt.Text(0);
  run.created_ms = stmt.Int(1);
  run.tag = stmt.Text(2);
  run.status = stmt.Text(3);
  ASSIGN_OR_RETURN(run.config, ParseJsonColumn(stmt.Text(4), "run " + run.id + " config"));
  return run;
}

}  // namespace

Status Store::CreateRun(const RunRecord& run, const std::vector<SceneRecord>& scenes,
                        const std::vector<JobRecord>& jobs) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  if (run.id.empty()) return InvalidArgument("CreateRun: the run id is empty");
  std::set<std::string> ids;
  for (const JobRecord& job : jobs) {
    if (job.id.empty()) return InvalidArgument("run " + run.id + ": a job has an empty id");
    if (!job.run.empty() && job.run != run.id) {
      return InvalidArgument("job " + job.id + " names run " + job.run + ", not " + run.id);
    }
    if (!ids.insert(job.id).second) {
      return AlreadyExists("run " + run.id + " lists job " + job.id + " twice");
    }
    if (job.spec_has_run_config) {
      if (!job.spec.is_object()) {
        return InvalidArgument("job " + job.id + " takes the run's config, but its spec is not "
                               "a JSON object");
      }
      if (job.spec.contains("config") && job.spec["config"] != run.config) {
        return InvalidArgument("job " + job.id + " takes the config of run " + run.id +
                               ", but its spec holds a different config");
      }
    }
  }
  Db& db = impl_->db;
  int64_t now = impl_->NowMs();
  Transaction txn(&db);
  RETURN_IF_ERROR(txn.Begin());
  {
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
        "INSERT INTO runs (id, created_ms, tag, status, config) VALUES (?, ?, ?, ?, ?)"));
    Status status = stmt.Bind(1, run.id)
                        .Bind(2, run.created_ms > 0 ? run.created_ms : now)
                        .Bind(3, run.tag)
                        .Bind(4, run.status)
                        .Bind(5, JsonText(run.config))
                        .Run();
    if (status.code() == StatusCode::kAlreadyExists) {
      return AlreadyExists("run " + run.id + " already exists");
    }
    RETURN_IF_ERROR(status);
  }
  for (const SceneRecord& scene : scenes) {
    if (scene.id.empty()) return InvalidArgument("run " + run.id + ": a scene has an empty id");
    // A scene recurs across runs (nightly suites): keep one row, newest path.
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
        "INSERT INTO scenes (id, path, meta) VALUES (?, ?, ?) "
        "ON CONFLICT (id) DO UPDATE SET path = excluded.path, meta = excluded.meta"));
    RETURN_IF_ERROR(stmt.Bind(1, scene.id).Bind(2, scene.path).Bind(3, JsonText(scene.meta)).Run());
  }
  for (const JobRecord& job : jobs) {
    for (const std::string& dep : job.depends_on) {
      if (ids.count(dep)) continue;
      ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("SELECT 1 FROM jobs WHERE id = ?"));
      ASSIGN_OR_RETURN(bool found, stmt.Bind(1, dep).Step());
      if (!found) {
        return InvalidArgument("job " + job.id + " depends on " + dep + ", which does not exist");
      }
    }
    RETURN_IF_ERROR(InsertJob(db, job, run.id, now));
    RETURN_IF_ERROR(InsertEvent(db, job.id, std::string("created ") + JobStateName(job.state), now));
  }
  return txn.Commit();
}

StatusOr<RunRecord> Store::GetRun(const std::string& id) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT id, created_ms, tag, status, config FROM runs WHERE id = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, id).Step());
  if (!row) return NotFound("run " + id + " does not exist");
  return ReadRunRow(stmt);
}

StatusOr<std::vector<RunRecord>> Store::ListRuns(const std::string& tag, int limit) {
  std::string sql = "SELECT id, created_ms, tag, status, config FROM runs";
  if (!tag.empty()) sql += " WHERE tag = ?1";
  sql += " ORDER BY created_ms DESC, rowid DESC LIMIT ?2";
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(sql));
  if (!tag.empty()) stmt.Bind(1, tag);
  stmt.Bind(2, limit > 0 ? static_cast<int64_t>(limit) : int64_t{-1});  // -1: no limit
  std::vector<RunRecord> runs;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) break;
    ASSIGN_OR_RETURN(RunRecord run, ReadRunRow(stmt));
    runs.push_back(std::move(run));
  }
  return runs;
}

Status Store::SetRunStatus(const std::string& id, const std::string& status) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  static const std::set<std::string> kStatuses = {"active", "succeeded", "failed", "cancelled"};
  if (!kStatuses.count(status)) {
    return InvalidArgument("run status '" + status + "' is not active, succeeded, failed or "
                           "cancelled");
  }
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare("UPDATE runs SET status = ? WHERE id = ?"));
  RETURN_IF_ERROR(stmt.Bind(1, status).Bind(2, id).Run());
  if (impl_->db.Changes() == 0) return NotFound("run " + id + " does not exist");
  return Status::Ok();
}

StatusOr<SceneRecord> Store::GetScene(const std::string& id) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare("SELECT id, path, meta FROM scenes WHERE id = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, id).Step());
  if (!row) return NotFound("scene " + id + " does not exist");
  SceneRecord scene;
  scene.id = stmt.Text(0);
  scene.path = stmt.Text(1);
  ASSIGN_OR_RETURN(scene.meta, ParseJsonColumn(stmt.Text(2), "scene " + id + " meta"));
  return scene;
}

// --- jobs -----------------------------------------------------------------------

StatusOr<JobRecord> Store::GetJob(const std::string& id) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(std::string("SELECT ") + kJobColumns +
                                                " FROM jobs WHERE id = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, id).Step());
  if (!row) return NotFound("job " + id + " does not exist");
  ASSIGN_OR_RETURN(JobRecord job, ReadJobRow(stmt));
  std::vector<JobRecord> one;
  one.push_back(std::move(job));
  RETURN_IF_ERROR(impl_->FillRunConfigs(&one));
  return std::move(one.front());
}

StatusOr<std::vector<JobRecord>> CollectJobs(Stmt& stmt) {
  std::vector<JobRecord> jobs;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) break;
    ASSIGN_OR_RETURN(JobRecord job, ReadJobRow(stmt));
    jobs.push_back(std::move(job));
  }
  return jobs;
}

StatusOr<std::vector<JobRecord>> Store::ListJobs(const std::string& run, RunConfigInSpec config) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(std::string("SELECT ") + kJobColumns +
                                                " FROM jobs WHERE run = ? ORDER BY seq"));
  stmt.Bind(1, run);
  ASSIGN_OR_RETURN(auto jobs, CollectJobs(stmt));
  if (config == RunConfigInSpec::kFilledIn) RETURN_IF_ERROR(impl_->FillRunConfigs(&jobs));
  return jobs;
}

StatusOr<std::array<int64_t, 6>> Store::CountJobs(const std::string& run) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT state, COUNT(*) FROM jobs WHERE run = ? GROUP BY state"));
  stmt.Bind(1, run);
  std::array<int64_t, 6> counts{};
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) break;
    ASSIGN_OR_RETURN(JobState state, ParseJobState(stmt.Text(0)));
    counts[static_cast<size_t>(state)] = stmt.Int(1);
  }
  return counts;
}

StatusOr<std::vector<JobRecord>> Store::ListJobsInStates(const std::vector<JobState>& states) {
  if (states.empty()) return std::vector<JobRecord>{};
  std::string sql = std::string("SELECT ") + kJobColumns + " FROM jobs WHERE state IN (";
  for (size_t i = 0; i < states.size(); ++i) sql += i ? ", ?" : "?";
  sql += ") ORDER BY priority DESC, seq ASC";
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(sql));
  for (size_t i = 0; i < states.size(); ++i) {
    stmt.Bind(static_cast<int>(i + 1), JobStateName(states[i]));
  }
  ASSIGN_OR_RETURN(auto jobs, CollectJobs(stmt));
  RETURN_IF_ERROR(impl_->FillRunConfigs(&jobs));
  return jobs;
}

Status Store::UpdateJobs(const std::vector<std::pair<JobRecord, std::string>>& jobs_and_events) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  if (jobs_and_events.empty()) return Status::Ok();
  RETURN_IF_ERROR(impl_->Fault(kFaultJobsUpdate));
  int64_t now = impl_->NowMs();
  Transaction txn(&impl_->db);
  RETURN_IF_ERROR(txn.Begin());
  for (const auto& [job, event] : jobs_and_events) {
    RETURN_IF_ERROR(WriteJobUpdate(impl_->db, job, event, now));
  }
  return txn.Commit();
}

}  // namespace fleetcal::storage
