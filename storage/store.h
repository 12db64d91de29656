// The SQLite artifact store (WAL, one writer connection, busy timeout): runs,
// scenes, jobs, artifacts, adapter_scenes, metrics, events, logs, evolving by
// numbered migrations. Artifact bytes are content-addressed files beside the
// database (`<db>.blobs/ab/abcdef...`), written to a temporary name, fsynced
// and renamed before their row commits: an artifact is visible only once its
// bytes and checksum are durable.
//
// The store knows nothing of sockets or scheduling policy; the scheduler owns
// the state machine and calls these in its event loop. Not thread-safe: one
// Store per thread (the scheduler has one writer; readers may open their own).
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/clock.h"
#include "common/status.h"

namespace fleetcal::storage {

class BlobSpool;  // storage/blobs.h

enum class JobState { kPending, kQueued, kRunning, kSucceeded, kFailed, kCancelled };
const char* JobStateName(JobState state);  // "pending", "queued", ...
StatusOr<JobState> ParseJobState(const std::string& name);
bool IsTerminal(JobState state);  // succeeded, failed, cancelled

struct RunRecord {
  std::string id;
  int64_t created_ms = 0;
  std::string tag;
  std::string status = "active";  // active, succeeded, failed, cancelled
  nlohmann::json config = nlohmann::json::object();
};

struct SceneRecord {
  std::string id;
  std::string path;
  nlohmann::json meta = nlohmann::json::object();
};

struct JobRecord {
  std::string id;
  std::string run;
  std::string kind;                 // "calibrate", "evaluate", or a test kind
  std::vector<std::string> scenes;  // one scene, or a group for multi-scene calibration
  JobState state = JobState::kQueued;
  int priority = 0;                 // higher first; FIFO (seq) within a priority
  int attempt = 0;                  // attempts started so far; a result carries it
  int max_attempts = 3;
  std::string lease_owner;          // worker id while running
  int64_t lease_expires_ms = 0;
  std::vector<std::string> depends_on;  // job ids that must succeed first
  int64_t not_before_ms = 0;        // retry backoff: not dispatched before this time
  nlohmann::json timings = nlohmann::json::object();  // {"created","queued","started","finished"} ms
  std::string error;                // last error message
  bool error_retryable = false;
  nlohmann::json spec = nlohmann::json::object();  // what the handler needs
  int64_t seq = 0;                  // insertion order, set by the store
  // The spec's `config` is the run's config (RunRecord::config). The store
  // keeps that config once, in the run's row, not in each job's spec (a
  // config is kilobytes of JSON; a run has up to 200,000 jobs), and puts it
  // back into `spec` as it reads the job. A job to be created may leave
  // `config` out of its spec and set this: BuildRunGraph does.
  bool spec_has_run_config = false;
};

// Whether a read fills the run's config into the spec of each job that takes
// it (JobRecord::spec_has_run_config): the spec as the handler receives it.
// kLeftOut gives the spec as stored, for a caller comparing or walking many
// jobs without a copy of the config each.
enum class RunConfigInSpec { kFilledIn, kLeftOut };

// Which of a run's jobs a listing shows; an empty field does not filter.
struct JobFilter {
  std::vector<JobState> states;  // any of these
  std::string scene;             // jobs whose scenes hold this one
  bool Matches(const JobRecord& job) const;
  bool empty() const { return states.empty() && scene.empty(); }
  // How many of a run's jobs pass, from its counts by state (indexed by
  // JobState); nullopt when a scene filter needs the rows themselves.
  std::optional<int64_t> CountMatching(const std::array<int64_t, 6>& by_state) const;
};

// A result's artifact before it is stored.
struct ArtifactInput {
  std::string kind;    // "adapter", "trajectory", "ply", "diagnostics", ...
  std::string name;    // file name, e.g. "adapter.safetensors"
  std::string sha256;  // as claimed by the worker; checked against the bytes
  std::string bytes;   // content (a file path variant: see PutBlobFile)
  std::vector<std::string> scenes;  // for adapters: the scenes it was trained on
};

// The two aliases of a scene on one base model (DESIGN.md, "Champion and
// candidate"): the candidate is the newest adapter, the champion the one a
// fleet is meant to use.
inline constexpr const char* kChampion = "champion";
inline constexpr const char* kCandidate = "candidate";

// One adapter of a scene with its lineage and where it stands.
struct AdapterRecord {
  int64_t artifact = 0;
  std::string job;
  std::string run;
  std::string scene;
  std::string base_sha256;    // '' when the adapter does not say (or predates v3)
  std::string config_sha256;
  std::string sha256;
  int64_t bytes = 0;
  int64_t created_ms = 0;
  std::vector<std::string> aliases;  // "champion", "candidate", both or none
  int64_t promoted_ms = 0;           // when it last became champion of the scene; 0: never
  std::string promoted_by;           // what made it champion ("fleetcal promote", "nightly RUN", ...)
};

// Makes `artifact` the champion of `scene` on the artifact's base model.
struct Promotion {
  std::string scene;
  int64_t artifact = 0;
};

struct ArtifactRecord {
  int64_t id = 0;
  std::string job;
  int attempt = 0;
  std::string kind;
  std::string name;
  std::string sha256;
  int64_t bytes = 0;
  int64_t created_ms = 0;
};

struct MetricRecord {
  std::string run;
  std::string job;
  std::string scene;
  std::string variant;  // "pretrained", "calibrated", ...
  std::string name;     // "ate_m", "afe_pct", ...
  double value = 0;
};

struct EventRecord {
  int64_t time_ms = 0;
  std::string job;
  std::string what;
};

struct LogLine {
  std::string job;
  int attempt = 0;
  int64_t seq = 0;
  std::string line;
};

struct StoreOptions {
  std::string path;              // the database file; blobs go to path + ".blobs/"
  int busy_timeout_ms = 5000;
  bool read_only = false;
  // synchronous=NORMAL in WAL mode is durable against process crashes (the
  // failure the scheduler is built for); FULL adds power-loss durability.
  bool synchronous_full = false;
  // WAL checkpoints (which fsync the database) run on a thread of the store's
  // own, with its own connection, instead of inside whichever commit crosses
  // SQLite's auto-checkpoint size: the scheduler's loop never waits for them.
  bool background_checkpoint = false;
  int checkpoint_interval_ms = 200;
  // Tests only: called at named points inside writes (see kFaultResultBlobsDurable);
  // a non-ok Status aborts the write there, as a crash at that point would.
  // Without a hook, FLEETCAL_STORE_PAUSE_AT=<point> in the environment stops
  // the process at that point (storage/fault_pause.h), for tests that SIGKILL
  // a real scheduler mid-transaction.
  std::function<Status(const std::string& point)> fault_hook;
  // The time rows are stamped with (created_ms, updated_ms, promoted_ms...);
  // null: the system clock. The scheduler passes its own, so that a test's
  // fake clock stamps the rows as it stamps the leases. Must outlive the store.
  const Clock* clock = nullptr;
  Status Check() const;
};

// CommitResult: every blob is durable, the row transaction is not committed.
inline constexpr const char* kFaultResultBlobsDurable = "result.blobs_durable";
// UpdateJobs (the scheduler's transitions), before its transaction.
inline constexpr const char* kFaultJobsUpdate = "jobs.update";
// Promote: every champion row of the batch written, the transaction not committed.
inline constexpr const char* kFaultPromoteWritten = "promote.written";
// Promote: the first champion row of the batch written, the others not yet.
inline constexpr const char* kFaultPromoteFirstWritten = "promote.first_written";

struct CheckReport {
  bool integrity_ok = false;
  std::string integrity_message;    // "ok" or what PRAGMA integrity_check said
  int64_t blobs_checked = 0;
  std::vector<std::string> problems;  // missing or corrupt blobs, rows without bytes
  // Blob files no row refers to (e.g. left by a crash before the row commit)
  // and leftover temporaries: harmless, so not problems.
  int64_t orphan_blobs = 0;
  bool ok() const { return integrity_ok && problems.empty(); }
};

class Store {
 public:
  static StatusOr<std::unique_ptr<Store>> Open(const StoreOptions& options);
  ~Store();

