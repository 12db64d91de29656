#include "worker/worker.h"

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>
#include <thread>

#include <spdlog/spdlog.h>
#include <zmq.hpp>

#include "common/fs.h"
#include "common/ids.h"
#include "common/protocol.h"
#include "common/sha256.h"

namespace fleetcal::worker {

using nlohmann::json;
using protocol::Message;
using protocol::Type;

namespace {

std::string Key(const std::string& job, int attempt) {
  return job + "#" + std::to_string(attempt);
}

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// What a running handler reports; read by the I/O thread for heartbeats.
class Context : public JobContext {
 public:
  explicit Context(std::string scratch) : scratch_(std::move(scratch)) {}
  void Progress(const std::string& stage, double fraction) override {
    std::lock_guard<std::mutex> l(mu_);
    stage_ = stage;
    fraction_ = fraction;
  }
  void Log(const std::string& line) override {
    std::lock_guard<std::mutex> l(mu_);
    if (lines_.size() < 10'000) lines_.push_back(line);
  }
  bool cancelled() const override { return cancelled_.load(); }
  const std::string& scratch_dir() const override { return scratch_; }
  void Cancel() { cancelled_ = true; }
  std::pair<std::string, double> Snapshot() {
    std::lock_guard<std::mutex> l(mu_);
    return {stage_, fraction_};
  }
  std::vector<std::string> TakeLines() {
    std::lock_guard<std::mutex> l(mu_);
    std::vector<std::string> out;
    out.swap(lines_);
    return out;
  }

 private:
  std::string scratch_;
  std::atomic<bool> cancelled_{false};
  std::mutex mu_;
  std::string stage_ = "start";
  double fraction_ = 0;
  std::vector<std::string> lines_;
};

// One artifact of a finished job, ready to upload.
struct OutArtifact {
  JobArtifact art;
  std::string sha256;
  int64_t bytes = 0;
  bool chunked = false;
  int64_t sent_up_to = 0;  // chunked: bytes sent so far under credit
};

struct Slot {
  JobSpec spec;
  std::shared_ptr<Context> ctx;
  std::thread thread;
  bool finished = false;  // the handler returned (guarded by Impl::mu)
  bool dropped = false;   // cancelled: its result is not sent
  Status status;          // when the handler failed
  std::vector<JobMetric> metrics;
  std::vector<OutArtifact> artifacts;
  // Upload state (I/O thread only).
  bool result_sent = false;
  int64_t last_sent_ms = 0;
};

StatusOr<std::string> ReadRange(const std::string& path, int64_t offset, int64_t len) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError("cannot open artifact " + path);
  std::string out(static_cast<size_t>(len), '\0');
  int64_t got = 0;
  while (got < len) {
    ssize_t n = ::pread(fd, out.data() + got, static_cast<size_t>(len - got), offset + got);
    if (n <= 0) break;
    got += n;
  }
  ::close(fd);
  if (got != len) return IoError("artifact " + path + " shrank while uploading");
  return out;
}

}  // namespace

std::string DefaultWorkerId() {
  char host[256] = {0};
  if (gethostname(host, sizeof(host) - 1) != 0) std::snprintf(host, sizeof(host), "host");
  return std::string(host) + "-" + std::to_string(getpid()) + "-" + RandomHex(2);
}

Status WorkerOptions::Check() const {
  if (connect.empty()) return InvalidArgument("worker: --connect must name the scheduler");
  if (slots < 1 || slots > 1024) return InvalidArgument("worker: --slots must be in 1..1024");
  if (heartbeat_ms <= 0) return InvalidArgument("worker: heartbeat interval must be positive");
  if (liveness < 2) return InvalidArgument("worker: liveness must be at least 2 heartbeats");
  if (reconnect_initial_ms <= 0 || reconnect_max_ms < reconnect_initial_ms) {
    return InvalidArgument("worker: need 0 < reconnect initial <= max");
  }
  return Status::Ok();
}

struct Worker::Impl {
  Impl(WorkerOptions o, const HandlerRegistry* r) : options(std::move(o)), registry(r) {
    if (options.id.empty()) options.id = DefaultWorkerId();
    if (options.scratch_root.empty()) {
      const char* tmp = std::getenv("TMPDIR");
      options.scratch_root = std::string(tmp && *tmp ? tmp : "/tmp") + "/fleetcal-" + options.id;
    }
  }

