// Client requests: SUBMIT, LOGS, PULL, CANCEL, RETRY (PROMOTE and ADAPTERS:
// scheduler_adapters.cc; STATUS: scheduler_status.cc). Each is answered with
// a message of the same type or ERROR {code, message}.
#include <fcntl.h>
#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <map>

#include <spdlog/spdlog.h>

#include "common/ids.h"
#include "common/sha256.h"
#include "common/worker_cancel_message.h"
#include "scheduler/run_graph.h"
#include "scheduler/scheduler_impl.h"
#include "scheduler/submit_parts.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Message;
using protocol::Type;
using storage::JobRecord;
using storage::JobState;

const char* ErrorCodeFor(const Status& st) {
  switch (st.code()) {
    case StatusCode::kNotFound: return "not_found";
    case StatusCode::kInvalidArgument: return "bad_request";
    case StatusCode::kFailedPrecondition: return "failed_precondition";
    default: return "internal";
  }
}

json ArtifactJson(const storage::ArtifactRecord& a) {
  return {{"id", a.id},         {"job", a.job},       {"attempt", a.attempt},
          {"kind", a.kind},     {"name", a.name},     {"sha256", a.sha256},
          {"bytes", a.bytes},   {"created", a.created_ms}};
}

namespace {

// Reads [offset, offset + len) of a file without loading the whole blob.
StatusOr<std::string> ReadRange(const std::string& path, int64_t offset, int64_t len) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError("cannot open " + path);
  std::string out(static_cast<size_t>(len), '\0');
  int64_t got = 0;
  while (got < len) {
    ssize_t n = ::pread(fd, out.data() + got, static_cast<size_t>(len - got), offset + got);
    if (n < 0) {
      ::close(fd);
      return IoError("cannot read " + path);
    }
    if (n == 0) break;
    got += n;
  }
  ::close(fd);
  out.resize(static_cast<size_t>(got));
  return out;
}

// The run id of an idempotent SUBMIT: "run-" and 24 hex digits of the key's
// SHA-256 (96 bits; a collision between two keys shows as a mismatch in
// RepeatedSubmitReply, never as the other run).
StatusOr<std::string> RunIdForSubmitKey(const json& key) {
  if (!key.is_string()) return InvalidArgument("submit: idempotency_key must be a string");
  const std::string k = key.get<std::string>();
  if (k.size() < 8 || k.size() > 128) {
    return InvalidArgument("submit: idempotency_key must be 8 to 128 characters");
  }
  for (char c : k) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.' &&
        c != ':') {
      return InvalidArgument("submit: idempotency_key may hold only letters, digits and - _ . :");
    }
  }
  return "run-" + Sha256Hex("fleetcal submit key\n" + k).substr(0, 24);
}

// Whether two job lists are the same graph (ids, kinds, scenes, specs as
// stored: without the run's config, which the caller compares once);
// max_attempts is left out: RETRY raises it.
bool SameJobs(const std::vector<JobRecord>& a, const std::vector<JobRecord>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].id != b[i].id || a[i].kind != b[i].kind || a[i].scenes != b[i].scenes ||
        a[i].priority != b[i].priority || a[i].depends_on != b[i].depends_on ||
        a[i].spec_has_run_config != b[i].spec_has_run_config || a[i].spec != b[i].spec) {
      return false;
    }
  }
  return true;
}

// From this many jobs on, a SUBMIT hands the memory its graph took back to
// the system (malloc_trim walks the whole heap: not worth it for small runs).
constexpr size_t kLargeRunJobs = 10'000;

// A SUBMIT's reply: the run, its job count, and its job ids while they fit
// a reply well under the body limit (a run of 200,000 jobs would not).
constexpr size_t kMaxReplyJobIds = 10'000;
json SubmitReply(const std::string& run_id, const std::vector<JobRecord>& jobs) {
  json reply = {{"run", run_id}, {"jobs_total", jobs.size()}};
  if (jobs.size() <= kMaxReplyJobIds) {
    json ids = json::array();
    for (const auto& j : jobs) ids.push_back(j.id);
    reply["jobs"] = std::move(ids);
  }
  return reply;
}

