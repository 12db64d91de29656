#include "storage/migrations.h"

#include <string>
#include <vector>

namespace fleetcal::storage {
namespace {

struct Migration {
  int version;
  const char* what;
  const char* sql;
};

// v1: the base schema of DESIGN.md. JSON-valued fields are TEXT holding JSON.
// jobs.seq is the rowid: insertion order for FIFO within a priority.
constexpr const char* kV1 = R"sql(
CREATE TABLE runs (
  id TEXT PRIMARY KEY,
  created_ms INTEGER NOT NULL,
  tag TEXT NOT NULL DEFAULT '',
  status TEXT NOT NULL DEFAULT 'active',
  config TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX runs_by_created ON runs (created_ms);
CREATE INDEX runs_by_tag ON runs (tag, created_ms);
CREATE TABLE scenes (
  id TEXT PRIMARY KEY,
  path TEXT NOT NULL,
  meta TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE jobs (
  seq INTEGER PRIMARY KEY AUTOINCREMENT,
  id TEXT NOT NULL UNIQUE,
  run TEXT NOT NULL REFERENCES runs (id),
  kind TEXT NOT NULL,
  scenes TEXT NOT NULL DEFAULT '[]',
  state TEXT NOT NULL,
  priority INTEGER NOT NULL DEFAULT 0,
  attempt INTEGER NOT NULL DEFAULT 0,
  max_attempts INTEGER NOT NULL DEFAULT 3,
  lease_owner TEXT NOT NULL DEFAULT '',
  lease_expires_ms INTEGER NOT NULL DEFAULT 0,
  depends_on TEXT NOT NULL DEFAULT '[]',
  timings TEXT NOT NULL DEFAULT '{}',
  error TEXT NOT NULL DEFAULT '',
  spec TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX jobs_by_run ON jobs (run, seq);
CREATE INDEX jobs_by_state ON jobs (state, priority DESC, seq);
CREATE TABLE artifacts (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  job TEXT NOT NULL REFERENCES jobs (id),
  kind TEXT NOT NULL,
  name TEXT NOT NULL,
  sha256 TEXT NOT NULL,
  bytes INTEGER NOT NULL,
  created_ms INTEGER NOT NULL
);
CREATE INDEX artifacts_by_job ON artifacts (job);
CREATE INDEX artifacts_by_sha ON artifacts (sha256);
CREATE TABLE adapter_scenes (
  artifact INTEGER NOT NULL REFERENCES artifacts (id),
  scene TEXT NOT NULL,
  PRIMARY KEY (artifact, scene)
);
CREATE INDEX adapter_scenes_by_scene ON adapter_scenes (scene);
CREATE TABLE metrics (
  run TEXT NOT NULL REFERENCES runs (id),
  job TEXT NOT NULL,
  scene TEXT NOT NULL DEFAULT '',
  variant TEXT NOT NULL DEFAULT '',
  name TEXT NOT NULL,
  value REAL NOT NULL
);
CREATE INDEX metrics_by_run ON metrics (run);
CREATE INDEX metrics_by_scene ON metrics (scene);
CREATE TABLE events (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  time_ms INTEGER NOT NULL,
  job TEXT NOT NULL,
  what TEXT NOT NULL
);
CREATE INDEX events_by_job ON events (job, id);
)sql";

// v2: retry backoff (not_before_ms), whether the last error is retryable,
// which attempt produced an artifact, and per-attempt job logs (issue 8).
constexpr const char* kV2 = R"sql(
ALTER TABLE jobs ADD COLUMN not_before_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN error_retryable INTEGER NOT NULL DEFAULT 0;
ALTER TABLE artifacts ADD COLUMN attempt INTEGER NOT NULL DEFAULT 0;
CREATE TABLE logs (
  seq INTEGER PRIMARY KEY AUTOINCREMENT,
  job TEXT NOT NULL,
  attempt INTEGER NOT NULL,
  line TEXT NOT NULL
);
CREATE INDEX logs_by_job ON logs (job, attempt, seq);
)sql";

const std::vector<Migration>& Migrations() {
  static const std::vector<Migration> migrations = {
      {1, "base schema", kV1},
      {2, "backoff, retryable errors, artifact attempts, logs", kV2},
  };
  return migrations;
}

}  // namespace

int LatestMigrationVersion() { return Migrations().back().version; }

StatusOr<int> ReadSchemaVersion(Db& db) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("PRAGMA user_version"));
  ASSIGN_OR_RETURN(bool row, stmt.Step());
  if (!row) return Internal("PRAGMA user_version returned no row");
  return static_cast<int>(stmt.Int(0));
}

Status MigrateTo(Db& db, int target) {
  int latest = LatestMigrationVersion();
  if (target <= 0) target = latest;
  if (target > latest) {
    return InvalidArgument("schema version " + std::to_string(target) + " is unknown (latest is " +
                           std::to_string(latest) + ")");
  }
  ASSIGN_OR_RETURN(int current, ReadSchemaVersion(db));
  if (current > latest) {
    return FailedPrecondition("database " + db.path() + " has schema version " +
                              std::to_string(current) + ", newer than this binary's " +
                              std::to_string(latest) + ": use a newer fleetcal");
  }
  if (current >= target) return Status::Ok();  // no write lock on a plain open
  // Read the version again inside the write transaction: two processes opening a
  // fresh database at once must not both run migration 1.
  for (const Migration& m : Migrations()) {
    Transaction txn(&db);
    RETURN_IF_ERROR(txn.Begin());
    ASSIGN_OR_RETURN(int version, ReadSchemaVersion(db));
    if (version > latest) {
      return FailedPrecondition("database " + db.path() + " has schema version " +
                                std::to_string(version) + ", newer than this binary's " +
                                std::to_string(latest) + ": use a newer fleetcal");
    }
    if (m.version <= version) continue;
    if (m.version > target) break;
    RETURN_IF_ERROR(db.Exec(m.sql).WithContext("migration " + std::to_string(m.version) + " (" +
                                               m.what + ") of " + db.path()));
    // PRAGMA takes no bound parameters; the value is our own integer.
    RETURN_IF_ERROR(db.Exec("PRAGMA user_version = " + std::to_string(m.version)));
    RETURN_IF_ERROR(txn.Commit());
  }
  return Status::Ok();
}

}  // namespace fleetcal::storage