  Status Run(const std::atomic<bool>& stop);
  Status Connect();
  void SendHello();
  void SendHeartbeat();
  void Send(const Message& m);
  void HandleMessage(const Message& m);
  void StartJob(const Message& m);
  void RunJob(const std::string& job);  // compute thread
  // Inputs of a job (an evaluate job's adapter): fetched by artifact id over a
  // connection of the compute thread, checksum-verified, cached by SHA-256.
  Status FetchInputs(JobSpec& spec);
  StatusOr<std::string> Fetch(const json& input);
  void Pump();                           // finished jobs -> results, logs
  void SendResult(Slot& s);
  void SendChunks(Slot& s, const json& credit);
  void Finish(const std::string& job);  // join, clean, forget
  void Wake();
  json RunningList();

  WorkerOptions options;
  const HandlerRegistry* registry;
  zmq::context_t context;
  std::unique_ptr<zmq::socket_t> socket;
  int wake_pipe[2] = {-1, -1};
  std::mt19937_64 rng{std::random_device{}()};

  // Keyed by Key(job, attempt): a newer attempt of a job may arrive while a
  // stale one still winds down. The map itself changes on the I/O thread only;
  // mu guards the slots' fields that compute threads write.
  std::mutex mu;
  std::map<std::string, Slot> slots;

  bool draining = false;
  int64_t last_heard_ms = 0;
  int64_t next_beat_ms = 0;
  int64_t backoff_ms = 0;
};

Worker::Worker(WorkerOptions options, const HandlerRegistry* registry)
    : impl_(std::make_unique<Impl>(std::move(options), registry)) {}
Worker::~Worker() {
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
    socket->connect(options.connect);
  } catch (const zmq::error_t& e) {
    return InvalidArgument("worker: cannot connect to " + options.connect + ": " + e.what());
  }
  last_heard_ms = NowMs();
  return Status::Ok();
}

void Worker::Impl::Send(const Message& m) {
  Status st = protocol::SendMessage(*socket, m, false);
  if (!st.ok()) spdlog::debug("worker {}: {}", options.id, st.message());
}

json Worker::Impl::RunningList() {
  json running = json::array();
  std::lock_guard<std::mutex> l(mu);
  for (auto& [key, s] : slots) {
    if (s.dropped) continue;
    auto [stage, fraction] = s.ctx->Snapshot();
    if (s.finished) stage = "upload";
    running.push_back({{"job", s.spec.job}, {"attempt", s.spec.attempt}, {"stage", stage},
                       {"progress", fraction}});
  }
  return running;
}

void Worker::Impl::SendHello() {
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  Send(protocol::Make(Type::kHello, {{"worker", options.id},
                                     {"host", host},
                                     {"device", options.device},
                                     {"slots", options.slots},
                                     {"kinds", registry->Kinds()},
                                     {"build", "fleetcal/" + std::string(protocol::kProtocol)},
                                     {"draining", draining},
                                     {"running", RunningList()}}));
}

void Worker::Impl::SendHeartbeat() {
  Send(protocol::Make(Type::kHeartbeat, {{"running", RunningList()}, {"draining", draining}}));
}