// A stored run's jobs in the order the SUBMIT made them, their specs as
// stored (no copy of the run's config per job).
StatusOr<std::vector<JobRecord>> StoredJobsInOrder(storage::Store& store, const std::string& run) {
  ASSIGN_OR_RETURN(auto stored, store.ListJobs(run, storage::RunConfigInSpec::kLeftOut));
  std::sort(stored.begin(), stored.end(),
            [](const JobRecord& a, const JobRecord& b) { return a.seq < b.seq; });
  return stored;
}

// The reply to a SUBMIT whose idempotency key names the stored run
// `existing`: that run again, or bad_request when the request differs.
StatusOr<json> RepeatedSubmitReply(storage::Store& store, const RunGraph& graph,
                                   const storage::RunRecord& existing) {
  ASSIGN_OR_RETURN(auto stored, StoredJobsInOrder(store, existing.id));
  if (existing.tag != graph.run.tag || existing.config != graph.run.config ||
      !SameJobs(stored, graph.jobs)) {
    return InvalidArgument("submit: this idempotency_key was already used for run " +
                           existing.id + " with a different request; use a new key for a new run");
  }
  json reply = SubmitReply(existing.id, stored);
  reply["repeated"] = true;
  return reply;
}

}  // namespace

void Scheduler::Impl::HandleSubmit(const Message& m) {
  // Idempotency: a client resending a SUBMIT whose reply was slow or lost
  // sends the same key, and the run id is a function of that key. The runs
  // table's primary key is then the durable key -> run map: a repeat finds its
  // run stored (before or after a restart) and queues nothing.
  std::string run_id;
  if (m.body.contains("idempotency_key")) {
    auto id = RunIdForSubmitKey(m.body["idempotency_key"]);
    if (!id.ok()) return ReplyError(m, "bad_request", id.status().message());
    run_id = *id;
  } else if (IsSubmitPart(m.body)) {
    return ReplyError(m, "bad_request", "submit: a request in parts needs an idempotency_key");
  } else {
    run_id = NewId("run");
  }
  if (IsSubmitPart(m.body)) return HandleSubmitPart(m, run_id);
  QueueSubmittedRun(m, m.body, run_id);
}

void Scheduler::Impl::HandleSubmitPart(const Message& m, const std::string& run_id) {
  const int64_t index = m.body["part"].get<int64_t>();
  if (index > 0 && !submit_parts.Holds(run_id)) {
    // A resent last part whose reply was lost: the run is queued already.
    auto existing = store->GetRun(run_id);
    if (existing.ok()) {
      auto stored = store->ListJobPage(run_id, {}, 0, -1);  // in order, no specs
      if (!stored.ok()) return ReplyError(m, ErrorCodeFor(stored.status()), stored.status().message());
      json reply = SubmitReply(run_id, *stored);
      reply["repeated"] = true;
      return Reply(m, protocol::Make(Type::kSubmit, reply));
    }
  }
  if (index == 0) {
    // A bad config or a duplicate scene in the first part refuses the run
    // before the rest of the list is uploaded.
    auto first = BuildRunGraph(m.body, run_id, clock->NowMs(), options.max_attempts);
    if (!first.ok()) {
      submit_parts.Drop(run_id);
      return ReplyError(m, "bad_request", first.status().message());
    }
  }
  auto outcome = submit_parts.Add(run_id, m.body, clock->NowMs());
  if (!outcome.ok()) {
    return ReplyError(m, ErrorCodeFor(outcome.status()), outcome.status().message());
  }
  if (!outcome->complete) {
    return Reply(m, protocol::Make(Type::kSubmit, {{"run", run_id},
                                                   {"part", index},
                                                   {"received", outcome->received}}));
  }
  spdlog::info("scheduler: run {}: all {} segments of a SUBMIT in {} parts arrived", run_id,
               outcome->received, m.body["parts"].get<int64_t>());
  QueueSubmittedRun(m, std::move(outcome->body), run_id);
}

