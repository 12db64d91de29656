// Clients that misbehave towards the scheduler's loop: one over its request
// budget, and clients that flood STATUS or PULL without reading the replies.
// Dispatch goes on and the scheduler's memory stays within what its own queue
// and batch limits allow.
#include <limits>

#include "scheduler/loop_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

// Resident memory of this process, bytes (0 where /proc is missing).
int64_t ResidentBytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stoll(line.substr(6)) * 1024;
  }
  return 0;
}

// A raw client socket that sends requests without waiting for replies.
class RawClient {
 public:
  explicit RawClient(const std::string& endpoint) : sock_(ctx_, zmq::socket_type::dealer) {
    sock_.set(zmq::sockopt::linger, 0);
    // It queues at most one reply of its own: the replies it does not read
    // wait in the scheduler's send queue, which the flood tests measure. Its
    // own queue, in this process too, would add up to another 1,000 (the
    // default mark) to their figures, memory no scheduler holds.
    sock_.set(zmq::sockopt::rcvhwm, 1);
    sock_.connect(endpoint);
  }
  // False when our queue is full (the scheduler's receive side is too).
  bool Send(const protocol::Message& m) {
    auto frames = protocol::Encode(m, false);
    for (size_t i = 0; i < frames.size(); ++i) {
      auto sent = sock_.send(zmq::buffer(frames[i]),
                             (i + 1 < frames.size() ? zmq::send_flags::sndmore
                                                    : zmq::send_flags::none) |
                                 zmq::send_flags::dontwait);
      if (!sent) return false;  // only the first frame can meet a full queue
    }
    return true;
  }
  // Replies until `want` arrived or none did for `quiet_ms`: {ok replies,
  // rate_limited errors}.
  std::pair<int, int> Drain(int quiet_ms, int want = std::numeric_limits<int>::max()) {
    int ok = 0, limited = 0;
    while (ok + limited < want) {
      zmq::pollitem_t item{static_cast<void*>(sock_), 0, ZMQ_POLLIN, 0};
      if (zmq::poll(&item, 1, std::chrono::milliseconds(quiet_ms)) == 0) break;
      auto r = protocol::RecvMessage(sock_, false, protocol::Direction::kFromScheduler, nullptr);
      if (!r.ok()) continue;
      if (r->type == protocol::Type::kError) {
        limited += r->body.value("code", "") == "rate_limited";
      } else {
        ++ok;
      }
    }
    return {ok, limited};
  }

 private:
  zmq::context_t ctx_{1};
  zmq::socket_t sock_;
};

class SmallBudgetTest : public LoopTest {
 protected:
  void Tune(SchedulerOptions& o) override {
    o.client_requests_per_s = 10;
    o.client_request_burst = 100;
  }
};

TEST_F(SmallBudgetTest, ClientOverItsRequestBudgetGetsRateLimitedRepliesAndOthersAreServed) {
  std::string run = Submit("none", 3);  // no worker takes kind "none": the run stays active
  RawClient flood(scheduler_->endpoint());
  const protocol::Message status = protocol::Make(protocol::Type::kStatus, {{"run", run}});
  int ok = 0, limited = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int batch = 0; batch < 6; ++batch) {
    for (int i = 0; i < 50; ++i) ASSERT_TRUE(flood.Send(status));
    auto [o, l] = flood.Drain(100);  // paces the batches: the budget refills meanwhile
    ok += o;
    limited += l;
  }
  // The replies a busy machine had not sent within a batch's 100 ms of quiet.
  auto [late_ok, late_limited] = flood.Drain(10'000, 300 - ok - limited);
  ok += late_ok;
  limited += late_limited;
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // The burst of 100 answered in full, plus 10 a second refilled; the rest
  // refused cheaply; every request got exactly one reply.
  EXPECT_EQ(ok + limited, 300);
  EXPECT_GE(ok, 100);
  EXPECT_LE(ok, 100 + static_cast<int>(10 * secs) + 1) << secs << " s";
  // Another client has its own budget.
  auto r = Ask(protocol::Type::kStatus, {{"run", run}});
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->body["run"], run);
}

