// Store: the champion and candidate aliases of each scene on each base model,
// the adapter history of a scene, and promotion.
#include <algorithm>
#include <set>

#include "storage/store.h"
#include "storage/store_impl.h"

namespace fleetcal::storage {
namespace {

std::string ShortSha(const std::string& sha) {
  return sha.empty() ? "(unknown)" : sha.substr(0, 12);
}

// Points `alias` of (scene, base) at `artifact`, and the adapter's scene row
// at what promoted it when the alias is the champion.
Status WriteAlias(Db& db, const std::string& scene, const std::string& base,
                  const std::string& alias, int64_t artifact, const std::string& by,
                  int64_t now_ms) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
      "INSERT INTO aliases (scene, base_sha256, alias, artifact, set_ms) VALUES (?, ?, ?, ?, ?) "
      "ON CONFLICT (scene, base_sha256, alias) DO UPDATE SET artifact = excluded.artifact, "
      "set_ms = excluded.set_ms"));
  RETURN_IF_ERROR(stmt.Bind(1, scene).Bind(2, base).Bind(3, alias).Bind(4, artifact)
                      .Bind(5, now_ms).Run());
  if (alias != kChampion) return Status::Ok();
  ASSIGN_OR_RETURN(Stmt promoted, db.Prepare(
      "UPDATE adapter_scenes SET promoted_ms = ?, promoted_by = ? WHERE artifact = ? AND scene = ?"));
  return promoted.Bind(1, now_ms).Bind(2, by).Bind(3, artifact).Bind(4, scene).Run();
}

// The artifact `alias` of (scene, base) names; 0 when none.
StatusOr<int64_t> CurrentAlias(Db& db, const std::string& scene, const std::string& base,
                               const std::string& alias) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
      "SELECT artifact FROM aliases WHERE scene = ? AND base_sha256 = ? AND alias = ?"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, scene).Bind(2, base).Bind(3, alias).Step());
  return row ? stmt.Int(0) : int64_t{0};
}

std::string AliasEvent(const std::string& alias, const std::string& scene,
                       const std::string& base, int64_t artifact, int64_t previous,
                       const std::string& by) {
  return alias + " of scene " + scene + " on base " + ShortSha(base) + ": artifact " +
         std::to_string(artifact) +
         (previous ? " (was " + std::to_string(previous) + ")" : std::string(" (first)")) +
         ", by " + by;
}

// What a promotion needs of its artifact.
struct PromotedAdapter {
  std::string job;
  std::string base_sha256;
};

// Refuses anything but an adapter of a succeeded job trained on `scene`.
StatusOr<PromotedAdapter> CheckPromotable(Db& db, const Promotion& p) {
  const std::string what = "artifact " + std::to_string(p.artifact);
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
      "SELECT a.kind, a.job, a.base_sha256, j.state, "
      "(SELECT 1 FROM adapter_scenes s WHERE s.artifact = a.id AND s.scene = ?2) "
      "FROM artifacts a JOIN jobs j ON j.id = a.job WHERE a.id = ?1"));
  ASSIGN_OR_RETURN(bool row, stmt.Bind(1, p.artifact).Bind(2, p.scene).Step());
  if (!row) return NotFound(what + " does not exist");
  if (stmt.Text(0) != "adapter") {
    return InvalidArgument(what + " is a " + stmt.Text(0) + ", not an adapter");
  }
  if (stmt.Text(3) != JobStateName(JobState::kSucceeded)) {
    return FailedPrecondition(what + " is of job " + stmt.Text(1) + ", which is " +
                              stmt.Text(3) + ", not succeeded");
  }
  if (stmt.IsNull(4)) {
    return InvalidArgument(what + " (job " + stmt.Text(1) + ") was not trained on scene " +
                           p.scene);
  }
  return PromotedAdapter{stmt.Text(1), stmt.Text(2)};
}

}  // namespace

