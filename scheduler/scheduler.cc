#include "scheduler/scheduler.h"

#include <algorithm>
#include <chrono>
#include <set>
#include <thread>

#include <spdlog/spdlog.h>

#include "common/fs.h"
#include "common/sha256.h"
#include "scheduler/scheduler_impl.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Message;
using protocol::Type;

Status SchedulerOptions::Check() const {
  if (db.empty()) return InvalidArgument("scheduler: --db must name a database file");
  if (bind.empty()) return InvalidArgument("scheduler: --bind must name an endpoint");
  if (heartbeat_ms <= 0) return InvalidArgument("scheduler: heartbeat interval must be positive");
  if (lease_ms < 2 * heartbeat_ms) {
    return InvalidArgument("scheduler: the lease timeout must be at least two heartbeats");
  }
  if (max_attempts < 1) return InvalidArgument("scheduler: max attempts must be at least 1");
  if (credit_chunks < 1) return InvalidArgument("scheduler: credit window must be at least 1");
  if (max_active_uploads < 1) {
    return InvalidArgument("scheduler: max active uploads must be at least 1");
  }
  if (hwm < 1) return InvalidArgument("scheduler: high-water mark must be at least 1");
  if (!http.empty()) RETURN_IF_ERROR(ParseHttpAddress(http).status());
  if (secret_key_file.empty() != allowed_keys_file.empty()) {
    return InvalidArgument("scheduler: CURVE needs both its secret key (--secret-key) and the "
                           "allowlist (--allowed-keys), or --keys DIR holding both");
  }
  if (!curve() && !insecure && !IsLoopbackEndpoint(bind)) {
    return InvalidArgument("scheduler: without CURVE keys the scheduler binds loopback only; "
                           "give --keys DIR (fleetcal keygen) or pass --insecure to bind " + bind);
  }
  return Status::Ok();
}

bool IsLoopbackEndpoint(const std::string& endpoint) {
  if (endpoint.rfind("ipc://", 0) == 0 || endpoint.rfind("inproc://", 0) == 0) return true;
  if (endpoint.rfind("tcp://", 0) != 0) return false;
  std::string host = endpoint.substr(6);
  size_t colon = host.rfind(':');
  if (colon != std::string::npos) host = host.substr(0, colon);
  return host == "127.0.0.1" || host == "localhost" || host == "[::1]" || host == "::1";
}