  static int LatestSchemaVersion();
  int SchemaVersion() const;

  // --- runs, scenes, jobs -------------------------------------------------
  // A run with all its scenes and jobs in one transaction: all or nothing.
  // A job with spec_has_run_config whose spec holds a `config` other than
  // the run's is refused (InvalidArgument naming it).
  Status CreateRun(const RunRecord& run, const std::vector<SceneRecord>& scenes,
                   const std::vector<JobRecord>& jobs);
  StatusOr<RunRecord> GetRun(const std::string& id);
  // Newest first; tag filter when not empty; limit <= 0 means all.
  StatusOr<std::vector<RunRecord>> ListRuns(const std::string& tag = "", int limit = 0);
  Status SetRunStatus(const std::string& id, const std::string& status);
  StatusOr<SceneRecord> GetScene(const std::string& id);

  StatusOr<JobRecord> GetJob(const std::string& id);
  StatusOr<std::vector<JobRecord>> ListJobs(const std::string& run,
                                            RunConfigInSpec config = RunConfigInSpec::kFilledIn);
  // How many jobs of `run` are in each state (index: JobState), by one
  // aggregate query rather than reading every row.
  StatusOr<std::array<int64_t, 6>> CountJobs(const std::string& run);
  // One page of a run's jobs that pass `filter`, in submit order: the
  // matches from the `offset`-th on, at most `limit` of them (< 0: all).
  // Specs are left out (an empty object): a page is for reading states, and
  // a spec is kilobytes of JSON per job (store_job_pages.cc).
  StatusOr<std::vector<JobRecord>> ListJobPage(const std::string& run, const JobFilter& filter,
                                               int64_t offset, int64_t limit);
  // How many jobs of `run` are in each (kind, state), by one aggregate query.
  StatusOr<std::map<std::pair<std::string, JobState>, int64_t>> CountJobsByKind(
      const std::string& run);
  // Every job in one of `states`, in (priority desc, seq asc) order.
  StatusOr<std::vector<JobRecord>> ListJobsInStates(const std::vector<JobState>& states);