Status SetAliasesOfNewAdapter(Db& db, int64_t artifact, const std::string& job,
                              const std::string& scene, const std::string& base_sha256,
                              int64_t now_ms) {
  const std::string by = "result of job " + job;
  ASSIGN_OR_RETURN(int64_t candidate, CurrentAlias(db, scene, base_sha256, kCandidate));
  RETURN_IF_ERROR(WriteAlias(db, scene, base_sha256, kCandidate, artifact, by, now_ms));
  RETURN_IF_ERROR(InsertEvent(db, job, AliasEvent(kCandidate, scene, base_sha256, artifact,
                                                  candidate, by), now_ms));
  ASSIGN_OR_RETURN(int64_t champion, CurrentAlias(db, scene, base_sha256, kChampion));
  if (champion != 0) return Status::Ok();
  // A scene's first adapter on a base: nothing approved exists that it could
  // regress from, so it serves until a gated promotion replaces it.
  const std::string first = "first adapter of the scene on this base (" + by + ")";
  RETURN_IF_ERROR(WriteAlias(db, scene, base_sha256, kChampion, artifact, first, now_ms));
  return InsertEvent(db, job, AliasEvent(kChampion, scene, base_sha256, artifact, 0, first),
                     now_ms);
}

StatusOr<std::vector<std::string>> AliasProblems(Db& db) {
  ASSIGN_OR_RETURN(Stmt stmt, db.Prepare(
      "SELECT al.scene, al.base_sha256, al.alias, al.artifact, a.kind, a.base_sha256, j.state, "
      "(SELECT 1 FROM adapter_scenes s WHERE s.artifact = al.artifact AND s.scene = al.scene) "
      "FROM aliases al LEFT JOIN artifacts a ON a.id = al.artifact "
      "LEFT JOIN jobs j ON j.id = a.job ORDER BY al.scene, al.base_sha256, al.alias"));
  std::vector<std::string> problems;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) return problems;
    const std::string what = stmt.Text(2) + " of scene " + stmt.Text(0) + " on base " +
                             ShortSha(stmt.Text(1)) + " (artifact " +
                             std::to_string(stmt.Int(3)) + ")";
    if (stmt.IsNull(4)) {
      problems.push_back(what + " names no stored artifact");
    } else if (stmt.Text(4) != "adapter") {
      problems.push_back(what + " names a " + stmt.Text(4) + ", not an adapter");
    } else if (stmt.Text(5) != stmt.Text(1)) {
      problems.push_back(what + " names an adapter of base " + ShortSha(stmt.Text(5)));
    } else if (stmt.Text(6) != JobStateName(JobState::kSucceeded)) {
      problems.push_back(what + " names an adapter of a job that is " + stmt.Text(6));
    } else if (stmt.IsNull(7)) {
      problems.push_back(what + " names an adapter not trained on that scene");
    }
  }
}

StatusOr<ArtifactRecord> Store::AliasedAdapter(const std::string& scene, const std::string& alias,
                                               const std::string& base_sha256) {
  if (alias != kChampion && alias != kCandidate) {
    return InvalidArgument("alias '" + alias + "' is neither champion nor candidate");
  }
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      std::string("SELECT al.base_sha256, ") +
      "a.id, a.job, a.attempt, a.kind, a.name, a.sha256, a.bytes, a.created_ms "
      "FROM aliases al JOIN artifacts a ON a.id = al.artifact "
      "WHERE al.scene = ?1 AND al.alias = ?2 AND (?3 = '*' OR al.base_sha256 = ?3) "
      "ORDER BY al.base_sha256"));
  stmt.Bind(1, scene).Bind(2, alias).Bind(3, base_sha256);
  std::vector<std::string> bases;
  ArtifactRecord found;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) break;
    bases.push_back(ShortSha(stmt.Text(0)));
    found = ReadArtifactRow(stmt, 1);
  }
  const std::string on = base_sha256 == "*" ? "" : " on base " + ShortSha(base_sha256);
  if (bases.empty()) return NotFound("scene " + scene + " has no " + alias + " adapter" + on);
  if (bases.size() > 1) {
    std::string list;
    for (const auto& b : bases) list += (list.empty() ? "" : ", ") + b;
    return InvalidArgument("scene " + scene + " has a " + alias + " on " +
                           std::to_string(bases.size()) + " base models (" + list +
                           "): name the base model's SHA-256");
  }
  return found;
}

