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
// which attempt produced an artifact, and per-attempt job logs.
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

// v3: adapter lineage and aliases. Each adapter artifact carries the SHA-256
// of the base weights it was trained on and of its run config (read from its
// safetensors metadata; '' when it has none). `aliases` holds, per scene and
// base model, which adapter is the `candidate` (the newest) and which the
// `champion` (the approved one that PULL by scene serves); adapter_scenes
// records when and by what an adapter last became champion of a scene.
// A store from before v3 keeps serving what it served: each scene's newest
// adapter of a succeeded job becomes its candidate and its champion, under
// the unknown base ''.
constexpr const char* kV3 = R"sql(
ALTER TABLE artifacts ADD COLUMN base_sha256 TEXT NOT NULL DEFAULT '';
ALTER TABLE artifacts ADD COLUMN config_sha256 TEXT NOT NULL DEFAULT '';
ALTER TABLE adapter_scenes ADD COLUMN promoted_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE adapter_scenes ADD COLUMN promoted_by TEXT NOT NULL DEFAULT '';
CREATE TABLE aliases (
  scene TEXT NOT NULL,
  base_sha256 TEXT NOT NULL,
  alias TEXT NOT NULL CHECK (alias IN ('champion', 'candidate')),
  artifact INTEGER NOT NULL REFERENCES artifacts (id),
  set_ms INTEGER NOT NULL,
  PRIMARY KEY (scene, base_sha256, alias)
);
CREATE INDEX aliases_by_artifact ON aliases (artifact);
INSERT INTO aliases (scene, base_sha256, alias, artifact, set_ms)
  SELECT newest.scene, '', kinds.alias, newest.artifact, CAST(strftime('%s', 'now') AS INTEGER) * 1000
  FROM (SELECT s.scene AS scene,
               (SELECT a.id FROM adapter_scenes s2 JOIN artifacts a ON a.id = s2.artifact
                  JOIN jobs j ON j.id = a.job
                WHERE s2.scene = s.scene AND a.kind = 'adapter' AND j.state = 'succeeded'
                ORDER BY a.created_ms DESC, a.id DESC LIMIT 1) AS artifact
        FROM (SELECT DISTINCT scene FROM adapter_scenes) s) newest,
       (SELECT 'champion' AS alias UNION ALL SELECT 'candidate') kinds
  WHERE newest.artifact IS NOT NULL;
UPDATE adapter_scenes SET promoted_ms = CAST(strftime('%s', 'now') AS INTEGER) * 1000,
                          promoted_by = 'migration: the newest adapter when aliases began'
  WHERE EXISTS (SELECT 1 FROM aliases al WHERE al.alias = 'champion'
                AND al.artifact = adapter_scenes.artifact AND al.scene = adapter_scenes.scene);
)sql";

// v4: a run's jobs by state in submit order, so that a page of a run's failed
// jobs (the run page's filter, `fleetcal status RUN --state`) reads those
// rows only, not every row of a run of 200,000 jobs.
constexpr const char* kV4 = R"sql(
CREATE INDEX jobs_by_run_state ON jobs (run, state, seq);
)sql";

// v5: a job's spec no longer holds a copy of its run's config (kilobytes of
// JSON per job, a gigabyte in a run of 200,000 jobs): spec_has_run_config
// says the job takes runs.config, which the store puts back into the spec as
// it reads the job. Stored jobs whose config is their run's (what every
// SUBMIT made) lose the copy; any other spec stays as it was.
constexpr const char* kV5 = R"sql(
ALTER TABLE jobs ADD COLUMN spec_has_run_config INTEGER NOT NULL DEFAULT 0;
UPDATE jobs SET spec = json_remove(spec, '$.config'), spec_has_run_config = 1
  WHERE CASE WHEN json_valid(spec) THEN
          (spec -> '$.config') = (SELECT CASE WHEN json_valid(r.config) THEN json(r.config) END
                                  FROM runs r WHERE r.id = jobs.run)
        ELSE 0 END;
)sql";

const std::vector<Migration>& Migrations() {
  static const std::vector<Migration> migrations = {
      {1, "base schema", kV1},
      {2, "backoff, retryable errors, artifact attempts, logs", kV2},
      {3, "adapter lineage, champion and candidate aliases", kV3},
      {4, "jobs by run and state", kV4},
      {5, "the run config once per run, not in each job's spec", kV5},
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
