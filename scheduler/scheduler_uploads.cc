// The scheduler's side of results: RESULT messages, chunked uploads under
// credit (spooled to disk, at most max_active_uploads receiving at once, made
// durable by the SpoolFinisher), and the batched commit of complete results.
#include <spdlog/spdlog.h>

#include "common/ack_message.h"
#include "common/chunk_message.h"
#include "common/credit_message.h"
#include "common/result_message.h"
#include "common/sha256.h"
#include "scheduler/scheduler_impl.h"

namespace fleetcal::scheduler {

using protocol::Message;

void Scheduler::Impl::HandleResult(Message& m) {
  // Decoding is the validation (the codec leaves the body to its handler):
  // a malformed RESULT is refused before anything changes.
  auto decoded = protocol::ResultMessage::Decode(m);
  if (!decoded.ok()) return ReplyError(m, "bad_request", decoded.status().message());
  protocol::ResultMessage& r = *decoded;
  const std::string& job = r.job;
  const int attempt = r.attempt;
  const Message ack = protocol::AckMessage{job, attempt}.Encode();
  if (!table.IsCurrent(m.identity, job, attempt)) {
    // Stale (requeued, cancelled, another attempt) or a duplicate of a result
    // already stored: acknowledged so the worker stops resending, and dropped.
    const JobRecord* rec = table.Find(job);
    spdlog::info("scheduler: stale result for {} attempt {} from {} dropped (job is {})", job,
                 attempt, m.identity, rec ? storage::JobStateName(rec->state) : "unknown");
    uploads.erase(job);
    return Reply(m, ack);
  }
  if (!r.ok) {
    uploads.erase(job);
    const std::string error = r.error.value_or("handler failed");
    spdlog::info("scheduler: job {} attempt {} failed on {}: {}", job, attempt, m.identity, error);
    table.ApplyFailed(job, error, r.retryable);
    return Reply(m, ack);
  }
  // A resent RESULT restarts its upload: the worker restarts it too.
  PendingResult p;
  p.worker = m.identity;
  p.job = job;
  p.attempt = attempt;
  p.metrics = std::move(r.metrics);
  p.last_activity_ms = clock->NowMs();
  size_t frame = 0;
  for (auto& a : r.artifacts) {
    IncomingArtifact in;
    in.input.kind = std::move(a.kind);
    in.input.name = std::move(a.name);
    in.input.sha256 = std::move(a.sha256);
    in.input.scenes = std::move(a.scenes);
    in.expected_bytes = a.bytes;
    in.chunked = !a.is_inline;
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
        return Reply(m, ack);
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
      Message ack = protocol::AckMessage{d.job, d.attempt}.Encode();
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
    Message c =
        protocol::CreditMessage{p.job, p.attempt, a.input.name, a.received, options.credit_chunks}.Encode();
    c.identity = p.worker;
    Send(std::move(c));
    return;  // one artifact at a time
  }
}

void Scheduler::Impl::HandleChunk(Message& m) {
  auto chunk = protocol::ChunkMessage::Decode(m);
  if (!chunk.ok()) return ReplyError(m, "bad_request", chunk.status().message());
  const std::string job = chunk->job;
  auto it = uploads.find(job);
  if (it == uploads.end() || it->second.attempt != chunk->attempt || it->second.worker != m.identity) {
    return;  // an abandoned upload: the worker learns from the ACK or CANCEL
  }
  PendingResult& p = it->second;
  const std::string name = chunk->name;
  const int64_t offset = chunk->offset;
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
    Message reply = protocol::AckMessage{job, p.attempt}.Encode();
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
    for (auto& mt : p.metrics) {
      storage::MetricRecord r;
      r.run = rec->run;
      r.job = job;
      r.scene = mt.scene.value_or(rec->scenes.empty() ? "" : rec->scenes[0]);
      r.variant = std::move(mt.variant);
      r.name = std::move(mt.name);
      r.value = mt.value;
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
