#include "worker/worker.h"

#include <algorithm>

#include "common/ack_message.h"
#include "common/assign_message.h"
#include "common/credit_message.h"
#include "common/error_message.h"
#include "common/heartbeat_message.h"
#include "common/hello_message.h"
#include "common/log_message.h"
#include "common/welcome_message.h"
#include "common/worker_cancel_message.h"
#include "worker/worker_impl.h"

namespace fleetcal::worker {

std::string DefaultWorkerId() {
  char host[256] = {0};
  if (gethostname(host, sizeof(host) - 1) != 0) std::snprintf(host, sizeof(host), "host");
  return std::string(host) + "-" + std::to_string(getpid()) + "-" + RandomHex(2);
}

Status WorkerOptions::Check() const {
  if (connect.empty()) return InvalidArgument("worker: --connect must name the scheduler");
  if (slots < 1 || slots > 1024) return InvalidArgument("worker: --slots must be in 1..1024");
  if (prefetch < 0 || prefetch > 64) return InvalidArgument("worker: --prefetch must be in 0..64");
  if (heartbeat_ms <= 0) return InvalidArgument("worker: heartbeat interval must be positive");
  if (liveness < 2) return InvalidArgument("worker: liveness must be at least 2 heartbeats");
  if (reconnect_initial_ms <= 0 || reconnect_max_ms < reconnect_initial_ms) {
    return InvalidArgument("worker: need 0 < reconnect initial <= max");
  }
  if (stall_timeout_ms < 0) return InvalidArgument("worker: --stall-timeout must be >= 0 (0: off)");
  return Status::Ok();
}

Worker::Worker(WorkerOptions options, const HandlerRegistry* registry)
    : impl_(std::make_unique<Impl>(std::move(options), registry)) {}
Worker::~Worker() {
  if (impl_->detached_threads > 0) {
    // A detached handler still runs and touches the Impl (its slot, the wake
    // pipe) when it returns: the Impl is left to process exit, not freed.
    (void)impl_.release();
    return;
  }
  for (int fd : impl_->wake_pipe) {
    if (fd >= 0) ::close(fd);
  }
}
const std::string& Worker::id() const { return impl_->options.id; }
Status Worker::Run(const std::atomic<bool>& stop) { return impl_->Run(stop); }

void Worker::Impl::Wake() {
  char c = 1;
  ssize_t ignored = ::write(wake_pipe[1], &c, 1);
  (void)ignored;  // a full pipe already wakes the loop
}

Status Worker::Impl::Connect() {
  try {
    if (socket) socket->close();
    socket = std::make_unique<zmq::socket_t>(context, zmq::socket_type::dealer);
    socket->set(zmq::sockopt::routing_id, options.id);
    socket->set(zmq::sockopt::sndhwm, options.hwm);
    socket->set(zmq::sockopt::rcvhwm, options.hwm);
    socket->set(zmq::sockopt::maxmsgsize, protocol::kMaxSocketMessageBytes);
    // Queue only to a live connection: stale beats do not pile up while the
    // scheduler is away; results are resent anyway until acknowledged.
    socket->set(zmq::sockopt::immediate, 1);
    socket->set(zmq::sockopt::linger, 1000);
    RETURN_IF_ERROR(curve::ApplyClientKeys(*socket, options.curve_keys));
    socket->connect(options.connect);
  } catch (const zmq::error_t& e) {
    return InvalidArgument("worker: cannot connect to " + options.connect + ": " + e.what());
  }
  // With `immediate` a message sent before the connection is up is dropped:
  // give the HELLO a connection to go out on (else the first heartbeat's
  // refusal brings it, a beat later).
  zmq::pollitem_t item{static_cast<void*>(*socket), 0, ZMQ_POLLOUT, 0};
  try {
    zmq::poll(&item, 1, std::chrono::milliseconds(options.heartbeat_ms));
  } catch (const zmq::error_t&) {
  }
  last_heard_ms = NowMs();
  return Status::Ok();
}

void Worker::Impl::Send(const Message& m) {
  Status st = protocol::SendMessage(*socket, m, false);
  if (!st.ok()) spdlog::debug("worker {}: {}", options.id, st.message());
}

std::string Worker::Impl::LetGoOfHungHandlers(int64_t now) {
  if (options.stall_timeout_ms <= 0) return "";
  std::string first;
  std::lock_guard<std::mutex> l(mu);
  for (auto& [key, s] : slots) {
    if (!s.started || s.finished || s.dropped) continue;
    const int64_t silent = now - s.ctx->LastAliveMs();
    if (silent < options.stall_timeout_ms) continue;
    s.dropped = s.hung = true;
    s.ctx->Cancel();
    spdlog::error("worker {}: job {} (attempt {}) reported nothing for {:.1f} s: its handler looks "
                  "hung; letting the job go (the scheduler requeues it) and stopping this worker",
                  options.id, s.spec.job, s.spec.attempt, silent / 1000.0);
    if (first.empty()) first = s.spec.job;
  }
  return first;
}

std::vector<protocol::RunningEntry> Worker::Impl::RunningList() {
  std::vector<protocol::RunningEntry> running;
  std::lock_guard<std::mutex> l(mu);
  for (auto& [key, s] : slots) {
    if (s.dropped) continue;
    auto [stage, fraction] = s.ctx->Snapshot();
    if (s.finished) stage = "upload";
    // Prefetched: a draining worker hands it back unstarted.
    const bool queued = !s.started && !s.finished;
    running.push_back({s.spec.job, s.spec.attempt, queued ? "queued" : stage, fraction, queued});
  }
  return running;
}

void Worker::Impl::SendHello() {
  hello_after_beat = beats_sent;
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  protocol::HelloMessage hello;
  hello.worker = options.id;
  hello.host = host;
  hello.prefetch = options.prefetch;
  hello.device = options.device;
  hello.gpu_mem_mb = options.gpu_mem_mb;
  hello.slots = options.slots;
  hello.kinds = registry->Kinds();
  hello.build = options.build;
  hello.draining = draining;
  hello.running = RunningList();
  // 0: none received, which is no highest seq to report.
  if (assigned_seq > 0) hello.assigned_seq = assigned_seq;
  Send(hello.Encode());
}

void Worker::Impl::SendHeartbeat() {
  protocol::HeartbeatMessage beat;
  beat.running = RunningList();
  beat.draining = draining;
  beat.beat = ++beats_sent;
  Send(beat.Encode());
}

void Worker::Impl::HandleMessage(const Message& m) {
  // Each case decodes its body with its message struct: that is the body's
  // one check (the codec checked the framing), so a malformed one is logged
  // and dropped here.
  switch (m.type) {
    case Type::kWelcome: {
      // Any message from the scheduler resets the liveness timer; the
      // worker keeps its own timing.
      auto welcome = protocol::WelcomeMessage::Decode(m);
      if (!welcome.ok()) spdlog::warn("worker {}: {}", options.id, welcome.status().message());
      return;
    }
    case Type::kHeartbeat:
      return;
    case Type::kAssign:
      return StartJob(m);
    case Type::kCancel: {
      auto cancel = protocol::WorkerCancelMessage::Decode(m);
      if (!cancel.ok()) {
        spdlog::warn("worker {}: {}", options.id, cancel.status().message());
        return;
      }
      // With an attempt: only that (stale) attempt; without: every attempt.
      std::lock_guard<std::mutex> l(mu);
      for (auto& [key, s] : slots) {
        if (s.spec.job != cancel->job || (cancel->attempt && s.spec.attempt != *cancel->attempt) ||
            s.dropped) {
          continue;
        }
        spdlog::info("worker {}: job {} attempt {} cancelled by the scheduler", options.id, cancel->job,
                     s.spec.attempt);
        s.ctx->Cancel();
        s.dropped = true;
        if (!s.started) s.finished = true;  // never ran: nothing to wait for
      }
      return;
    }
    case Type::kAck: {
      auto ack = protocol::AckMessage::Decode(m);
      if (!ack.ok()) {
        spdlog::warn("worker {}: {}", options.id, ack.status().message());
        return;
      }
      std::lock_guard<std::mutex> l(mu);
      auto it = slots.find(Key(ack->job, ack->attempt));
      if (it != slots.end()) it->second.dropped = true;  // done: nothing more to send
      return;
    }
    case Type::kCredit: {
      auto credit = protocol::CreditMessage::Decode(m);
      if (!credit.ok()) {
        spdlog::warn("worker {}: {}", options.id, credit.status().message());
        return;
      }
      auto it = slots.find(Key(credit->job, credit->attempt));  // I/O thread owns the map
      if (it == slots.end()) return;
      bool finished;
      {
        std::lock_guard<std::mutex> l(mu);
        finished = it->second.finished && !it->second.dropped;
      }
      if (finished) SendChunks(it->second, *credit);
      return;
    }
    case Type::kError: {
      auto error = protocol::ErrorMessage::Decode(m);
      if (!error.ok()) {
        spdlog::warn("worker {}: {}", options.id, error.status().message());
        return;
      }
      if (error->code == "hello_required") {
        // Without a beat (an older scheduler) every refusal is answered.
        if (!error->beat || *error->beat > hello_after_beat) SendHello();
        return;
      }
      spdlog::warn("worker {}: scheduler says {}: {}", options.id, error->code, error->message);
      return;
    }
    default:
      return;
  }
}

void Worker::Impl::StartJob(const Message& m) {
  auto assign = protocol::AssignMessage::Decode(m);
  if (!assign.ok()) {
    spdlog::warn("worker {}: {}", options.id, assign.status().message());
    return;
  }
  JobSpec spec;
  spec.job = std::move(assign->job);
  spec.attempt = assign->attempt;
  assigned_seq = std::max(assigned_seq, assign->seq);
  spec.kind = std::move(assign->kind);
  spec.scenes = std::move(assign->scenes);
  spec.spec = std::move(assign->spec);
  if (options.on_assign) options.on_assign(spec.job, spec.attempt);
  const std::string key = Key(spec.job, spec.attempt);
  std::lock_guard<std::mutex> l(mu);
  if (slots.count(key)) return;  // a duplicate ASSIGN
  std::string scratch = options.scratch_root + "/" + spec.job + ".a" + std::to_string(spec.attempt);
  Slot& s = slots[key];
  s.spec = std::move(spec);
  s.ctx = std::make_shared<Context>(scratch, options.clock);
  if (draining) {
    // Should not happen (the scheduler knows we drain); hand it straight back.
    s.finished = true;
    s.status = Unavailable("worker " + options.id + " is shutting down");
    return;
  }
  waiting.push_back(key);
  StartWaiting();
}

void Worker::Impl::StartThread(const std::string& key, Slot& s) {
  s.started = true;
  ++active;
  s.thread = std::thread([this, key] { RunJob(key); });
}

void Worker::Impl::StartWaiting() {
  while (active < options.slots && !no_new_starts && !waiting.empty()) {
    std::string key = std::move(waiting.front());
    waiting.pop_front();
    auto it = slots.find(key);
    if (it == slots.end() || it->second.started || it->second.finished) continue;  // cancelled
    StartThread(key, it->second);
  }
}

void Worker::Impl::RunJob(const std::string& key) {
  JobSpec spec;
  std::shared_ptr<Context> ctx;
  {
    std::lock_guard<std::mutex> l(mu);
    spec = slots.at(key).spec;
    ctx = slots.at(key).ctx;
  }
  StatusOr<JobResult> result = Internal("unset");
  JobHandler handler = registry->Find(spec.kind);
  Status made = MakeDirs(ctx->scratch_dir());
  if (made.ok()) made = FetchInputs(spec);
  if (!handler) {
    result = Unavailable("worker " + options.id + " has no handler for kind '" + spec.kind + "'");
  } else if (!made.ok()) {
    result = made;
  } else {
    try {
      if (options.on_handler_start) options.on_handler_start(spec.job, spec.attempt);
      result = handler(spec, *ctx);
      if (options.on_handler_end) options.on_handler_end(spec.job, spec.attempt);
    } catch (const std::exception& e) {
      result = Internal("handler " + spec.kind + " threw: " + e.what());
    }
  }
  // Checksums here, on the compute thread, so the I/O thread never stalls.
  std::vector<OutArtifact> arts;
  Status st = result.ok() ? Status::Ok() : result.status();
  if (result.ok()) {
    for (auto& a : result->artifacts) {
      OutArtifact o;
      if (!a.path.empty()) {
        auto sha = Sha256File(a.path);
        std::error_code ec;
        auto size = std::filesystem::file_size(a.path, ec);
        if (!sha.ok() || ec) {
          st = IoError("artifact " + a.name + ": cannot read " + a.path);
          break;
        }
        o.sha256 = *sha;
        o.bytes = static_cast<int64_t>(size);
      } else {
        o.sha256 = Sha256Hex(a.bytes);
        o.bytes = static_cast<int64_t>(a.bytes.size());
      }
      o.chunked = o.bytes > static_cast<int64_t>(protocol::kMaxInlineArtifactBytes);
      o.art = std::move(a);
      arts.push_back(std::move(o));
    }
  }
  {
    std::lock_guard<std::mutex> l(mu);
    --active;
    // The next prefetched job starts here, on this thread, with no round
    // trip to the scheduler or the I/O thread.
    StartWaiting();
    auto it = slots.find(key);
    if (it == slots.end()) return;
    Slot& s = it->second;
    s.finished = true;
    s.status = st;
    if (st.ok()) {
      s.metrics = std::move(result->metrics);
      s.artifacts = std::move(arts);
    }
  }
  Wake();
}

void Worker::Impl::Finish(const std::string& key) {
  Slot s;
  {
    std::lock_guard<std::mutex> l(mu);
    auto it = slots.find(key);
    if (it == slots.end()) return;
    s = std::move(it->second);
    slots.erase(it);
  }
  if (s.thread.joinable()) s.thread.join();
  std::error_code ec;
  std::filesystem::remove_all(s.ctx->scratch_dir(), ec);
}

void Worker::Impl::Pump() {
  std::vector<std::string> done, to_send;
  int64_t now = NowMs();
  {
    std::lock_guard<std::mutex> l(mu);
    for (auto& [key, s] : slots) {
      // Logs go out before the result, so `fleetcal logs` has them all.
      auto lines = s.ctx->TakeLines();
      if (!lines.empty() && !s.dropped) {
        Send(protocol::LogMessage{s.spec.job, s.spec.attempt, std::move(lines)}.Encode());
      }
      if (!s.finished) continue;
      if (s.dropped) {
        done.push_back(key);
      } else if (!s.result_sent || now - s.last_sent_ms >= options.result_retry_ms) {
        to_send.push_back(key);
      }
    }
  }
  for (const auto& key : done) Finish(key);
  for (const auto& key : to_send) {
    auto it = slots.find(key);
    if (it != slots.end()) SendResult(it->second);
  }
}

Status Worker::Impl::Start() {
  RETURN_IF_ERROR(options.Check());
  if (::pipe2(wake_pipe, O_NONBLOCK | O_CLOEXEC) != 0) return IoError("worker: pipe failed");
  RETURN_IF_ERROR(Connect());
  SendHello();
  spdlog::info("worker {}: connecting to {} ({} slots, device {}, kinds {})", options.id,
               options.connect, options.slots, options.device, json(registry->Kinds()).dump());
  next_beat_ms = NowMs() + options.heartbeat_ms;
  return Status::Ok();
}

void Worker::Impl::DrainIfAsked(const std::atomic<bool>& stop, int64_t now) {
  if (hung_job.empty()) hung_job = LetGoOfHungHandlers(now);
  if ((!stop.load() && hung_job.empty()) || draining) return;
  draining = true;
  {
    std::lock_guard<std::mutex> l(mu);
    no_new_starts = true;  // prefetched jobs go back unstarted (the heartbeat says so)
  }
  drain_deadline_ms = now + options.drain_timeout_ms;
  spdlog::info("worker {}: draining: no new work, finishing {} jobs", options.id, slots.size());
  SendHeartbeat();
}

bool Worker::Impl::DrainOver(int64_t now) {
  if (!draining) return false;
  bool idle;
  {
    std::lock_guard<std::mutex> l(mu);
    // Only unstarted (prefetched) or hung jobs left: BYE hands them back.
    idle = std::all_of(slots.begin(), slots.end(),
                       [](const auto& kv) { return !kv.second.started || kv.second.hung; });
  }
  return idle || now >= drain_deadline_ms;
}

Status Worker::Impl::PollAndHandle(int64_t now) {
  zmq::pollitem_t items[2] = {{static_cast<void*>(*socket), 0, ZMQ_POLLIN, 0},
                              {nullptr, wake_pipe[0], ZMQ_POLLIN, 0}};
  int64_t wait = std::clamp<int64_t>(next_beat_ms - now, 0, options.heartbeat_ms);
  try {
    zmq::poll(items, 2, std::chrono::milliseconds(wait));
  } catch (const zmq::error_t& e) {
    if (e.num() != EINTR) return Unavailable(std::string("worker: poll: ") + e.what());
  }
  if (items[1].revents & ZMQ_POLLIN) {
    char buf[256];
    while (::read(wake_pipe[0], buf, sizeof(buf)) > 0) {
    }
  }
  while (items[0].revents & ZMQ_POLLIN) {
    auto m = protocol::RecvMessage(*socket, false, protocol::Direction::kFromScheduler);
    if (!m.ok()) {
      if (m.status().code() == StatusCode::kNotFound) break;
      spdlog::warn("worker {}: bad message from scheduler: {}", options.id, m.status().message());
      continue;
    }
    last_heard_ms = NowMs();
    backoff_ms = 0;
    HandleMessage(*m);
  }
  return Status::Ok();
}

void Worker::Impl::BeatIfDue(int64_t now) {
  if (now < next_beat_ms) return;
  SendHeartbeat();
  next_beat_ms = now + options.heartbeat_ms;
}

Status Worker::Impl::ReconnectIfSilent(const std::atomic<bool>& stop, int64_t now) {
  if (now - last_heard_ms <= options.liveness * options.heartbeat_ms) return Status::Ok();
  // Paranoid Pirate: the scheduler is gone or the connection is dead.
  // Reconnect with a fresh socket after a growing, jittered pause; jobs
  // keep running meanwhile and are listed in the next HELLO.
  backoff_ms = backoff_ms == 0 ? options.reconnect_initial_ms : std::min(backoff_ms * 2, options.reconnect_max_ms);
  std::uniform_int_distribution<int64_t> jitter(0, backoff_ms / 4);
  int64_t pause = backoff_ms + jitter(rng);
  spdlog::warn("worker {}: no word from the scheduler for {} ms; reconnecting in {} ms", options.id,
               now - last_heard_ms, pause);
  int64_t until = NowMs() + pause;
  while (NowMs() < until && !stop.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(std::min<int64_t>(50, pause)));
  }
  RETURN_IF_ERROR(Connect());
  SendHello();
  next_beat_ms = NowMs() + options.heartbeat_ms;
  return Status::Ok();
}

