// Store: results (the blob-then-row commit), artifacts, metrics, events, logs
// and Check. Opening, runs, scenes and jobs are in store.cc.
#include <map>
#include <set>

#include "common/sha256.h"
#include "storage/adapter_lineage.h"
#include "storage/store.h"
#include "storage/store_impl.h"

namespace fleetcal::storage {
namespace {

// The stored job must be running this very attempt; anything else is a
// stale or duplicate result (DESIGN.md: "acknowledged and dropped").
Status CheckCurrentAttempt(Db& db, const JobRecord& job) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("SELECT state, attempt FROM jobs WHERE id = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, job.id).Step());
  if (!row) return NotFound("result for job " + job.id + ", which does not exist");
  std::string state = stmt.Text(0);
  int64_t attempt = stmt.Int(1);
  if (state != JobStateName(JobState::kRunning) || attempt != job.attempt) {
    return FailedPrecondition("stale result for job " + job.id + " attempt " +
                              std::to_string(job.attempt) + ": the job is " + state +
                              " at attempt " + std::to_string(attempt) + "; nothing stored");
  }
  return Status::Ok();
}

StatusOr<std::vector<ArtifactRecord>> CollectArtifacts(Stmt& stmt) {
  std::vector<ArtifactRecord> out;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) return out;
    out.push_back(ReadArtifactRow(stmt));
  }
}

StatusOr<std::vector<MetricRecord>> CollectMetrics(Stmt& stmt) {
  std::vector<MetricRecord> out;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) return out;
    MetricRecord m;
    m.run = stmt.Text(0);
    m.job = stmt.Text(1);
    m.scene = stmt.Text(2);
    m.variant = stmt.Text(3);
    m.name = stmt.Text(4);
    m.value = stmt.Double(5);
    out.push_back(std::move(m));
  }
}

}  // namespace

const char* const kArtifactColumns = "id, job, attempt, kind, name, sha256, bytes, created_ms";

ArtifactRecord ReadArtifactRow(const Stmt& stmt, int offset) {
  ArtifactRecord a;
  a.id = stmt.Int(offset + 0);
  a.job = stmt.Text(offset + 1);
  a.attempt = static_cast<int>(stmt.Int(offset + 2));
  a.kind = stmt.Text(offset + 3);
  a.name = stmt.Text(offset + 4);
  a.sha256 = stmt.Text(offset + 5);
  a.bytes = stmt.Int(offset + 6);
  a.created_ms = stmt.Int(offset + 7);
  return a;
}