// The loop fixture under a name of this file's own (gtest needs one fixture
// class per suite name, and the fixture header's LoopTest is per file).
class ClientFloodTest : public LoopTest {};

// A client on its own thread that sends `request` as fast as the scheduler
// takes it and never reads a reply; counts what it sent.
class Flooder {
 public:
  Flooder(const std::string& endpoint, protocol::Message request)
      : thread_([this, endpoint, request = std::move(request)] {
          RawClient flood(endpoint);
          while (!stop_.load()) {
            if (flood.Send(request)) {
              ++sent_;
            } else {
              std::this_thread::sleep_for(std::chrono::microseconds(100));
            }
          }
        }) {}
  ~Flooder() { Stop(); }
  // Waits until `n` requests went out and `min_ms` passed; how many went
  // out. However slowly a loaded machine lets the flood go, it waits; it
  // gives up only when none went out for 30 s (the scheduler stopped reading).
  int64_t WaitForSent(int64_t n, int64_t min_ms = 0) {
    using Clock = std::chrono::steady_clock;
    const auto min_end = Clock::now() + std::chrono::milliseconds(min_ms);
    int64_t seen = sent_.load();
    auto seen_at = Clock::now();
    while (sent_.load() < n || Clock::now() < min_end) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      if (sent_.load() != seen) {
        seen = sent_.load();
        seen_at = Clock::now();
      } else if (Clock::now() - seen_at > std::chrono::seconds(30)) {
        break;
      }
    }
    return sent_.load();
  }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }

 private:
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> sent_{0};
  std::thread thread_;
};

// What a client that floods requests and never reads may make the
// scheduler hold, from its options and the reply the flood gets in full,
// rather than from the requests.
struct FloodMemoryModel {
  FloodMemoryModel(const SchedulerOptions& options, const protocol::Message& full_reply) {
    // Each reply adds 8 KiB for allocation headers and the partly used pages
    // at the ends of its buffers.
    constexpr int64_t kPerReplySlack = 8 << 10;
    int64_t encoded = 0, frames = 0;
    for (const auto& f : protocol::Encode(full_reply, true)) {
      encoded += static_cast<int64_t>(f.size());
    }
    for (const auto& f : full_reply.frames) frames += static_cast<int64_t>(f.size());
    // nlohmann::json holds each value in 16 bytes and each object member in
    // a map node of about 100: a body takes up to 8 bytes of memory per byte
    // of its text (a 40-job run's status: 85 KB for 12 KB).
    const int64_t built = frames + 8 * static_cast<int64_t>(full_reply.body.dump().size());
    queued_reply_bytes = encoded + kPerReplySlack;
    queue_bytes = options.hwm * queued_reply_bytes;
    batch_bytes = kMessagesPerIteration * (built + kPerReplySlack);
  }
  // A full reply as it waits in the send queue: encoded.
  int64_t queued_reply_bytes;
  // The send queue to that client: the high-water mark, in such replies.
  int64_t queue_bytes;
  // The replies one loop iteration builds and holds until it sends them,
  // when the full queue drops them: those to kMessagesPerIteration requests
  // at most. The budgets make most of them small rate_limited errors (they
  // let through 1,000 statuses at once and 1,000 a second, 512 slices at
  // once and 1,024 a second), so where the machine is fast a flood's batches
  // stay well below this; a loaded one, its iterations long, brings them to
  // it (the PULL flood: 84 MB unloaded, 187 MB loaded, which is the queue's
  // 1,000 slices and 2,000 more).
  int64_t batch_bytes;
  // The rest of the process meanwhile: the 40-job run through the store
  // (SQLite's page cache is 2 MiB a connection), the workers and the test's
  // own clients, the errors of a batch. That measured about 3 MB.
  static constexpr int64_t kRestOfProcessBytes = int64_t{16} << 20;
  // AddressSanitizer's quarantine keeps up to 256 MB of freed memory
  // resident, filling as the flood goes.
  static constexpr int64_t kQuarantineBytes = kUnderAddressSanitizer ? int64_t{256} << 20 : 0;
  // How much two samples with the queue full may differ by: a larger batch.
  int64_t level_off_bytes() const { return batch_bytes + kRestOfProcessBytes + kQuarantineBytes; }
  int64_t ceiling_bytes() const { return queue_bytes + level_off_bytes(); }
  // How far apart the marks are, so that a queue that kept its replies would
  // grow past level_off_bytes, and half as much again: in requests (a
  // machine too slow for the budget to bind answers each in full), and in
  // milliseconds for the budget's `full_replies_per_s` (where it binds).
  int64_t mark_requests() const { return 3 * level_off_bytes() / (2 * queued_reply_bytes); }
  int64_t mark_ms(double full_replies_per_s) const {
    return static_cast<int64_t>(1000.0 * static_cast<double>(mark_requests()) / full_replies_per_s);
  }
};