// Drain over: what still runs is handed back by BYE (the scheduler requeues
// it at once) and told to stop; handlers poll cancelled() between steps, so
// they get a moment to return before their threads are joined. One that
// ignores cancellation is detached and left to process exit (the Impl then
// outlives the Worker: see ~Worker).
void Worker::Impl::HandBack() {
  std::vector<std::string> left;
  {
    std::lock_guard<std::mutex> l(mu);
    for (auto& [key, s] : slots) {
      s.ctx->Cancel();
      left.push_back(key);
    }
  }
  Send(protocol::Make(Type::kBye));
  const int64_t grace_end = NowMs() + kCancelGraceMs;
  for (bool all_returned = false; !all_returned && NowMs() < grace_end;) {
    {
      std::lock_guard<std::mutex> l(mu);
      all_returned = std::all_of(slots.begin(), slots.end(), [](const auto& kv) {
        return kv.second.finished || !kv.second.started;
      });
    }
    if (!all_returned) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  for (const auto& key : left) {
    std::lock_guard<std::mutex> l(mu);
    auto it = slots.find(key);
    if (it != slots.end() && it->second.thread.joinable()) {
      if (it->second.finished) {
        it->second.thread.join();
      } else {
        spdlog::warn("worker {}: job {} ignores cancellation; leaving it to process exit",
                     options.id, it->second.spec.job);
        it->second.thread.detach();
        ++detached_threads;
      }
    }
  }
  {
    std::lock_guard<std::mutex> l(mu);
    for (auto& [key, s] : slots) {
      if (s.finished) {
        std::error_code ec;
        std::filesystem::remove_all(s.ctx->scratch_dir(), ec);
      }
    }
    if (!left.empty()) spdlog::info("worker {}: handed back {} jobs", options.id, left.size());
  }
}

Status Worker::Impl::Run(const std::atomic<bool>& stop) {
  RETURN_IF_ERROR(Start());
  while (true) {
    int64_t now = NowMs();
    DrainIfAsked(stop, now);
    if (DrainOver(now)) break;
    RETURN_IF_ERROR(PollAndHandle(now));
    Pump();
    now = NowMs();
    BeatIfDue(now);
    RETURN_IF_ERROR(ReconnectIfSilent(stop, now));
  }
  HandBack();
  socket->close();
  spdlog::info("worker {}: stopped", options.id);
  if (!hung_job.empty()) {
    return DeadlineExceeded("worker " + options.id + ": the handler of job " + hung_job + " hung (nothing "
                   "reported for " + std::to_string(options.stall_timeout_ms / 1000) +
                   " s); stopped so that a fresh worker takes its slot");
  }
  return Status::Ok();
}

}  // namespace fleetcal::worker