namespace {

// What step 1 learns of an artifact for its row.
struct DurableArtifact {
  int64_t bytes = 0;
  AdapterLineage lineage;  // adapters only
};

// Step 1 of a result: every artifact's bytes durable and verified before any
// row exists. Fills `durable`; releases the bytes it has written.
Status MakeResultBlobsDurable(BlobStore& blobs, Store::ResultInput& r,
                              std::vector<DurableArtifact>* durable) {
  const JobRecord& job = r.job;
  for (ArtifactInput& a : r.artifacts) {
    if (a.kind.empty() || a.name.empty()) {
      return InvalidArgument("job " + job.id + ": an artifact has no kind or name");
    }
    bool spooled = a.bytes.empty() && !a.sha256.empty() && blobs.Size(a.sha256).ok();
    if (spooled) {  // uploaded earlier through PutBlobFile
      ASSIGN_OR_RETURN(int64_t size, blobs.Size(a.sha256));
      durable->push_back({size, {}});
    } else {
      std::string actual = Sha256Hex(a.bytes);
      if (!a.sha256.empty() && a.sha256 != actual) {
        return DataLoss("job " + job.id + " artifact " + a.name + ": bytes hash to " + actual +
                        ", the worker claimed " + a.sha256 + " (corrupt upload; nothing stored)");
      }
      a.sha256 = actual;
      RETURN_IF_ERROR(blobs.PutHashed(a.bytes, actual));
      durable->push_back({static_cast<int64_t>(a.bytes.size()), {}});
      std::string().swap(a.bytes);  // adapters are ~20 MB: don't hold them longer
    }
    if (a.kind == "adapter") durable->back().lineage = ReadAdapterLineage(blobs.PathFor(a.sha256));
  }
  return Status::Ok();
}


// Step 2, inside the batch's transaction: the rows of one result.
Status InsertResultRows(Db& db, const Store::ResultInput& r,
                        const std::vector<DurableArtifact>& durable, int64_t now) {
  const JobRecord& job = r.job;
  RETURN_IF_ERROR(CheckCurrentAttempt(db, job));
  for (size_t i = 0; i < r.artifacts.size(); ++i) {
    const ArtifactInput& a = r.artifacts[i];
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
        "INSERT INTO artifacts (job, attempt, kind, name, sha256, bytes, created_ms, "
        "base_sha256, config_sha256) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"));
    const AdapterLineage& lineage = durable[i].lineage;
    RETURN_IF_ERROR(stmt.Bind(1, job.id)
                        .Bind(2, job.attempt)
                        .Bind(3, a.kind)
                        .Bind(4, a.name)
                        .Bind(5, a.sha256)
                        .Bind(6, durable[i].bytes)
                        .Bind(7, now)
                        .Bind(8, lineage.base_sha256)
                        .Bind(9, lineage.config_sha256)
                        .Run());
    int64_t artifact_id = db.LastInsertRowid();
    std::vector<std::string> scenes = a.scenes;
    if (scenes.empty() && a.kind == "adapter") scenes = job.scenes;
    for (const std::string& scene : scenes) {
      ASSIGN_OR_RETURN(Stmt st, db.Prepare(
          "INSERT OR IGNORE INTO adapter_scenes (artifact, scene) VALUES (?, ?)"));
      RETURN_IF_ERROR(st.Bind(1, artifact_id).Bind(2, scene).Run());
      if (a.kind == "adapter") {
        RETURN_IF_ERROR(
            SetAliasesOfNewAdapter(db, artifact_id, job.id, scene, lineage.base_sha256, now));
      }
    }
  }
  for (const MetricRecord& m : r.metrics) {
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
        "INSERT INTO metrics (run, job, scene, variant, name, value) VALUES (?, ?, ?, ?, ?, ?)"));
    RETURN_IF_ERROR(stmt.Bind(1, m.run.empty() ? job.run : m.run)
                        .Bind(2, m.job.empty() ? job.id : m.job)
                        .Bind(3, m.scene)
                        .Bind(4, m.variant)
                        .Bind(5, m.name)
                        .Bind(6, m.value)
                        .Run());
  }
  return WriteJobUpdate(db, job,
                        std::string(JobStateName(job.state)) + " attempt " +
                            std::to_string(job.attempt) + " (" +
                            std::to_string(r.artifacts.size()) + " artifacts)",
                        now);
}

}  // namespace

Status Store::CommitResult(const JobRecord& job, std::vector<ArtifactInput> artifacts,
                           const std::vector<MetricRecord>& metrics) {
  std::vector<ResultInput> one(1);
  one[0].job = job;
  one[0].artifacts = std::move(artifacts);
  one[0].metrics = metrics;
  return CommitResults(std::move(one))[0];
}