  // Writes the mutable fields of each job (state, attempt, lease, not_before,
  // timings, error) and appends one event per job, all in one transaction.
  // The scheduler batches the transitions of one loop iteration here.
  Status UpdateJobs(const std::vector<std::pair<JobRecord, std::string>>& jobs_and_events);
  Status UpdateJob(const JobRecord& job, const std::string& event) {
    return UpdateJobs({{job, event}});
  }

  // Stores a successful result: every artifact's bytes are made durable and
  // checksum-verified first, then one transaction inserts the artifact rows,
  // adapter_scenes, metrics, the job row as given (succeeded) and an event.
  // Refused with FailedPrecondition (and nothing changed) unless the stored job
  // is running with the same attempt: a stale or duplicate result stores nothing.
  Status CommitResult(const JobRecord& job, std::vector<ArtifactInput> artifacts,
                      const std::vector<MetricRecord>& metrics);
  // Several results in one transaction (the scheduler commits every result
  // of a loop iteration at once). Each is checked and stored exactly as
  // CommitResult would, inside its own savepoint: one refused result (stale,
  // corrupt) changes nothing and leaves the others to commit. Returns one
  // Status per result, in order.
  struct ResultInput {
    JobRecord job;
    std::vector<ArtifactInput> artifacts;
    std::vector<MetricRecord> metrics;
  };
  std::vector<Status> CommitResults(std::vector<ResultInput> results);

  // --- artifacts and blobs -------------------------------------------------
  // Content-addressed put: returns the sha256; idempotent.
  StatusOr<std::string> PutBlob(const std::string& bytes);
  // Moves a finished file into the blob folder (for chunked uploads that were
  // spooled to disk); verifies it has `sha256`.
  Status PutBlobFile(const std::string& file, const std::string& sha256);
  // A blob written piece by piece (storage/blobs.h): what a chunked upload
  // streams into. Once finished, CommitResult takes the artifact with empty
  // bytes and its sha256.
  StatusOr<std::unique_ptr<BlobSpool>> StartSpool();
  // WAL checkpoints done by the background thread (tests, metrics).
  int64_t BackgroundCheckpoints() const;
  // Reads and verifies: DataLoss when the bytes do not match their name.
  StatusOr<std::string> ReadBlob(const std::string& sha256);
  std::string BlobPath(const std::string& sha256) const;
  StatusOr<std::vector<ArtifactRecord>> ListArtifacts(const std::string& job);
  StatusOr<ArtifactRecord> GetArtifact(int64_t id);
  // Newest adapter of a succeeded job trained on `scene` (in `run` when given).
  StatusOr<ArtifactRecord> LatestAdapterForScene(const std::string& scene,
                                                 const std::string& run = "");
  // --- adapter aliases (store_aliases.cc) -----------------------------------
  // The adapter `alias` (kChampion or kCandidate) names for `scene` on base
  // model `base_sha256`. With base "*": on whichever base the scene has that
  // alias; InvalidArgument naming the bases when it has it on more than one.
  // NotFound names the scene and says how to get another adapter.
  StatusOr<ArtifactRecord> AliasedAdapter(const std::string& scene, const std::string& alias,
                                          const std::string& base_sha256 = "*");
  // Every adapter trained on `scene`, newest first, with lineage, aliases and
  // promotion. NotFound when the scene has none.
  StatusOr<std::vector<AdapterRecord>> ListAdapters(const std::string& scene);
  // Champion moves for all `promotions` in one transaction, one event each
  // (on the adapter's job), `by` recorded as what promoted them. Every one is
  // checked first (an adapter of a succeeded job, trained on that scene);
  // one bad promotion changes nothing. Promoting the champion again is a no-op.
  Status Promote(const std::vector<Promotion>& promotions, const std::string& by);

  // Total bytes of all stored artifacts.
  StatusOr<int64_t> ArtifactBytes();

  // --- metrics, events, logs ------------------------------------------------
  StatusOr<std::vector<MetricRecord>> ListMetrics(const std::string& run);
  StatusOr<std::vector<MetricRecord>> ListMetricsForScene(const std::string& scene);
  StatusOr<std::vector<EventRecord>> ListEvents(const std::string& job);
  Status AppendLogs(const std::string& job, int attempt, const std::vector<std::string>& lines);
  // attempt < 0: all attempts.
  StatusOr<std::vector<LogLine>> GetLogs(const std::string& job, int attempt = -1,
                                         int64_t after_seq = 0);

  // PRAGMA integrity_check and every blob's checksum.
  StatusOr<CheckReport> Check();

 private:
  struct Impl;
  explicit Store(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace fleetcal::storage
