// Internals of the worker shared by its source files: the job context a
// handler reports through, the per-attempt slots, and Worker::Impl.
#pragma once

#include "worker/worker.h"

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <deque>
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
#include "common/credit_message.h"
#include "common/protocol.h"
#include "common/running_entry.h"
#include "common/sha256.h"

namespace fleetcal::worker {

using nlohmann::json;
using protocol::Message;
using protocol::Type;

namespace internal {

inline std::string Key(const std::string& job, int attempt) {
  return job + "#" + std::to_string(attempt);
}

// On drain: how long cancelled handlers get to return before being detached.
inline constexpr int64_t kCancelGraceMs = 3000;

// What a running handler reports; read by the I/O thread for heartbeats.
class Context : public JobContext {
 public:
  Context(std::string scratch, const Clock* clock)
      : scratch_(std::move(scratch)), clock_(clock), alive_ms_(clock->NowMs()) {}
  void Progress(const std::string& stage, double fraction) override {
    alive_ms_ = clock_->NowMs();
    std::lock_guard<std::mutex> l(mu_);
    stage_ = stage;
    fraction_ = fraction;
  }
  void Log(const std::string& line) override {
    alive_ms_ = clock_->NowMs();
    std::lock_guard<std::mutex> l(mu_);
    if (lines_.size() < 10'000) lines_.push_back(line);
  }
  // When the handler last reported (or the context was made).
  int64_t LastAliveMs() const { return alive_ms_.load(); }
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
  const Clock* clock_;
  std::atomic<bool> cancelled_{false};
  std::atomic<int64_t> alive_ms_;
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
  bool started = false;   // its thread runs or ran (false: prefetched, waiting for a slot)
  bool finished = false;  // the handler returned (guarded by Impl::mu)
  bool dropped = false;   // cancelled (or hung): its result is not sent
  bool hung = false;      // let go by the stall watchdog
  Status status;          // when the handler failed
  std::vector<JobMetric> metrics;
  std::vector<OutArtifact> artifacts;
  // Upload state (I/O thread only).
  bool result_sent = false;
  int64_t last_sent_ms = 0;
};

// Reads [offset, offset + len) of an artifact file being uploaded.
StatusOr<std::string> ReadRange(const std::string& path, int64_t offset, int64_t len);

}  // namespace internal
using namespace internal;

struct Worker::Impl {
  Impl(WorkerOptions o, const HandlerRegistry* r) : options(std::move(o)), registry(r) {
    if (!options.clock) options.clock = &DefaultSteadyClock();
    if (options.id.empty()) options.id = DefaultWorkerId();
    if (options.scratch_root.empty()) {
      const char* tmp = std::getenv("TMPDIR");
      options.scratch_root = std::string(tmp && *tmp ? tmp : "/tmp") + "/fleetcal-" + options.id;
    }
  }

  // Run's stages, in the order of one loop iteration (Start before, HandBack after).
  Status Run(const std::atomic<bool>& stop);
  Status Start();  // options checked, wake pipe, socket, HELLO
  // On stop or a hung handler: no new starts, a deadline for the running ones.
  void DrainIfAsked(const std::atomic<bool>& stop, int64_t now);
  bool DrainOver(int64_t now);              // only unstarted or hung jobs left, or the deadline passed
  Status PollAndHandle(int64_t now);        // waits until the next beat at most; handles what came
  void BeatIfDue(int64_t now);
  Status ReconnectIfSilent(const std::atomic<bool>& stop, int64_t now);  // the scheduler gone: a new socket
  void HandBack();                          // BYE, cancel, join or detach, clean the scratch folders
  Status Connect();
  int64_t NowMs() const { return options.clock->NowMs(); }
  void SendHello();
  void SendHeartbeat();
  void Send(const Message& m);
  void HandleMessage(const Message& m);
  void StartJob(const Message& m);
  void RunJob(const std::string& job);  // compute thread
  void StartThread(const std::string& key, Slot& s);  // mu held
  void StartWaiting();                                  // mu held: fill free slots
  // Inputs of a job (an evaluate job's adapter): fetched by artifact id over a
  // connection of the compute thread, checksum-verified, cached by SHA-256.
  Status FetchInputs(JobSpec& spec);
  StatusOr<std::string> Fetch(const json& input);
  void Pump();                           // finished jobs -> results, logs
  void SendResult(Slot& s);
  void SendChunks(Slot& s, const protocol::CreditMessage& credit);
  void Finish(const std::string& job);  // join, clean, forget
  void Wake();
  std::vector<protocol::RunningEntry> RunningList();
  // Started handlers silent past the stall timeout: dropped, cancelled and
  // named (mu not held). Returns the first one's job id, or "".
  std::string LetGoOfHungHandlers(int64_t now);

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
  std::deque<std::string> waiting;  // prefetched slots in arrival order (mu)
  int active = 0;                   // started slots whose handler runs (mu)
  bool no_new_starts = false;       // draining: waiting slots stay unstarted (mu)

  bool draining = false;
  int64_t drain_deadline_ms = 0;  // while draining
  std::string hung_job;           // set once the stall watchdog let a job go
  int detached_threads = 0;  // drain: handlers that ignored cancellation
  int64_t last_heard_ms = 0;
  int64_t next_beat_ms = 0;
  int64_t backoff_ms = 0;
  // Heartbeats are numbered; a HELLO remembers the last number sent before
  // it. The scheduler's hello_required names the beat it refused: one sent
  // before our latest HELLO is answered by that HELLO already (a second one
  // would list the jobs held before the first one's assignments arrived, and
  // the scheduler would requeue jobs this worker is running).
  int64_t beats_sent = 0;
  int64_t hello_after_beat = 0;
  // The highest ASSIGN seq received (0: none yet, e.g. a fresh process). A
  // HELLO reports it, so the scheduler does not requeue jobs whose ASSIGN
  // crossed the HELLO on the wire.
  int64_t assigned_seq = 0;
};

}  // namespace fleetcal::worker