std::vector<Status> Store::CommitResults(std::vector<ResultInput> results) {
  std::vector<Status> out(results.size());
  if (results.empty()) return out;
  Status writable = impl_->CheckWritable();
  if (!writable.ok()) return std::vector<Status>(results.size(), writable);
  Db& db = impl_->db;
  // 1. Blobs, per result. Checked before the blobs too, so a stale result
  // does not even write bytes.
  std::vector<std::vector<DurableArtifact>> durable(results.size());
  for (size_t i = 0; i < results.size(); ++i) {
    out[i] = CheckCurrentAttempt(db, results[i].job);
    if (out[i].ok()) out[i] = MakeResultBlobsDurable(impl_->blobs, results[i], &durable[i]);
  }
  // 2. One transaction for every row, one savepoint per result. A crash
  // before COMMIT leaves at most orphan blobs, which no row refers to.
  int64_t now = impl_->NowMs();
  Transaction txn(&db);
  Status st = txn.Begin();
  if (!st.ok()) return std::vector<Status>(results.size(), st);
  bool any = false;
  for (size_t i = 0; i < results.size(); ++i) {
    if (!out[i].ok()) continue;
    st = db.Exec("SAVEPOINT result");
    if (!st.ok()) return std::vector<Status>(results.size(), st);
    out[i] = InsertResultRows(db, results[i], durable[i], now);
    if (!out[i].ok()) {
      st = db.Exec("ROLLBACK TO result");
      if (!st.ok()) return std::vector<Status>(results.size(), st);
    } else {
      any = true;
    }
    st = db.Exec("RELEASE result");
    if (!st.ok()) return std::vector<Status>(results.size(), st);
  }
  if (!any) return out;  // nothing to commit: the transaction rolls back empty
  st = impl_->Fault(kFaultResultBlobsDurable);
  if (st.ok()) st = txn.Commit();
  if (!st.ok()) {
    for (auto& o : out) {
      if (o.ok()) o = st;
    }
  }
  return out;
}

// --- blobs and artifacts --------------------------------------------------------

StatusOr<std::string> Store::PutBlob(const std::string& bytes) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  return impl_->blobs.Put(bytes);
}

StatusOr<std::unique_ptr<BlobSpool>> Store::StartSpool() {
  RETURN_IF_ERROR(impl_->CheckWritable());
  return impl_->blobs.StartSpool();
}

Status Store::PutBlobFile(const std::string& file, const std::string& sha256) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  return impl_->blobs.PutFile(file, sha256);
}

StatusOr<std::string> Store::ReadBlob(const std::string& sha256) {
  return impl_->blobs.Read(sha256);
}

std::string Store::BlobPath(const std::string& sha256) const {
  return impl_->blobs.PathFor(sha256);
}

StatusOr<std::vector<ArtifactRecord>> Store::ListArtifacts(const std::string& job) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(std::string("SELECT ") + kArtifactColumns +
                                                " FROM artifacts WHERE job = ? ORDER BY id"));
  stmt.Bind(1, job);
  return CollectArtifacts(stmt);
}

StatusOr<ArtifactRecord> Store::GetArtifact(int64_t id) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(std::string("SELECT ") + kArtifactColumns +
                                                " FROM artifacts WHERE id = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, id).Step());
  if (!row) return NotFound("artifact " + std::to_string(id) + " does not exist");
  return ReadArtifactRow(stmt);
}

StatusOr<ArtifactRecord> Store::LatestAdapterForScene(const std::string& scene,
                                                      const std::string& run) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT a.id, a.job, a.attempt, a.kind, a.name, a.sha256, a.bytes, a.created_ms "
      "FROM adapter_scenes s JOIN artifacts a ON a.id = s.artifact JOIN jobs j ON j.id = a.job "
      "WHERE s.scene = ?1 AND a.kind = 'adapter' AND j.state = 'succeeded' "
      "AND (?2 = '' OR j.run = ?2) ORDER BY a.created_ms DESC, a.id DESC LIMIT 1"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, scene).Bind(2, run).Step());
  if (!row) {
    return NotFound("no adapter of a succeeded job for scene " + scene +
                    (run.empty() ? "" : " in run " + run));
  }
  return ReadArtifactRow(stmt);
}

StatusOr<int64_t> Store::ArtifactBytes() {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare("SELECT COALESCE(SUM(bytes), 0) FROM artifacts"));
  ASSIGN_OR_RETURN(bool row, stmt.Step());
  return row ? stmt.Int(0) : int64_t{0};
}

// --- metrics, events, logs -------------------------------------------------------

StatusOr<std::vector<MetricRecord>> Store::ListMetrics(const std::string& run) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT run, job, scene, variant, name, value FROM metrics WHERE run = ? ORDER BY rowid"));
  stmt.Bind(1, run);
  return CollectMetrics(stmt);
}

StatusOr<std::vector<MetricRecord>> Store::ListMetricsForScene(const std::string& scene) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT run, job, scene, variant, name, value FROM metrics WHERE scene = ? ORDER BY rowid"));
  stmt.Bind(1, scene);
  return CollectMetrics(stmt);
}

