// The scheduler's side of results: RESULT messages, chunked uploads under
// credit (spooled to disk, at most max_active_uploads receiving at once, made
// durable by the SpoolFinisher), and the batched commit of complete results.
#include <spdlog/spdlog.h>

#include "common/sha256.h"
#include "scheduler/scheduler_impl.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Message;
using protocol::Type;

void Scheduler::Impl::HandleResult(Message& m) {
  const std::string job = m.body["job"].get<std::string>();
  const int attempt = m.body["attempt"].get<int>();
  json ack = {{"job", job}, {"attempt", attempt}};
  if (!table.IsCurrent(m.identity, job, attempt)) {
    // Stale (requeued, cancelled, another attempt) or a duplicate of a result
    // already stored: acknowledged so the worker stops resending, and dropped.
    const JobRecord* r = table.Find(job);
    spdlog::info("scheduler: stale result for {} attempt {} from {} dropped (job is {})", job,
                 attempt, m.identity, r ? storage::JobStateName(r->state) : "unknown");
    uploads.erase(job);
    return Reply(m, protocol::Make(Type::kAck, ack));
  }
  if (!m.body["ok"].get<bool>()) {
    uploads.erase(job);
    std::string error = m.body.value("error", "handler failed");
    bool retryable = m.body.value("retryable", false);
    spdlog::info("scheduler: job {} attempt {} failed on {}: {}", job, attempt, m.identity, error);
    table.ApplyFailed(job, error, retryable);
    return Reply(m, protocol::Make(Type::kAck, ack));
  }
  // A resent RESULT restarts its upload: the worker restarts it too.
  PendingResult p;
  p.worker = m.identity;
  p.job = job;
  p.attempt = attempt;
  p.body = m.body;
  p.last_activity_ms = clock->NowMs();
  size_t frame = 0;
  for (const auto& a : m.body.value("artifacts", json::array())) {
    IncomingArtifact in;
    in.input.kind = a["kind"].get<std::string>();
    in.input.name = a["name"].get<std::string>();
    in.input.sha256 = a["sha256"].get<std::string>();
    in.input.scenes = a.value("scenes", std::vector<std::string>{});
    in.expected_bytes = a["bytes"].get<int64_t>();
    in.chunked = !a.value("inline", true);
    if (!in.chunked) {
      in.input.bytes = std::move(m.frames[frame++]);
      in.complete = true;
    } else {
      auto spool = store->StartSpool();
      if (!spool.ok()) {
        spdlog::error("scheduler: cannot receive {} of {}: {}", in.input.name, job,
                      spool.status().ToString());
        uploads.erase(job);
        table.ApplyFailed(job, "the scheduler cannot receive " + in.input.name + ": " +
                                   spool.status().message(), true);
        return Reply(m, protocol::Make(Type::kAck, ack));
      }
      in.spool = std::move(*spool);
      in.complete = false;
    }
    p.artifacts.push_back(std::move(in));
  }
  auto& slot = uploads[job];
  slot = std::move(p);
  for (auto& a : slot.artifacts) {
    if (a.chunked && a.expected_bytes == 0) FinishSpool(slot, a);
  }
  if (slot.Complete()) {
    ready_to_commit.push_back(job);
  } else if (slot.Receiving()) {
    upload_queue.push_back(job);
    AdmitUploads();
  }
}

void Scheduler::Impl::AdmitUploads() {
  int active = 0;
  for (const auto& [job, p] : uploads) active += p.credited && p.Receiving();
  while (active < options.max_active_uploads && !upload_queue.empty()) {
    std::string job = std::move(upload_queue.front());
    upload_queue.pop_front();
    auto it = uploads.find(job);
    if (it == uploads.end() || it->second.credited || it->second.Complete()) continue;
    it->second.credited = true;
    it->second.last_activity_ms = clock->NowMs();
    GrantCredit(it->second);
    ++active;
  }
}

void Scheduler::Impl::FinishSpool(PendingResult& p, IncomingArtifact& a) {
  a.finishing = true;
  finisher->Submit({p.job, p.attempt, a.input.name, a.input.sha256, std::move(a.spool)});
}

void Scheduler::Impl::OnSpoolsFinished() {
  for (auto& d : finisher->TakeDone()) {
    auto it = uploads.find(d.job);
    if (it == uploads.end() || it->second.attempt != d.attempt) continue;  // dropped meanwhile
    PendingResult& p = it->second;
    for (auto& a : p.artifacts) {
      if (a.input.name != d.name || !a.finishing) continue;
      a.finishing = false;
      if (d.status.ok()) {
        a.complete = true;
        if (p.Complete()) ready_to_commit.push_back(d.job);
        break;
      }
      spdlog::warn("scheduler: artifact {} of {} attempt {}: {}", d.name, d.job, d.attempt,
                   d.status.ToString());
      // Corrupt in transit (DataLoss) or the disk failed: either way the job
      // runs again rather than storing bad or partial bytes.
      const std::string why = d.status.code() == StatusCode::kDataLoss
                                  ? "artifact " + d.name + " does not match its SHA-256"
                                  : "storing artifact " + d.name + " failed: " +
                                        d.status.message();
      Message ack = protocol::Make(Type::kAck, {{"job", d.job}, {"attempt", d.attempt}});
      ack.identity = p.worker;
      uploads.erase(it);
      table.ApplyFailed(d.job, why, true);
      Send(std::move(ack));
      break;
    }
  }
}