void Scheduler::Impl::QueueSubmittedRun(const Message& m, json body, const std::string& run_id) {
  auto built = BuildRunGraph(body, run_id, clock->NowMs(), options.max_attempts);
  if (!built.ok()) return ReplyError(m, "bad_request", built.status().message());
  const bool keyed = body.contains("idempotency_key");
  body = json();  // the segment list: the graph holds what is needed of it
  auto graph = std::make_unique<RunGraph>(std::move(built).value());
  if (keyed) {
    auto existing = store->GetRun(run_id);
    if (existing.ok()) {
      auto reply = RepeatedSubmitReply(*store, *graph, *existing);
      if (!reply.ok()) return ReplyError(m, ErrorCodeFor(reply.status()), reply.status().message());
      spdlog::info("scheduler: repeated SUBMIT of run {}: nothing queued", run_id);
      return Reply(m, protocol::Make(Type::kSubmit, *reply));
    }
    if (existing.status().code() != StatusCode::kNotFound) {
      return ReplyError(m, ErrorCodeFor(existing.status()), "submit: " + existing.status().message());
    }
  }
  Status st = store->CreateRun(graph->run, graph->scenes, graph->jobs);
  if (!st.ok()) {
    spdlog::error("scheduler: submit: {}", st.ToString());
    return ReplyError(m, ErrorCodeFor(st), "submit: " + st.message());
  }
  // The store numbers jobs (seq); the table keeps its own FIFO order, the same.
  table.AddJobs(graph->jobs);
  spdlog::info("scheduler: run {} submitted: {} scenes, {} jobs, tag '{}'", run_id,
               graph->scenes.size(), graph->jobs.size(), graph->run.tag);
  // At once, not after the iteration's writes: CreateRun has made the run and
  // its jobs durable already, and while the store refuses transition writes
  // (an outage the loop waits out) a held reply would time the client out
  // on a run that exists.
  Message reply = protocol::Make(Type::kSubmit, SubmitReply(run_id, graph->jobs));
  reply.identity = m.identity;
  // Before the reply: a large run's graph holds a spec per job (a few
  // hundred megabytes for 200,000 jobs). Freed and handed back to the
  // system here, it is not the scheduler's resident size once the client
  // sees its run; freed after, it would be for the seconds that takes.
  const bool large = graph->jobs.size() >= kLargeRunJobs;
  graph.reset();
  if (large) malloc_trim(0);
  SendNow(reply);
}

void Scheduler::Impl::HandleLogs(const Message& m) {
  const std::string job = m.body["job"].get<std::string>();
  if (!table.Has(job)) {
    auto rec = store->GetJob(job);
    if (!rec.ok()) return ReplyError(m, ErrorCodeFor(rec.status()), rec.status().message());
  }
  auto lines = store->GetLogs(job, static_cast<int>(m.body.value("attempt", -1)),
                              m.body.value("after", static_cast<int64_t>(0)));
  if (!lines.ok()) return ReplyError(m, ErrorCodeFor(lines.status()), lines.status().message());
  json out = json::array();
  for (const auto& l : *lines) {
    out.push_back({{"attempt", l.attempt}, {"seq", l.seq}, {"line", l.line}});
  }
  const JobRecord* rec = table.Find(job);
  json reply = {{"job", job}, {"lines", out}};
  if (rec) reply["state"] = storage::JobStateName(rec->state);
  Reply(m, protocol::Make(Type::kLogs, reply));
}