StatusOr<std::vector<EventRecord>> Store::ListEvents(const std::string& job) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT time_ms, job, what FROM events WHERE job = ? ORDER BY id"));
  stmt.Bind(1, job);
  std::vector<EventRecord> out;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) return out;
    out.push_back({stmt.Int(0), stmt.Text(1), stmt.Text(2)});
  }
}

Status Store::AppendLogs(const std::string& job, int attempt,
                         const std::vector<std::string>& lines) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  if (lines.empty()) return Status::Ok();
  Transaction txn(&impl_->db);
  RETURN_IF_ERROR(txn.Begin());
  for (const std::string& line : lines) {
    ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
        "INSERT INTO logs (job, attempt, line) VALUES (?, ?, ?)"));
    RETURN_IF_ERROR(stmt.Bind(1, job).Bind(2, attempt).Bind(3, line).Run());
  }
  return txn.Commit();
}

StatusOr<std::vector<LogLine>> Store::GetLogs(const std::string& job, int attempt,
                                              int64_t after_seq) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT job, attempt, seq, line FROM logs WHERE job = ?1 AND (?2 < 0 OR attempt = ?2) "
      "AND seq > ?3 ORDER BY seq"));
  stmt.Bind(1, job).Bind(2, attempt).Bind(3, after_seq);
  std::vector<LogLine> out;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) return out;
    out.push_back({stmt.Text(0), static_cast<int>(stmt.Int(1)), stmt.Int(2), stmt.Text(3)});
  }
}

// --- check -------------------------------------------------------------------------

StatusOr<CheckReport> Store::Check() {
  CheckReport report;
  Db& db = impl_->db;
  {
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("PRAGMA integrity_check"));
    std::string message;
    while (true) {
      ASSIGN_OR_RETURN(bool row, stmt.Step());
      if (!row) break;
      if (!message.empty()) message += "; ";
      message += stmt.Text(0);
    }
    report.integrity_ok = message == "ok";
    report.integrity_message = message;
  }
  {
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare("PRAGMA foreign_key_check"));
    while (true) {
      ASSIGN_OR_RETURN(bool row, stmt.Step());
      if (!row) break;
      report.problems.push_back("table " + stmt.Text(0) + " row " + std::to_string(stmt.Int(1)) +
                                " refers to a missing row of " + stmt.Text(2));
    }
  }
  {
    // Rows whose JSON columns do not parse would fail every read of their run.
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(std::string("SELECT ") + kJobColumns + " FROM jobs"));
    while (true) {
      ASSIGN_OR_RETURN(bool row, stmt.Step());
      if (!row) break;
      auto job = ReadJobRow(stmt);
      if (!job.ok()) report.problems.push_back(job.status().message());
    }
  }
  {
    ASSIGN_OR_RETURN(std::vector<std::string> alias_problems, AliasProblems(db));
    report.problems.insert(report.problems.end(), alias_problems.begin(), alias_problems.end());
  }
  std::map<std::string, Status> verified;  // each blob hashed once
  {
    ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(std::string("SELECT ") + kArtifactColumns +
                                           " FROM artifacts ORDER BY id"));
    while (true) {
      ASSIGN_OR_RETURN(bool row, stmt.Step());
      if (!row) break;
      ArtifactRecord a = ReadArtifactRow(stmt);
      auto it = verified.find(a.sha256);
      if (it == verified.end()) {
        it = verified.emplace(a.sha256, impl_->blobs.Verify(a.sha256, a.bytes)).first;
        ++report.blobs_checked;
      }
      if (!it->second.ok()) {
        report.problems.push_back("artifact " + std::to_string(a.id) + " (job " + a.job + ", " +
                                  a.name + "): " + it->second.message());
      }
    }
  }
  ASSIGN_OR_RETURN(std::vector<std::string> files, impl_->blobs.ListFiles());
  for (const std::string& file : files) {
    std::string name = file.substr(file.find_last_of('/') + 1);
    if (!verified.count(name)) ++report.orphan_blobs;
  }
  return report;
}

}  // namespace fleetcal::storage