void Scheduler::Impl::GrantCredit(PendingResult& p) {
  for (auto& a : p.artifacts) {
    if (a.complete || a.finishing) continue;
    // Credit-based flow control (ZeroMQ Guide ch. 7): the worker may have at
    // most `credit_chunks` chunks in flight beyond what has arrived, so one
    // big adapter never floods the peer queues.
    Message c = protocol::Make(Type::kCredit,
                               {{"job", p.job},
                                {"attempt", p.attempt},
                                {"name", a.input.name},
                                {"offset", a.received},
                                {"chunks", options.credit_chunks}});
    c.identity = p.worker;
    Send(std::move(c));
    return;  // one artifact at a time
  }
}

void Scheduler::Impl::HandleChunk(Message& m) {
  const std::string job = m.body["job"].get<std::string>();
  auto it = uploads.find(job);
  if (it == uploads.end() || it->second.attempt != m.body["attempt"].get<int>() ||
      it->second.worker != m.identity) {
    return;  // an abandoned upload: the worker learns from the ACK or CANCEL
  }
  PendingResult& p = it->second;
  const std::string name = m.body["name"].get<std::string>();
  const int64_t offset = m.body["offset"].get<int64_t>();
  for (auto& a : p.artifacts) {
    if (!a.chunked || a.complete || a.finishing || a.input.name != name) continue;
    if (offset != a.received) return;  // duplicate or early
    if (offset + static_cast<int64_t>(m.frames[0].size()) > a.expected_bytes) {
      uploads.erase(it);
      table.ApplyFailed(job, "upload of " + name + " longer than announced", true);
      return;
    }
    Status st = a.spool->Append(m.frames[0]);
    if (!st.ok()) {
      spdlog::error("scheduler: receiving {} of {}: {}", name, job, st.ToString());
      uploads.erase(it);
      table.ApplyFailed(job, "storing artifact " + name + " failed: " + st.message(), true);
      return;
    }
    a.received += static_cast<int64_t>(m.frames[0].size());
    p.last_activity_ms = clock->NowMs();
    if (a.received == a.expected_bytes) FinishSpool(p, a);
    if (p.Receiving()) GrantCredit(p);
    return;
  }
}

void Scheduler::Impl::CommitReady() {
  std::vector<std::string> jobs;
  jobs.swap(ready_to_commit);
  // Every complete result of this iteration goes to the store in one
  // transaction; the acknowledgements go out after it.
  std::vector<storage::Store::ResultInput> batch;
  std::vector<Message> acks;  // acks[i] answers batch[i]
  for (const auto& job : jobs) {
    auto it = uploads.find(job);
    if (it == uploads.end() || !it->second.Complete()) continue;
    PendingResult p = std::move(it->second);
    uploads.erase(it);
    json ack = {{"job", job}, {"attempt", p.attempt}};
    Message reply = protocol::Make(Type::kAck, ack);
    reply.identity = p.worker;
    if (!table.IsCurrent(p.worker, job, p.attempt)) {  // cancelled meanwhile
      Send(std::move(reply));
      continue;
    }
    std::vector<storage::ArtifactInput> artifacts;
    std::string bad;
    for (auto& a : p.artifacts) {
      // Chunked ones were hashed on their way into the spool (SpoolFinisher).
      if (!a.chunked && Sha256Hex(a.input.bytes) != a.input.sha256) bad = a.input.name;
      artifacts.push_back(std::move(a.input));
    }
    if (!bad.empty()) {
      // Corrupted in transit: the job runs again rather than storing bad bytes.
      table.ApplyFailed(job, "artifact " + bad + " does not match its SHA-256", true);
      Send(std::move(reply));
      continue;
    }
    const JobRecord* rec = table.Find(job);
    std::vector<storage::MetricRecord> metrics;
    for (const auto& mt : p.body.value("metrics", json::array())) {
      storage::MetricRecord r;
      r.run = rec->run;
      r.job = job;
      r.scene = mt.value("scene", rec->scenes.empty() ? "" : rec->scenes[0]);
      r.variant = mt.value("variant", "");
      r.name = mt["name"].get<std::string>();
      r.value = mt["value"].get<double>();
      metrics.push_back(std::move(r));
    }
    batch.push_back({table.SucceededRecord(job), std::move(artifacts), std::move(metrics)});
    acks.push_back(std::move(reply));
  }
  if (batch.empty()) return;
  std::vector<JobRecord> done;
  done.reserve(batch.size());
  for (const auto& r : batch) done.push_back(r.job);
  std::vector<Status> results = store->CommitResults(std::move(batch));
  for (size_t i = 0; i < done.size(); ++i) {
    const Status& st = results[i];
    const std::string& job = done[i].id;
    if (st.ok()) {
      table.ApplySucceeded(done[i]);
      ops->OnSucceeded(done[i]);
    } else if (st.code() == StatusCode::kFailedPrecondition) {
      spdlog::error("scheduler: store refused result of {} attempt {}: {}", job,
                    done[i].attempt, st.ToString());
    } else {
      spdlog::error("scheduler: storing result of {} failed: {}", job, st.ToString());
      table.ApplyFailed(job, "storing the result failed: " + st.message(), true);
    }
    Send(std::move(acks[i]));
  }
}

void Scheduler::Impl::DropStaleUploads() {
  for (auto it = uploads.begin(); it != uploads.end();) {
    const PendingResult& p = it->second;
    if (!table.IsCurrent(p.worker, p.job, p.attempt)) {
      it = uploads.erase(it);
    } else {
      ++it;
    }
  }
}

}  // namespace fleetcal::scheduler