// This process's resident memory when the flood had sent `sent` requests.
// It keeps the peak of what the process held: glibc keeps a batch's freed
// memory in the scheduler thread's arena for the next batch rather than
// give it back to the system, so the figure levels off at the queue and the
// largest batch so far.
struct FloodSample {
  int64_t sent;
  int64_t resident;
};

FloodSample SampleFlood(int64_t sent) { return {sent, ResidentBytes()}; }

// Prints the samples of the flood named `flood` (before it, and at two marks
// with the queue full) and checks them against `model`.
void ExpectFloodMemoryBounded(const std::string& flood, const FloodMemoryModel& model,
                              const FloodSample& before, const FloodSample& a,
                              const FloodSample& b) {
  auto mb = [](int64_t bytes) { return std::to_string(bytes >> 20) + " MB"; };
  const std::string figures =
      flood + " flood: resident memory +" + mb(a.resident - before.resident) + " after " +
      std::to_string(a.sent) + " requests, +" + mb(b.resident - before.resident) + " after " +
      std::to_string(b.sent) + " (ceiling " + mb(model.ceiling_bytes()) + ": queue " +
      mb(model.queue_bytes) + ", batch " + mb(model.batch_bytes) + ")";
  std::cout << figures << "\n";
  // It levels off: the queue is as full at both marks, so they differ by a
  // larger batch at most, where a queue that kept its replies would grow by
  // every full one the budget let through between them.
  EXPECT_LT(b.resident - a.resident, model.level_off_bytes()) << figures;
  // Under the sanitizer its quarantine, shadow and redzones add to what is
  // held: no ceiling there.
  if (!kUnderAddressSanitizer) {
    EXPECT_LT(b.resident - before.resident, model.ceiling_bytes()) << figures;
  }
}

