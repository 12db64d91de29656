#include "scheduler/scheduler.h"

#include <algorithm>
#include <chrono>
#include <set>
#include <thread>

#include <spdlog/spdlog.h>

#include "common/assign_message.h"
#include "common/error_message.h"
#include "common/heartbeat_message.h"
#include "common/hello_message.h"
#include "common/log_message.h"
#include "common/welcome_message.h"
#include "common/worker_cancel_message.h"
#include "common/fs.h"
#include "scheduler/scheduler_impl.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Message;
using protocol::Type;

namespace {

// What only a worker sends (a key bound to a worker id is checked on these).
bool IsWorkerMessage(Type t) {
  return t == Type::kHello || t == Type::kHeartbeat || t == Type::kResult ||
         t == Type::kChunk || t == Type::kLog || t == Type::kBye;
}

}  // namespace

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
  if (!(client_requests_per_s > 0) || !(client_request_burst >= 1)) {
    return InvalidArgument("scheduler: client request budget needs a rate > 0 and a burst >= 1");
  }
  if (!(client_pull_bytes_per_s > 0) ||
      !(client_pull_burst_bytes >= static_cast<double>(protocol::kPullChunkBytes))) {
    return InvalidArgument("scheduler: client pull budget needs a rate > 0 and a burst of at least "
                           "one chunk (" + std::to_string(protocol::kPullChunkBytes) + " bytes)");
  }
  if (!http.empty()) {
    ASSIGN_OR_RETURN(auto hp, ParseHttpAddress(http));
    // The web page and JSON API have no authentication (they serve artifact
    // bytes too): loopback only, CURVE keys or not, unless --http-public.
    if (!http_public && !IsLoopbackEndpoint("tcp://" + hp.first + ":" + std::to_string(hp.second))) {
      return InvalidArgument("scheduler: the web page (--http " + http + ") has no authentication "
                             "and serves loopback only; pass --http-public to serve it on " + hp.first);
    }
  }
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
  so.fault_hook = options.store_fault_hook;
  so.clock = clock;  // rows stamped by the time the leases are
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
    // Without specs: the table holds none (they are read at dispatch).
    ASSIGN_OR_RETURN(auto js, store->ListJobPage(r.id, {}, 0, -1));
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
    ASSIGN_OR_RETURN(const bool polled, WaitForWork(items));
    if (!polled) continue;
    ReceiveMessages();
    if (items[1].revents & ZMQ_POLLIN) OnSpoolsFinished();
    if (Status st = CommitAndDispatch(); !st.ok()) {
      BackOffFailedWrites(st, stop);
      continue;
    }
    NoteWritesWorkAgain();
    SendAssignments();
    SendOutbox();
    ops->MaybePublish(table, clock->NowMs());
    SweepClientBudgets();
  }
  Status st = Flush();
  spdlog::info("scheduler: stopped");
  return st;
}

StatusOr<bool> Scheduler::Impl::WaitForWork(zmq::pollitem_t* items) {
  const int64_t now = clock->NowMs();
  const int64_t wait = std::clamp<int64_t>(table.NextDeadlineMs() - now, 0, 100);
  try {
    zmq::poll(items, 2, std::chrono::milliseconds(wait));
  } catch (const zmq::error_t& e) {
    if (e.num() == EINTR) return false;
    return Unavailable(std::string("scheduler: poll: ") + e.what());
  }
  return true;
}

void Scheduler::Impl::ReceiveMessages() {
  // Drain what is waiting, bounded so timers still run under a flood.
  for (int i = 0; i < kMessagesPerIteration; ++i) {
    std::string identity, user_id;
    auto m = protocol::RecvMessage(router, true, protocol::Direction::kToScheduler, &identity, &user_id);
    if (!m.ok()) {
      if (m.status().code() == StatusCode::kNotFound) break;
      spdlog::warn("scheduler: malformed message from peer: {}", m.status().message());
      if (!identity.empty()) {
        Message err = protocol::ErrorMessage{"bad_request", m.status().message()}.Encode();
        err.identity = identity;
        SendNow(err);
      }
      continue;
    }
    if (!user_id.empty() && user_id != identity && IsWorkerMessage(m->type)) {
      // A key bound to a worker id (allowlist "worker=ID") acts as that
      // worker only: no other worker's id, leases or results.
      if (m->type == Type::kHello) {
        spdlog::warn("scheduler: refused HELLO as worker {}: its key is bound to worker {}", identity, user_id);
      }
      ReplyError(*m, "forbidden", "this key may act as worker " + user_id + " only");
      continue;
    }
    try {
      Handle(*m);
    } catch (const std::exception& e) {
      // The codec validates every field a handler reads; one it missed
      // must cost this message, not the scheduler.
      spdlog::error("scheduler: {} from {} could not be handled: {}", protocol::TypeName(m->type), m->identity,
                    e.what());
      ReplyError(*m, "bad_request", std::string("message could not be handled: ") + e.what());
    }
  }
}

