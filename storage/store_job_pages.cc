// Pages of a run's jobs and their counts by kind and state: what the run page,
// `fleetcal status RUN` and /metrics read of a run with 200,000 jobs, without
// reading (or parsing) every row.
#include <algorithm>

#include "storage/store_impl.h"

namespace fleetcal::storage {

namespace {

// kJobColumns with the spec replaced by an empty object literal.
std::string JobColumnsWithoutSpec() {
  std::string cols = kJobColumns;
  const std::string spec = ", spec,";
  const size_t at = cols.find(spec);
  if (at != std::string::npos) cols.replace(at, spec.size(), ", '{}',");
  return cols;
}

}  // namespace

bool JobFilter::Matches(const JobRecord& job) const {
  if (!states.empty() && std::find(states.begin(), states.end(), job.state) == states.end()) {
    return false;
  }
  return scene.empty() || std::find(job.scenes.begin(), job.scenes.end(), scene) != job.scenes.end();
}

std::optional<int64_t> JobFilter::CountMatching(const std::array<int64_t, 6>& by_state) const {
  if (!scene.empty()) return std::nullopt;
  int64_t n = 0;
  for (size_t i = 0; i < by_state.size(); ++i) {
    if (states.empty() || std::find(states.begin(), states.end(), static_cast<JobState>(i)) != states.end()) {
      n += by_state[i];
    }
  }
  return n;
}

StatusOr<std::vector<JobRecord>> Store::ListJobPage(const std::string& run, const JobFilter& filter,
                                                    int64_t offset, int64_t limit) {
  std::string sql = "SELECT " + JobColumnsWithoutSpec() + " FROM jobs WHERE run = ?";
  if (!filter.states.empty()) {
    sql += " AND state IN (";
    for (size_t i = 0; i < filter.states.size(); ++i) sql += i ? ", ?" : "?";
    sql += ")";
  }
  if (!filter.scene.empty()) {
    // instr on the stored JSON text skips most rows cheaply; json_each then
    // matches the scene exactly (a scene id may be a substring of another).
    sql += " AND instr(scenes, ?) > 0"
           " AND EXISTS (SELECT 1 FROM json_each(jobs.scenes) WHERE json_each.value = ?)";
  }
  sql += " ORDER BY seq LIMIT ? OFFSET ?";
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(sql));
  int i = 1;
  stmt.Bind(i++, run);
  for (JobState s : filter.states) stmt.Bind(i++, JobStateName(s));
  if (!filter.scene.empty()) {
    stmt.Bind(i++, JsonText(nlohmann::json(filter.scene)));
    stmt.Bind(i++, filter.scene);
  }
  stmt.Bind(i++, limit < 0 ? int64_t{-1} : limit);
  stmt.Bind(i++, std::max<int64_t>(offset, 0));
  return CollectJobs(stmt);
}

StatusOr<std::map<std::pair<std::string, JobState>, int64_t>> Store::CountJobsByKind(
    const std::string& run) {
  ASSIGN_OR_RETURN(Stmt stmt, impl_->db.Prepare(
      "SELECT kind, state, COUNT(*) FROM jobs WHERE run = ? GROUP BY kind, state"));
  stmt.Bind(1, run);
  std::map<std::pair<std::string, JobState>, int64_t> counts;
  while (true) {
    ASSIGN_OR_RETURN(bool row, stmt.Step());
    if (!row) break;
    ASSIGN_OR_RETURN(JobState state, ParseJobState(stmt.Text(1)));
    counts[{stmt.Text(0), state}] = stmt.Int(2);
  }
  return counts;
}

}  // namespace fleetcal::storage