void Worker::Impl::HandleMessage(const Message& m) {
  switch (m.type) {
    case Type::kWelcome:
    case Type::kHeartbeat:
      return;
    case Type::kAssign:
      return StartJob(m);
    case Type::kCancel: {
      // With an attempt: only that (stale) attempt; without: every attempt.
      std::string job = m.body.value("job", "");
      int attempt = m.body.value("attempt", -1);
      std::lock_guard<std::mutex> l(mu);
      for (auto& [key, s] : slots) {
        if (s.spec.job != job || (attempt >= 0 && s.spec.attempt != attempt) || s.dropped) continue;
        spdlog::info("worker {}: job {} attempt {} cancelled by the scheduler", options.id, job,
                     s.spec.attempt);
        s.ctx->Cancel();
        s.dropped = true;
      }
      return;
    }
    case Type::kAck: {
      std::string job = m.body["job"].get<std::string>();
      int attempt = m.body["attempt"].get<int>();
      std::lock_guard<std::mutex> l(mu);
      auto it = slots.find(Key(job, attempt));
      if (it != slots.end()) it->second.dropped = true;  // done: nothing more to send
      return;
    }
    case Type::kCredit: {
      std::string job = m.body["job"].get<std::string>();
      auto it = slots.find(Key(job, m.body["attempt"].get<int>()));  // I/O thread owns the map
      if (it == slots.end()) return;
      bool finished;
      {
        std::lock_guard<std::mutex> l(mu);
        finished = it->second.finished && !it->second.dropped;
      }
      if (finished) SendChunks(it->second, m.body);
      return;
    }
    case Type::kError:
      if (m.body["code"] == "hello_required") return SendHello();
      spdlog::warn("worker {}: scheduler says {}: {}", options.id, m.body["code"].get<std::string>(),
                   m.body["message"].get<std::string>());
      return;
    default:
      return;
  }
}