Status Scheduler::Impl::CommitAndDispatch() {
  // Transitions of the messages first, so CommitResult sees each job as running.
  Status st = Flush();
  if (st.ok()) CommitReady();
  const size_t running_before_tick = table.RunningCount();
  table.Tick();
  // Tick only takes jobs out of running: what it took were expired leases.
  ops->OnLeaseExpiries(static_cast<int64_t>(running_before_tick - table.RunningCount()));
  DropStaleUploads();
  AdmitUploads();
  // No new assignments while the store refuses writes.
  if (flush_failures == 0) unsent = table.Dispatch();
  if (st.ok()) st = Flush();
  return st;
}

void Scheduler::Impl::BackOffFailedWrites(const Status& st, const std::atomic<bool>& stop) {
  // Assignments not sent go back to the queue at once (their leases
  // would otherwise expire and cost each job an attempt).
  for (const auto& a : unsent) table.Unassign(a, "not sent: the store refused the write");
  unsent.clear();
  // Nothing is sent until its transition is durable. The writes are kept
  // in order and retried with backoff for as long as the store refuses
  // them (a full disk is an operator's fix, not a reason to exit);
  // messages wait in the socket meanwhile.
  ++flush_failures;
  if (flush_failures == 1) store_failing_since_ms = clock->NowMs();
  // Capped at two heartbeats as well: the loop answers no heartbeat while
  // it waits, and workers give up on a scheduler silent for `liveness`
  // (at least 2) heartbeats.
  const int64_t delay = std::min<int64_t>(std::min(options.store_retry_max_ms, 2 * options.heartbeat_ms),
                                          int64_t{100} << std::min(flush_failures - 1, 20));
  if ((flush_failures & (flush_failures - 1)) == 0) {  // 1, 2, 4, 8, ...: not a flood
    spdlog::error("scheduler: store write failed ({} tries so far, next in {} ms): {}", flush_failures, delay,
                  st.ToString());
  }
  for (int64_t slept = 0; slept < delay && !stop.load(); slept += 50) {
    std::this_thread::sleep_for(std::chrono::milliseconds(std::min<int64_t>(50, delay - slept)));
  }
}

void Scheduler::Impl::NoteWritesWorkAgain() {
  if (flush_failures == 0) return;
  spdlog::warn("scheduler: store writes work again after {} failed tries ({} ms)", flush_failures,
               clock->NowMs() - store_failing_since_ms);
  flush_failures = 0;
}

void Scheduler::Impl::SendAssignments() {
  std::vector<Assignment> assignments = std::move(unsent);
  unsent.clear();
  ops->OnDispatch(assignments);
  for (const auto& a : assignments) {
    Message m = protocol::AssignMessage{a.job.id, a.job.attempt, a.job.kind, a.job.scenes, a.seq, WithInputs(a.job)}
                    .Encode();
    m.identity = a.worker;
    Send(std::move(m));
  }
}

void Scheduler::Impl::SweepClientBudgets() {
  const int64_t t = clock->NowMs();
  if (t - budget_swept_ms < 1000) return;
  // Once a second: forget quiet clients, and say what was refused or
  // dropped (one line, not one per message of a flood).
  client_budget.ForgetIdle(t);
  pull_budget.ForgetIdle(t);
  budget_swept_ms = t;
  if (rate_limited > 0 || undelivered > 0) {
    spdlog::warn("scheduler: in the last second {} client requests were over their budget "
                 "and {} replies could not be delivered (a client not reading its replies?)",
                 rate_limited, undelivered);
  }
  rate_limited = undelivered = 0;
}

json Scheduler::Impl::WithInputs(const JobRecord& job) {
  // A dependent job (evaluate) gets its dependencies' artifacts (the adapter)
  // as inputs by id and checksum; the worker fetches and verifies them.
  // The table holds no specs (JobTable::Insert): the store has it, and puts
  // the run's config into it (GetJob), so a worker receives the whole spec.
  json spec = job.spec;
  if (spec.is_null()) {
    auto stored = store->GetJob(job.id);
    if (stored.ok()) {
      spec = std::move(stored->spec);
    } else {
      spdlog::error("scheduler: spec of {}: {}", job.id, stored.status().ToString());
      spec = json::object();
    }
  }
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
    case Type::kSubmit:
    case Type::kStatus:
    case Type::kLogs:
    case Type::kPull:
    case Type::kCancel:
    case Type::kRetry:
    case Type::kPromote:
    case Type::kAdapters:
      if (!client_budget.Take(m.identity, clock->NowMs())) {
        ++rate_limited;
        return ReplyError(m, "rate_limited",
                          "too many requests from this client; slow down and ask again");
      }
      break;
    default:
      break;
  }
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
    case Type::kPromote: return HandlePromote(m);
    case Type::kAdapters: return HandleAdapters(m);
    case Type::kError: {
      auto error = protocol::ErrorMessage::Decode(m);
      if (!error.ok()) return ReplyError(m, "bad_request", error.status().message());
      spdlog::warn("scheduler: peer {} reports {}: {}", m.identity, error->code, error->message);
      return;
    }
    default:
      return ReplyError(m, "bad_request", "unexpected message type");
  }
}