void Scheduler::Impl::HandlePull(const Message& m) {
  storage::ArtifactRecord art;
  if (m.body.contains("artifact")) {
    auto a = store->GetArtifact(m.body["artifact"].get<int64_t>());
    if (!a.ok()) return ReplyError(m, ErrorCodeFor(a.status()), a.status().message());
    art = *a;
  } else if (m.body.contains("job")) {
    // Without an artifact id: the list of a job's artifacts, no bytes.
    auto list = store->ListArtifacts(m.body["job"].get<std::string>());
    if (!list.ok()) return ReplyError(m, ErrorCodeFor(list.status()), list.status().message());
    json arts = json::array();
    for (const auto& a : *list) arts.push_back(ArtifactJson(a));
    return Reply(m, protocol::Make(Type::kPull, {{"artifacts", arts}}));
  } else {
    auto a = SceneAdapter(m.body);
    if (!a.ok()) return ReplyError(m, ErrorCodeFor(a.status()), a.status().message());
    art = *a;
  }
  // One chunk per request: the client asks for the next offset, so at most one
  // chunk per puller is ever queued (request-driven flow control).
  const int64_t offset = m.body.value("offset", static_cast<int64_t>(0));
  if (offset > art.bytes) return ReplyError(m, "bad_request", "offset past the end");
  const int64_t len = std::min<int64_t>(art.bytes - offset, protocol::kPullChunkBytes);
  if (!pull_budget.Take(m.identity, clock->NowMs(), static_cast<double>(len))) {
    ++rate_limited;
    return ReplyError(m, "rate_limited", "too many artifact bytes asked for by this client; slow down");
  }
  auto bytes = ReadRange(store->BlobPath(art.sha256), offset, len);
  if (!bytes.ok() || static_cast<int64_t>(bytes->size()) != len) {
    return ReplyError(m, "data_loss", "artifact " + std::to_string(art.id) + " bytes missing");
  }
  Reply(m, protocol::Make(Type::kPull,
                          {{"artifact", ArtifactJson(art)}, {"offset", offset},
                           {"done", offset + len == art.bytes}},
                          {std::move(*bytes)}));
}

void Scheduler::Impl::HandleCancel(const Message& m) {
  const std::string id = m.body["id"].get<std::string>();
  std::vector<std::pair<std::string, std::string>> tell;
  auto n = table.Cancel(id, &tell);
  if (!n.ok()) {
    // A finished run or job that is not in memory has nothing left to cancel.
    if (store->GetRun(id).ok() || store->GetJob(id).ok()) {
      return Reply(m, protocol::Make(Type::kCancel, {{"id", id}, {"cancelled", 0}}));
    }
    return ReplyError(m, ErrorCodeFor(n.status()), n.status().message());
  }
  for (const auto& [worker, job] : tell) {
    Message c = protocol::WorkerCancelMessage{job}.Encode();
    c.identity = worker;
    Send(std::move(c));
  }
  spdlog::info("scheduler: cancel {}: {} jobs", id, *n);
  Reply(m, protocol::Make(Type::kCancel, {{"id", id}, {"cancelled", *n}}));
}

Status Scheduler::Impl::AdoptRun(const std::string& run) {
  ASSIGN_OR_RETURN(auto jobs, store->ListJobPage(run, {}, 0, -1));  // no specs: see Recover
  std::vector<JobRecord> missing;
  for (const auto& j : jobs) {
    if (!table.Has(j.id)) missing.push_back(j);
  }
  table.AddJobs(missing);
  return Status::Ok();
}

void Scheduler::Impl::HandleRetry(const Message& m) {
  const std::string id = m.body["id"].get<std::string>();
  std::string run;
  if (auto r = store->GetRun(id); r.ok()) {
    run = id;
  } else if (auto j = store->GetJob(id); j.ok()) {
    run = j->run;
  } else {
    return ReplyError(m, "not_found", "no run or job '" + id + "'");
  }
  if (Status st = AdoptRun(run); !st.ok()) return ReplyError(m, ErrorCodeFor(st), st.message());
  auto n = table.Retry(id);
  if (!n.ok()) return ReplyError(m, ErrorCodeFor(n.status()), n.status().message());
  if (*n > 0) {
    Status st = store->SetRunStatus(run, "active");
    if (!st.ok()) spdlog::warn("scheduler: run {} status: {}", run, st.ToString());
  }
  spdlog::info("scheduler: retry {}: {} jobs", id, *n);
  Reply(m, protocol::Make(Type::kRetry, {{"id", id}, {"retried", *n}}));
}

}  // namespace fleetcal::scheduler
