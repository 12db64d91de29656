// Private to storage/: the state behind Store and the row <-> record helpers
// that store.cc (runs, scenes, jobs) and store_results.cc (results,
// artifacts, metrics, events, logs, check) share.
#pragma once

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "storage/blobs.h"
#include "storage/fault_pause.h"
#include "storage/sqlite_db.h"
#include "storage/store.h"

namespace fleetcal::storage {

struct Store::Impl {
  explicit Impl(const StoreOptions& o)
      : options(o), clock(o.clock ? o.clock : &DefaultSystemClock()), blobs(o.path + ".blobs") {}
  ~Impl();
  StoreOptions options;
  const Clock* clock;
  Db db;
  BlobStore blobs;
  int schema_version = 0;
  // The background checkpointer (StoreOptions::background_checkpoint).
  std::thread checkpointer;
  std::mutex checkpoint_mu;
  std::condition_variable checkpoint_cv;
  bool checkpoint_stop = false;
  std::atomic<int64_t> checkpoints{0};
  Status StartCheckpointer();
  void StopCheckpointer();

  // The config of the run read last (a run's config never changes once
  // stored): dispatching a run's jobs one after another reads it once.
  std::string config_run;
  nlohmann::json config_of_run;
  StatusOr<const nlohmann::json*> RunConfig(const std::string& run);
  // Puts the run's config into the spec of each job that takes it
  // (JobRecord::spec_has_run_config).
  Status FillRunConfigs(std::vector<JobRecord>* jobs);

  Status CheckWritable() const {
    if (options.read_only) {
      return FailedPrecondition("store " + options.path + " is open read-only; this needs a "
                                "read-write store (open it without read_only)");
    }
    return Status::Ok();
  }
  int64_t NowMs() const { return clock->NowMs(); }
  Status Fault(const char* point) const {
    if (options.fault_hook) return options.fault_hook(point);
    PauseIfAsked(point);
    return Status::Ok();
  }
};

// JSON columns: dumped with invalid UTF-8 replaced (worker error text may
// hold any bytes), parsed without exceptions.
std::string JsonText(const nlohmann::json& value);
StatusOr<nlohmann::json> ParseJsonColumn(const std::string& text, const std::string& what);
nlohmann::json StringArray(const std::vector<std::string>& items);
StatusOr<std::vector<std::string>> ParseStringArray(const std::string& text,
                                                    const std::string& what);

// The column list that ReadJobRow expects, in order. ReadJobRow gives the
// spec as stored: without the run's config (Impl::FillRunConfigs).
extern const char* const kJobColumns;
StatusOr<JobRecord> ReadJobRow(const Stmt& stmt);
// Every row a statement selecting kJobColumns yields, as records.
StatusOr<std::vector<JobRecord>> CollectJobs(Stmt& stmt);

// The artifact columns that ReadArtifactRow expects (from `offset` on), in order.
extern const char* const kArtifactColumns;
ArtifactRecord ReadArtifactRow(const Stmt& stmt, int offset = 0);

// Writes the mutable fields (see Store::UpdateJobs) of `job` and one event.
// NotFound when no such job. REQUIRES: a transaction is open.
Status WriteJobUpdate(Db& db, const JobRecord& job, const std::string& event, int64_t now_ms);
Status InsertEvent(Db& db, const std::string& job, const std::string& what, int64_t now_ms);

// A newly stored adapter of `job` trained on `scene`: it becomes the scene's
// candidate on its base, and its champion when the scene has none there yet.
// REQUIRES: a transaction is open.
Status SetAliasesOfNewAdapter(Db& db, int64_t artifact, const std::string& job,
                              const std::string& scene, const std::string& base_sha256,
                              int64_t now_ms);
// What Check reports about aliases: each must name an adapter of a succeeded
// job trained on its scene, on its base.
StatusOr<std::vector<std::string>> AliasProblems(Db& db);

}  // namespace fleetcal::storage