StatusOr<std::vector<AdapterRecord>> Store::ListAdapters(const std::string& scene) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT a.id, a.job, j.run, a.base_sha256, a.config_sha256, a.sha256, a.bytes, "
      "a.created_ms, s.promoted_ms, s.promoted_by, "
      "(SELECT group_concat(al.alias) FROM aliases al "
      " WHERE al.scene = s.scene AND al.artifact = a.id AND al.base_sha256 = a.base_sha256) "
      "FROM adapter_scenes s JOIN artifacts a ON a.id = s.artifact JOIN jobs j ON j.id = a.job "
      "WHERE s.scene = ? AND a.kind = 'adapter' AND j.state = 'succeeded' "
      "ORDER BY a.created_ms DESC, a.id DESC"));
  stmt.Bind(1, scene);
  std::vector<AdapterRecord> out;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) break;
    AdapterRecord r;
    r.artifact = stmt.Int(0);
    r.job = stmt.Text(1);
    r.run = stmt.Text(2);
    r.scene = scene;
    r.base_sha256 = stmt.Text(3);
    r.config_sha256 = stmt.Text(4);
    r.sha256 = stmt.Text(5);
    r.bytes = stmt.Int(6);
    r.created_ms = stmt.Int(7);
    r.promoted_ms = stmt.Int(8);
    r.promoted_by = stmt.Text(9);
    // Champion first, then candidate, whatever order SQLite concatenated them in.
    const std::string aliases = stmt.IsNull(10) ? "" : stmt.Text(10);
    for (const char* alias : {kChampion, kCandidate}) {
      if (aliases.find(alias) != std::string::npos) r.aliases.push_back(alias);
    }
    out.push_back(std::move(r));
  }
  if (out.empty()) return NotFound("scene " + scene + " has no adapter of a succeeded job");
  return out;
}

Status Store::Promote(const std::vector<Promotion>& promotions, const std::string& by) {
  RETURN_IF_ERROR(impl_->CheckWritable());
  if (promotions.empty()) return InvalidArgument("promote: no promotions given");
  if (by.empty()) return InvalidArgument("promote: say what promotes (by is empty)");
  std::set<std::string> scenes;
  for (const Promotion& p : promotions) {
    if (p.scene.empty()) return InvalidArgument("promote: a promotion has an empty scene");
    if (!scenes.insert(p.scene).second) {
      return InvalidArgument("promote: scene " + p.scene + " is promoted twice");
    }
  }
  Db& db = impl_->db;
  const int64_t now = impl_->NowMs();
  // One transaction for the whole batch: a crash or a bad promotion part way
  // leaves every scene's champion as it was.
  Transaction txn(&db);
  RETURN_IF_ERROR(txn.Begin());
  bool first = true;
  for (const Promotion& p : promotions) {
    ASSIGN_OR_RETURN(PromotedAdapter adapter, CheckPromotable(db, p));
    ASSIGN_OR_RETURN(int64_t champion, CurrentAlias(db, p.scene, adapter.base_sha256, kChampion));
    if (champion == p.artifact) continue;
    RETURN_IF_ERROR(WriteAlias(db, p.scene, adapter.base_sha256, kChampion, p.artifact, by, now));
    RETURN_IF_ERROR(InsertEvent(db, adapter.job,
                                AliasEvent(kChampion, p.scene, adapter.base_sha256, p.artifact,
                                           champion, by),
                                now));
    if (first) RETURN_IF_ERROR(impl_->Fault(kFaultPromoteFirstWritten));
    first = false;
  }
  RETURN_IF_ERROR(impl_->Fault(kFaultPromoteWritten));
  return txn.Commit();
}

}  // namespace fleetcal::storage