TEST_F(ClientFloodTest, ClientFloodingStatusWithoutReadingNeitherStallsDispatchNorGrowsMemory) {
  if (kUnderAddressSanitizer) {
    // 1,000 full run statuses a second, built and encoded by a Debug ASan
    // scheduler, leave its status replies to the test's own client too slow
    // to finish within the ctest timeout (it timed out at 600 s): this test
    // measures the release build. The PULL flood below runs under ASan.
    GTEST_SKIP() << "measures the scheduler's speed under a flood; not meaningful under ASan";
  }
  std::atomic<int> runs{0};
  HandlerRegistry reg;
  reg.Register("short", [&runs](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ++runs;
    return JobResult{};
  });
  StartWorker(&reg, 2);
  std::string run = Submit("short", 40);
  const FloodSample before = SampleFlood(0);
  Flooder flood(scheduler_->endpoint(), protocol::Make(protocol::Type::kStatus, {{"run", run}}));
  json b = WaitRun(run);
  // A full reply is the run's status (the finished run's is the largest).
  const FloodMemoryModel model(options_, protocol::Make(protocol::Type::kStatus, b));
  // The flood goes on: what the scheduler holds for the client must level
  // off (replies past the high-water mark are dropped, requests past the
  // budget answered with a small error), not grow with the requests. The
  // marks are counted in requests, not seconds, so that a loaded machine
  // (a slower flood) measures the same thing: from 5,000 requests on, the
  // budget's burst and the high-water mark (1,000 each) are used up. They
  // are not held apart in time as well, as the PULL flood's are: at the
  // budget's 1,000 statuses a second that would take 16 s, and the send
  // queue's bound, the same for every reply, shows sooner there.
  const FloodSample at_a = SampleFlood(flood.WaitForSent(5'000));
  const FloodSample at_b = SampleFlood(flood.WaitForSent(at_a.sent + model.mark_requests()));
  flood.Stop();
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  EXPECT_EQ(runs.load(), 40);
  ASSERT_GE(at_a.sent, 5'000) << "the scheduler stopped taking the flood's requests";
  ASSERT_GE(at_b.sent - at_a.sent, model.mark_requests())
      << "the scheduler stopped taking the flood's requests";
  // A queue of 100,000 messages and no request budget hold a status for each
  // request: 528 MB at the first mark, then 180 MB more over 25,500 requests.
  ExpectFloodMemoryBounded("STATUS", model, before, at_a, at_b);
}

TEST_F(ClientFloodTest, ClientFloodingPullWithoutReadingNeitherStallsDispatchNorGrowsMemory) {
  // A 3 MB adapter in the store, then a client that asks for its bytes as
  // fast as it can and never reads, while a 40-job run goes through. Each
  // PULL reply carries up to a chunk of bytes, so what the scheduler may hold
  // for that client is bounded by the high-water mark (messages) times the
  // chunk, and the bytes it reads from disk for it by the pull budget.
  std::string big(3'000'000, 'a');
  for (size_t i = 0; i < big.size(); i += 4096) big[i] = static_cast<char>(i >> 12);
  std::atomic<int> runs{0};
  HandlerRegistry reg;
  RegisterAdapterWriter(&reg, "big", big);
  reg.Register("short", [&runs](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ++runs;
    return JobResult{};
  });
  StartWorker(&reg, 2);
  ASSERT_EQ(WaitRun(Submit("big", 1))["state"], "succeeded");
  auto first = Ask(protocol::Type::kPull, {{"scene", "s0"}});  // what the flood asks for
  ASSERT_TRUE(first.ok()) << first.status();
  ASSERT_EQ(first->frames.size(), 1u);
  ASSERT_EQ(first->frames[0].size(), protocol::kPullChunkBytes) << "a reply carries one slice";
  std::string run = Submit("short", 40);
  const FloodSample before = SampleFlood(0);
  Flooder flood(scheduler_->endpoint(), protocol::Make(protocol::Type::kPull, {{"scene", "s0"}}));
  json b = WaitRun(run);
  // A full reply is `first`: a slice and its body. The pull budget lets
  // through 1,024 a second.
  const FloodMemoryModel model(options_, *first);
  const double slices_per_s =
      options_.client_pull_bytes_per_s / static_cast<double>(protocol::kPullChunkBytes);
  const FloodSample at_a = SampleFlood(flood.WaitForSent(3'000));
  const FloodSample at_b = SampleFlood(
      flood.WaitForSent(at_a.sent + model.mark_requests(), model.mark_ms(slices_per_s)));
  flood.Stop();
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  EXPECT_EQ(runs.load(), 40);
  ASSERT_GE(at_b.sent - at_a.sent, model.mark_requests())
      << "the scheduler stopped taking the flood's requests";
  // Replies of 1 MiB slices and no byte budget make the same flood grow the
  // process by 3.6 GB.
  ExpectFloodMemoryBounded("PULL", model, before, at_a, at_b);
  // A well-behaved client still pulls the whole adapter, intact.
  auto c = Client::Connect(scheduler_->endpoint(), 10'000);
  ASSERT_TRUE(c.ok()) << c.status();
  std::string got;
  json req = {{"scene", "s0"}};
  for (;;) {
    req["offset"] = static_cast<int64_t>(got.size());
    auto r = (*c)->Request(protocol::Make(protocol::Type::kPull, req));
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_EQ(r->frames.size(), 1u);
    got += r->frames[0];
    if (r->body.value("done", true)) break;
  }
  EXPECT_EQ(Sha256Hex(got), Sha256Hex(big));
}

}  // namespace
}  // namespace fleetcal::scheduler