void Worker::Impl::StartJob(const Message& m) {
  JobSpec spec;
  spec.job = m.body["job"].get<std::string>();
  spec.attempt = m.body["attempt"].get<int>();
  spec.kind = m.body["kind"].get<std::string>();
  spec.scenes = m.body.value("scenes", std::vector<std::string>{});
  spec.spec = m.body["spec"];
  if (options.on_assign) options.on_assign(spec.job, spec.attempt);
  const std::string key = Key(spec.job, spec.attempt);
  std::lock_guard<std::mutex> l(mu);
  if (slots.count(key)) return;  // a duplicate ASSIGN
  std::string scratch = options.scratch_root + "/" + spec.job + ".a" + std::to_string(spec.attempt);
  Slot& s = slots[key];
  s.spec = std::move(spec);
  s.ctx = std::make_shared<Context>(scratch);
  if (draining) {
    // Should not happen (the scheduler knows we drain); hand it straight back.
    s.finished = true;
    s.status = Unavailable("worker " + options.id + " is shutting down");
    return;
  }
  s.thread = std::thread([this, key] { RunJob(key); });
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
      result = handler(spec, *ctx);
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

Status Worker::Impl::FetchInputs(JobSpec& spec) {
  if (!spec.spec.contains("inputs") || !spec.spec["inputs"].is_object()) return Status::Ok();
  for (auto& [kind, input] : spec.spec["inputs"].items()) {
    if (!input.is_object() || !input.contains("artifact")) continue;
    auto path = Fetch(input);
    if (!path.ok()) return path.status().WithContext("job " + spec.job + " input " + kind);
    input["path"] = *path;
  }
  return Status::Ok();
}

StatusOr<std::string> Worker::Impl::Fetch(const json& input) {
  if (!input["artifact"].is_number_integer() || !input.value("sha256", json()).is_string() ||
      !input.value("name", json()).is_string()) {
    return InvalidArgument("malformed input description " + input.dump());
  }
  const std::string sha = input["sha256"].get<std::string>();
  const std::string cache_dir = options.scratch_root + "/cache";
  const std::string path = cache_dir + "/" + sha + "-" +
                           std::filesystem::path(input["name"].get<std::string>()).filename().string();
  if (FileExists(path)) return path;  // written only after its checksum matched
  RETURN_IF_ERROR(MakeDirs(cache_dir));
  std::string bytes;
  try {
    zmq::socket_t s(context, zmq::socket_type::dealer);
    s.set(zmq::sockopt::linger, 0);
    s.set(zmq::sockopt::maxmsgsize, protocol::kMaxSocketMessageBytes);
    s.connect(options.connect);
    while (true) {
      Message req = protocol::Make(Type::kPull, {{"artifact", input["artifact"]},
                                                 {"offset", static_cast<int64_t>(bytes.size())}});
      RETURN_IF_ERROR(protocol::SendMessage(s, req, false));
      zmq::pollitem_t item{static_cast<void*>(s), 0, ZMQ_POLLIN, 0};
      if (zmq::poll(&item, 1, std::chrono::milliseconds(30'000)) <= 0) {
        return Unavailable("no answer from the scheduler while fetching artifact " +
                           input["artifact"].dump());
      }
      ASSIGN_OR_RETURN(Message reply,
                       protocol::RecvMessage(s, false, protocol::Direction::kFromScheduler));
      if (reply.type == Type::kError) {
        return Unavailable("fetching artifact " + input["artifact"].dump() + ": " +
                           reply.body["message"].get<std::string>());
      }
      if (reply.type != Type::kPull || reply.frames.size() != 1) {
        return Unavailable("unexpected reply while fetching an artifact");
      }
      bytes += reply.frames[0];
      if (reply.body.value("done", true)) break;
    }
  } catch (const zmq::error_t& e) {
    return Unavailable(std::string("fetching an artifact: ") + e.what());
  }
  if (Sha256Hex(bytes) != sha) return DataLoss("fetched artifact does not match " + sha);
  RETURN_IF_ERROR(WriteFileAtomic(path, bytes));
  return path;
}

void Worker::Impl::SendResult(Slot& s) {
  json body = {{"job", s.spec.job}, {"attempt", s.spec.attempt}, {"ok", s.status.ok()}};
  std::vector<std::string> frames;
  if (!s.status.ok()) {
    body["error"] = s.status.ToString();
    body["retryable"] = s.status.retryable();
  } else {
    json metrics = json::array();
    for (const auto& m : s.metrics) {
      json o = {{"name", m.name}, {"value", m.value}};
      if (!m.scene.empty()) o["scene"] = m.scene;
      if (!m.variant.empty()) o["variant"] = m.variant;
      metrics.push_back(o);
    }
    json arts = json::array();
    for (auto& a : s.artifacts) {
      a.sent_up_to = 0;  // a resend restarts the upload
      arts.push_back({{"name", a.art.name}, {"kind", a.art.kind}, {"sha256", a.sha256},
                      {"bytes", a.bytes}, {"inline", !a.chunked}, {"scenes", a.art.scenes}});
      if (!a.chunked) {
        if (!a.art.path.empty()) {
          auto bytes = ReadRange(a.art.path, 0, a.bytes);
          frames.push_back(bytes.ok() ? std::move(*bytes) : std::string());
        } else {
          frames.push_back(a.art.bytes);
        }
      }
    }
    body["metrics"] = metrics;
    body["artifacts"] = arts;
  }
  Send(protocol::Make(Type::kResult, body, std::move(frames)));
  s.result_sent = true;
  s.last_sent_ms = NowMs();
  if (options.on_result_sent) options.on_result_sent(s.spec.job, s.spec.attempt);
}

void Worker::Impl::SendChunks(Slot& s, const json& credit) {
  const std::string name = credit["name"].get<std::string>();
  const int64_t offset = credit["offset"].get<int64_t>();
  const int64_t limit_chunks = credit["chunks"].get<int64_t>();
  s.last_sent_ms = NowMs();  // an active upload is not resent from scratch
  for (auto& a : s.artifacts) {
    if (!a.chunked || a.art.name != name) continue;
    const int64_t chunk = static_cast<int64_t>(protocol::kChunkBytes);
    if (offset < a.sent_up_to - limit_chunks * chunk || offset > a.sent_up_to) {
      a.sent_up_to = offset;  // the scheduler restarted this artifact
    }
    int64_t end = std::min(a.bytes, offset + limit_chunks * chunk);
    while (a.sent_up_to < end) {
      int64_t len = std::min(chunk, a.bytes - a.sent_up_to);
      std::string data;
      if (!a.art.path.empty()) {
        auto r = ReadRange(a.art.path, a.sent_up_to, len);
        if (!r.ok()) {
          spdlog::error("worker {}: {}", options.id, r.status().ToString());
          return;
        }
        data = std::move(*r);
      } else {
        data = a.art.bytes.substr(static_cast<size_t>(a.sent_up_to), static_cast<size_t>(len));
      }
      Send(protocol::Make(Type::kChunk, {{"job", s.spec.job}, {"attempt", s.spec.attempt},
                                         {"name", name}, {"offset", a.sent_up_to}},
                          {std::move(data)}));
      a.sent_up_to += len;
    }
    return;
  }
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
        Send(protocol::Make(Type::kLog, {{"job", s.spec.job}, {"attempt", s.spec.attempt},
                                         {"lines", lines}}));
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

Status Worker::Impl::Run(const std::atomic<bool>& stop) {
  RETURN_IF_ERROR(options.Check());
  if (::pipe2(wake_pipe, O_NONBLOCK | O_CLOEXEC) != 0) return IoError("worker: pipe failed");
  RETURN_IF_ERROR(Connect());
  SendHello();
  spdlog::info("worker {}: connecting to {} ({} slots, device {}, kinds {})", options.id,
               options.connect, options.slots, options.device, json(registry->Kinds()).dump());
  int64_t drain_deadline = 0;
  next_beat_ms = NowMs() + options.heartbeat_ms;
  while (true) {
    int64_t now = NowMs();
    if (stop.load() && !draining) {
      draining = true;
      drain_deadline = now + options.drain_timeout_ms;
      spdlog::info("worker {}: draining: no new work, finishing {} jobs", options.id, slots.size());
      SendHeartbeat();
    }
    if (draining) {
      bool idle;
      {
        std::lock_guard<std::mutex> l(mu);
        idle = slots.empty();
      }
      if (idle || now >= drain_deadline) break;
    }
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
    Pump();
    now = NowMs();
    if (now >= next_beat_ms) {
      SendHeartbeat();
      next_beat_ms = now + options.heartbeat_ms;
    }
    if (now - last_heard_ms > options.liveness * options.heartbeat_ms) {
      // Paranoid Pirate: the scheduler is gone or the connection is dead.
      // Reconnect with a fresh socket after a growing, jittered pause; jobs
      // keep running meanwhile and are listed in the next HELLO.
      backoff_ms = backoff_ms == 0 ? options.reconnect_initial_ms
                                   : std::min(backoff_ms * 2, options.reconnect_max_ms);
      std::uniform_int_distribution<int64_t> jitter(0, backoff_ms / 4);
      int64_t pause = backoff_ms + jitter(rng);
      spdlog::warn("worker {}: no word from the scheduler for {} ms; reconnecting in {} ms",
                   options.id, now - last_heard_ms, pause);
      int64_t until = NowMs() + pause;
      while (NowMs() < until && !stop.load()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(std::min<int64_t>(50, pause)));
      }
      RETURN_IF_ERROR(Connect());
      SendHello();
      next_beat_ms = NowMs() + options.heartbeat_ms;
    }
  }
  // Drain over: what still runs is handed back by BYE (the scheduler requeues
  // it at once); handlers that ignore cancellation are left to process exit.
  std::vector<std::string> left;
  {
    std::lock_guard<std::mutex> l(mu);
    for (auto& [key, s] : slots) {
      s.ctx->Cancel();
      left.push_back(key);
    }
  }
  Send(protocol::Make(Type::kBye));
  for (const auto& key : left) {
    std::lock_guard<std::mutex> l(mu);
    auto it = slots.find(key);
    if (it != slots.end() && it->second.thread.joinable()) {
      if (it->second.finished) {
        it->second.thread.join();
      } else {
        it->second.thread.detach();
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
    // Detached handler threads find no slot when they return (see RunJob) only
    // if the map outlives them: it lives as long as the Worker.
  }
  socket->close();
  spdlog::info("worker {}: stopped", options.id);
  return Status::Ok();
}

}  // namespace fleetcal::worker