Scheduler::Scheduler(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Scheduler::~Scheduler() = default;

StatusOr<std::unique_ptr<Scheduler>> Scheduler::Create(const SchedulerOptions& options,
                                                       const Clock* clock) {
  RETURN_IF_ERROR(options.Check());
  // Key files are read before the store opens: a bad key changes nothing.
  curve::KeyFiles key_files;
  key_files.secret_key = options.secret_key_file;
  key_files.allowed_keys = options.allowed_keys_file;
  ASSIGN_OR_RETURN(curve::ServerKeys keys, curve::LoadServerKeys(key_files));
  Policy policy;
  policy.lease_ms = options.lease_ms;
  policy.backoff_base_ms = options.backoff_base_ms;
  policy.backoff_max_ms = options.backoff_max_ms;
  policy.seed = options.seed;
  RETURN_IF_ERROR(policy.Check());
  auto impl = std::make_unique<Impl>(options, clock, policy);
  if (keys.enabled()) {
    ASSIGN_OR_RETURN(impl->curve, CurveServer::Start(impl->context, std::move(keys)));
  }
  storage::StoreOptions so;
  so.path = options.db;
  so.background_checkpoint = true;  // the loop never waits for a checkpoint's fsync
  ASSIGN_OR_RETURN(impl->store, storage::Store::Open(so));
  RETURN_IF_ERROR(impl->Recover());
  ASSIGN_OR_RETURN(impl->finisher, SpoolFinisher::Start());
  RETURN_IF_ERROR(impl->Bind());
  ASSIGN_OR_RETURN(impl->ops, Ops::Start(options.http, options.db, impl->endpoint));
  return std::unique_ptr<Scheduler>(new Scheduler(std::move(impl)));
}

Status Scheduler::Run(const std::atomic<bool>& stop) { return impl_->Loop(stop); }
std::string Scheduler::endpoint() const { return impl_->endpoint; }

Status Scheduler::Impl::Recover() {
  ASSIGN_OR_RETURN(auto runs, store->ListRuns());
  std::vector<storage::JobRecord> jobs;
  int active = 0;
  for (const auto& r : runs) {
    if (r.status != "active") continue;
    ++active;
    ASSIGN_OR_RETURN(auto js, store->ListJobs(r.id));
    jobs.insert(jobs.end(), js.begin(), js.end());
  }
  // Oldest runs first keeps FIFO order within a priority across the restart.
  std::stable_sort(jobs.begin(), jobs.end(), [](const auto& a, const auto& b) {
    return a.seq < b.seq;
  });
  table.Recover(jobs);
  RETURN_IF_ERROR(Flush());
  spdlog::info("scheduler: recovered {} jobs of {} active runs ({} ready, {} running)",
               jobs.size(), active, table.ReadyCount(), table.RunningCount());
  return Status::Ok();
}

Status Scheduler::Impl::Bind() {
  // The ZAP handler (Create) is already bound: the ROUTER never accepts a
  // CURVE handshake that nobody checks.
  if (curve) RETURN_IF_ERROR(curve->Secure(router));
  try {
    router.set(zmq::sockopt::router_mandatory, 1);  // never drop silently
    router.set(zmq::sockopt::router_handover, 1);   // a reconnecting worker keeps its id
    router.set(zmq::sockopt::sndhwm, options.hwm);
    router.set(zmq::sockopt::rcvhwm, options.hwm);
    router.set(zmq::sockopt::maxmsgsize, protocol::kMaxSocketMessageBytes);
    router.set(zmq::sockopt::linger, 200);
    std::string bind = options.bind;
    // Port 0 means "any free port", as for a plain socket.
    if (bind.size() > 2 && bind.compare(bind.size() - 2, 2, ":0") == 0) {
      bind = bind.substr(0, bind.size() - 1) + "*";
    }
    router.bind(bind);
    endpoint = router.get(zmq::sockopt::last_endpoint);
  } catch (const zmq::error_t& e) {
    return Unavailable("scheduler: cannot bind " + options.bind + ": " + e.what());
  }
  if (!options.endpoint_file.empty()) {
    RETURN_IF_ERROR(WriteFileAtomic(options.endpoint_file, endpoint + "\n"));
  }
  spdlog::info("scheduler: listening on {}", endpoint);
  return Status::Ok();
}

Status Scheduler::Impl::Loop(const std::atomic<bool>& stop) {
  zmq::pollitem_t items[2] = {{static_cast<void*>(router), 0, ZMQ_POLLIN, 0},
                              {nullptr, finisher->wake_fd(), ZMQ_POLLIN, 0}};
  while (!stop.load()) {
    int64_t now = clock->NowMs();
    int64_t wait = std::clamp<int64_t>(table.NextDeadlineMs() - now, 0, 100);
    try {
      zmq::poll(items, 2, std::chrono::milliseconds(wait));
    } catch (const zmq::error_t& e) {
      if (e.num() == EINTR) continue;
      return Unavailable(std::string("scheduler: poll: ") + e.what());
    }
    // Drain what is waiting, bounded so timers still run under a flood.
    for (int i = 0; i < 2000; ++i) {
      std::string identity;
      auto m = protocol::RecvMessage(router, true, protocol::Direction::kToScheduler, &identity);
      if (!m.ok()) {
        if (m.status().code() == StatusCode::kNotFound) break;
        spdlog::warn("scheduler: malformed message from peer: {}", m.status().message());
        if (!identity.empty()) {
          Message err = protocol::MakeError("bad_request", m.status().message());
          err.identity = identity;
          SendNow(err);
        }
        continue;
      }
      Handle(*m);
    }
    if (items[1].revents & ZMQ_POLLIN) OnSpoolsFinished();
    // Transitions of the messages first, so CommitResult sees each job as running.
    Status st = Flush();
    if (st.ok()) CommitReady();
    const size_t running_before_tick = table.RunningCount();
    table.Tick();
    // Tick only takes jobs out of running: what it took were expired leases.
    ops->OnLeaseExpiries(static_cast<int64_t>(running_before_tick - table.RunningCount()));
    DropStaleUploads();
    AdmitUploads();
    auto assignments = table.Dispatch();
    if (st.ok()) st = Flush();
    if (!st.ok()) {
      // Nothing is sent until its transition is durable; try again shortly.
      spdlog::error("scheduler: store write failed: {}", st.ToString());
      if (++flush_failures > 50) return st;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      continue;
    }
    flush_failures = 0;
    ops->OnDispatch(assignments);
    for (const auto& a : assignments) {
      Message m = protocol::Make(Type::kAssign, {{"job", a.job.id},
                                                 {"attempt", a.job.attempt},
                                                 {"kind", a.job.kind},
                                                 {"scenes", a.job.scenes},
                                                 {"spec", WithInputs(a.job)}});
      m.identity = a.worker;
      Send(std::move(m));
    }
    SendOutbox();
    ops->MaybePublish(table, clock->NowMs());
  }
  Status st = Flush();
  spdlog::info("scheduler: stopped");
  return st;
}

json Scheduler::Impl::WithInputs(const JobRecord& job) {
  // A dependent job (evaluate) gets its dependencies' artifacts (the adapter)
  // as inputs by id and checksum; the worker fetches and verifies them.
  json spec = job.spec;
  for (const auto& dep : job.depends_on) {
    auto arts = store->ListArtifacts(dep);
    if (!arts.ok()) {
      spdlog::warn("scheduler: inputs of {}: {}", job.id, arts.status().ToString());
      continue;
    }
    for (const auto& a : *arts) {
      spec["inputs"][a.kind] = {{"artifact", a.id}, {"sha256", a.sha256}, {"name", a.name},
                                {"bytes", a.bytes}, {"job", dep}};
    }
  }
  return spec;
}

void Scheduler::Impl::Handle(Message& m) {
  switch (m.type) {
    case Type::kHello: return HandleHello(m);
    case Type::kHeartbeat: return HandleHeartbeat(m);
    case Type::kResult: return HandleResult(m);
    case Type::kChunk: return HandleChunk(m);
    case Type::kLog: return HandleLog(m);
    case Type::kBye:
      table.RemoveWorker(m.identity, "worker " + m.identity + " said goodbye");
      return;
    case Type::kSubmit: return HandleSubmit(m);
    case Type::kStatus: return HandleStatus(m);
    case Type::kLogs: return HandleLogs(m);
    case Type::kPull: return HandlePull(m);
    case Type::kCancel: return HandleCancel(m);
    case Type::kRetry: return HandleRetry(m);
    case Type::kError:
      spdlog::warn("scheduler: peer {} reports {}: {}", m.identity,
                   m.body["code"].get<std::string>(), m.body["message"].get<std::string>());
      return;
    default:
      return ReplyError(m, "bad_request", "unexpected message type");
  }
}

namespace {

std::vector<HeartbeatEntry> RunningEntries(const json& body) {
  std::vector<HeartbeatEntry> out;
  if (!body.contains("running")) return out;
  for (const auto& r : body["running"]) {
    out.push_back({r["job"].get<std::string>(), r["attempt"].get<int>(), r.value("stage", ""),
                   r.value("progress", 0.0)});
  }
  return out;
}

}  // namespace

void Scheduler::Impl::HandleHello(const Message& m) {
  WorkerInfo w;
  w.id = m.identity;  // the routing id is the worker's name on this socket
  w.host = m.body.value("host", "");
  w.device = m.body.value("device", "");
  w.slots = m.body["slots"].get<int>();
  // A worker that lists its kinds gets only those (none when it has none).
  w.any_kind = !m.body.contains("kinds");
  w.kinds = m.body.value("kinds", std::vector<std::string>{});
  w.draining = m.body.value("draining", false);
  bool known = table.IsWorkerKnown(w.id);
  table.Hello(w, RunningEntries(m.body));
  spdlog::info("scheduler: worker {} {} (host {}, device {}, {} slots)", w.id,
               known ? "reconnected" : "joined", w.host, w.device, w.slots);
  Reply(m, protocol::Make(Type::kWelcome, {{"heartbeat_ms", options.heartbeat_ms},
                                           {"lease_ms", options.lease_ms}}));
}

void Scheduler::Impl::HandleHeartbeat(const Message& m) {
  std::vector<std::string> stale;
  auto entries = RunningEntries(m.body);
  auto verdict = table.Heartbeat(m.identity, entries, m.body.value("draining", false), &stale);
  if (verdict == JobTable::HeartbeatVerdict::kUnknownWorker) {
    // After a scheduler restart ZeroMQ reconnects the worker transparently:
    // ask it to introduce itself again.
    return ReplyError(m, "hello_required", "unknown worker; send HELLO");
  }
  Reply(m, protocol::Make(Type::kHeartbeat));
  // Stale attempts stop (with their uploads); the attempt keeps a newer
  // attempt of the same job on this worker running.
  for (const auto& e : entries) {
    if (!table.IsCurrent(m.identity, e.job, e.attempt)) {
      Reply(m, protocol::Make(Type::kCancel, {{"job", e.job}, {"attempt", e.attempt}}));
    }
  }
}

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

void Scheduler::Impl::HandleLog(const Message& m) {
  std::vector<std::string> lines = m.body["lines"].get<std::vector<std::string>>();
  Status st = store->AppendLogs(m.body["job"].get<std::string>(), m.body["attempt"].get<int>(),
                                lines);
  if (!st.ok()) spdlog::warn("scheduler: logs of {}: {}", m.body["job"].get<std::string>(),
                             st.ToString());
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

Status Scheduler::Impl::Flush() {
  auto writes = std::move(unflushed);
  unflushed.clear();
  auto fresh = table.TakeWrites();
  writes.insert(writes.end(), fresh.begin(), fresh.end());
  if (!writes.empty()) {
    Status st = store->UpdateJobs(writes);
    if (!st.ok()) {
      unflushed = std::move(writes);  // retried, in order, next iteration
      return st;
    }
  }
  for (const auto& [run, state] : table.TakeFinishedRuns()) {
    Status st = store->SetRunStatus(run, state);
    if (!st.ok()) {
      spdlog::error("scheduler: run {} status: {}", run, st.ToString());
      continue;
    }
    spdlog::info("scheduler: run {} {}", run, state);
    // Everything of the run is durable now: STATUS, LOGS and PULL read it
    // from the store, RETRY loads it back (AdoptRun).
    table.EvictRun(run);
  }
  return Status::Ok();
}

void Scheduler::Impl::Send(Message m) { outbox.push_back(std::move(m)); }

void Scheduler::Impl::SendNow(const Message& m) {
  Status st = protocol::SendMessage(router, m, true);
  if (st.ok()) return;
  spdlog::warn("scheduler: {} to {} not delivered: {}", protocol::TypeName(m.type), m.identity,
               st.message());
  if (m.type == Type::kAssign) {
    // The worker is gone: its jobs go back to the queue now, not at lease expiry.
    table.RemoveWorker(m.identity, "worker " + m.identity + " unreachable");
  }
}

void Scheduler::Impl::SendOutbox() {
  std::vector<Message> out;
  out.swap(outbox);
  for (const auto& m : out) SendNow(m);
}

void Scheduler::Impl::Reply(const Message& request, Message reply) {
  reply.identity = request.identity;
  Send(std::move(reply));
}

void Scheduler::Impl::ReplyError(const Message& request, const std::string& code,
                                 const std::string& message) {
  Reply(request, protocol::MakeError(code, message));
}

}  // namespace fleetcal::scheduler