void Scheduler::Impl::HandleHello(const Message& m) {
  // Decoding is the validation (the codec leaves the body to its handler):
  // a malformed HELLO is refused before anything changes.
  auto hello = protocol::HelloMessage::Decode(m);
  if (!hello.ok()) return ReplyError(m, "bad_request", hello.status().message());
  WorkerInfo w;
  w.id = m.identity;  // the routing id is the worker's name on this socket
  w.host = std::move(hello->host);
  w.device = std::move(hello->device);
  w.gpu_mem_mb = hello->gpu_mem_mb;
  w.build = std::move(hello->build);
  w.slots = hello->slots;
  w.prefetch = hello->prefetch;
  // A worker that lists its kinds gets only those (none when it has none).
  w.any_kind = !hello->kinds;
  w.kinds = hello->kinds.value_or(std::vector<std::string>{});
  w.draining = hello->draining;
  bool known = table.IsWorkerKnown(w.id);
  table.Hello(w, hello->running, hello->assigned_seq);
  spdlog::info("scheduler: worker {} {} (host {}, device {}, {} slots)", w.id,
               known ? "reconnected" : "joined", w.host, w.device, w.slots);
  Reply(m, protocol::WelcomeMessage{options.heartbeat_ms, options.lease_ms}.Encode());
}

void Scheduler::Impl::HandleHeartbeat(const Message& m) {
  auto beat_in = protocol::HeartbeatMessage::Decode(m);
  if (!beat_in.ok()) return ReplyError(m, "bad_request", beat_in.status().message());
  std::vector<std::string> stale;
  const std::vector<HeartbeatEntry>& entries = beat_in->running;
  auto verdict = table.Heartbeat(m.identity, entries, beat_in->draining, &stale);
  if (verdict == JobTable::HeartbeatVerdict::kUnknownWorker) {
    // After a scheduler restart ZeroMQ reconnects the worker transparently:
    // ask it to introduce itself again.
    // The refused beat's number lets the worker ignore refusals of beats it
    // sent before its latest HELLO (see Worker::Impl::hello_after_beat).
    return Reply(m, protocol::ErrorMessage{"hello_required", "unknown worker; send HELLO", beat_in->beat}
                        .Encode());
  }
  // At once, not after the iteration's writes: a heartbeat reply states
  // nothing durable, and a worker must not lose the scheduler (and
  // reconnect) while the store refuses writes for a while.
  Message beat = protocol::Make(Type::kHeartbeat);
  beat.identity = m.identity;
  SendNow(beat);
  if (beat_in->draining) {
    // A draining worker starts none of its prefetched jobs: they go back to
    // the queue now, at no cost of an attempt (the loop below cancels them there).
    for (const auto& e : entries) {
      if (!e.queued) continue;
      Assignment a;
      a.worker = m.identity;
      a.job.id = e.job;
      a.job.attempt = e.attempt;
      table.Unassign(a, "handed back unstarted by draining worker " + m.identity);
    }
  }
  // Stale attempts stop (with their uploads); the attempt keeps a newer
  // attempt of the same job on this worker running.
  for (const auto& e : entries) {
    if (!table.IsCurrent(m.identity, e.job, e.attempt)) {
      Reply(m, protocol::WorkerCancelMessage{e.job, e.attempt}.Encode());
    }
  }
}

void Scheduler::Impl::HandleLog(const Message& m) {
  auto log = protocol::LogMessage::Decode(m);
  if (!log.ok()) return ReplyError(m, "bad_request", log.status().message());
  Status st = store->AppendLogs(log->job, log->attempt, log->lines);
  if (!st.ok()) spdlog::warn("scheduler: logs of {}: {}", log->job, st.ToString());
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
  auto finished = std::move(unfinished_runs);
  unfinished_runs.clear();
  for (auto& fr : table.TakeFinishedRuns()) finished.push_back(std::move(fr));
  for (const auto& [run, state] : finished) {
    Status st = store->SetRunStatus(run, state);
    if (!st.ok()) {
      spdlog::error("scheduler: run {} status: {}", run, st.ToString());
      unfinished_runs.emplace_back(run, state);  // the run stays in memory until it is written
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
  if (table.workers().count(m.identity) == 0) {
    ++undelivered;  // a client's reply: counted, said once a second by the loop
    return;
  }
  // A heartbeat reply to a worker that just left (BYE, then its socket
  // closed) is expected and harmless; anything else is worth a warning.
  spdlog::log(m.type == Type::kHeartbeat ? spdlog::level::debug : spdlog::level::warn,
              "scheduler: {} to {} not delivered: {}", protocol::TypeName(m.type), m.identity,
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
  // Said here too: a message refused by its handler's decoding (a malformed
  // body) is logged like one the codec refused.
  if (code == "bad_request") {
    spdlog::warn("scheduler: refused {} from {}: {}", protocol::TypeName(request.type), request.identity,
                 message);
  }
  Reply(request, protocol::ErrorMessage{code, message}.Encode());
}

}  // namespace fleetcal::scheduler
