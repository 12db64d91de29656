// The worker's side of the handshake against a scripted scheduler (a bare
// ROUTER on loopback): which refusals of a heartbeat it answers with HELLO.
#include <chrono>
#include <filesystem>
#include <optional>
#include <thread>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "common/clock.h"
#include "common/error_message.h"
#include "common/ids.h"
#include "common/protocol.h"
#include "worker/worker.h"

namespace fleetcal::worker {
namespace {

namespace fs = std::filesystem;
using protocol::Message;
using protocol::Type;

// The scheduler's side played by hand: a bare ROUTER on a free loopback port.
class ScriptedScheduler {
 public:
  ScriptedScheduler() {
    router_.set(zmq::sockopt::router_mandatory, 1);
    router_.bind("tcp://127.0.0.1:*");
  }
  std::string endpoint() { return router_.get(zmq::sockopt::last_endpoint); }
  // Sends `m` to the worker `to`.
  Status Send(Message m, const std::string& to = "w0") {
    m.identity = to;
    return protocol::SendMessage(router_, m, true);
  }
  // The next message from the worker within `ms`.
  std::optional<Message> Next(int ms) {
    zmq::pollitem_t item{static_cast<void*>(router_), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, std::chrono::milliseconds(ms));
    if (!(item.revents & ZMQ_POLLIN)) return std::nullopt;
    auto m = protocol::RecvMessage(router_, true, protocol::Direction::kToScheduler);
    EXPECT_TRUE(m.ok()) << m.status();
    if (!m.ok()) return std::nullopt;
    return *m;
  }
  // The next message of `type` within `tries` polls of 100 ms (others skipped).
  std::optional<Message> NextOf(Type type, int tries = 50) {
    for (int i = 0; i < tries; ++i) {
      auto m = Next(100);
      if (m && m->type == type) return m;
    }
    return std::nullopt;
  }

 private:
  zmq::context_t context_;
  zmq::socket_t router_{context_, zmq::socket_type::router};
};

class HandshakeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-handshake-" + RandomHex(4));
    WorkerOptions wo;
    wo.id = "w0";
    wo.connect = scheduler_.endpoint();
    wo.heartbeat_ms = 100;
    wo.liveness = 100;  // it never gives up on this scheduler during the test
    wo.drain_timeout_ms = 200;  // results nobody acknowledges do not hold up the stop
    wo.scratch_root = (dir_ / "w0").string();
    worker_ = std::make_unique<Worker>(wo, &registry_);
    thread_ = std::thread([this] { (void)worker_->Run(stop_); });
  }
  void TearDown() override {
    stop_ = true;
    thread_.join();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::optional<Message> Next(int ms) { return scheduler_.Next(ms); }
  std::optional<Message> NextOf(Type type, int tries = 50) { return scheduler_.NextOf(type, tries); }
  // Every message the worker sends during `ms`.
  std::vector<Message> During(int ms) {
    std::vector<Message> out;
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
    while (std::chrono::steady_clock::now() < end) {
      int left = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(
                                      end - std::chrono::steady_clock::now())
                                      .count());
      if (auto m = Next(std::max(left, 1))) out.push_back(*m);
    }
    return out;
  }
  void Refuse(int64_t beat) {
    ASSERT_TRUE(scheduler_.Send(protocol::ErrorMessage{"hello_required", "unknown worker; send HELLO", beat}
                                    .Encode())
                    .ok());
  }
  static int Hellos(const std::vector<Message>& ms) {
    int n = 0;
    for (const auto& m : ms) n += m.type == Type::kHello;
    return n;
  }

  fs::path dir_;
  ScriptedScheduler scheduler_;
  HandlerRegistry registry_;
  std::unique_ptr<Worker> worker_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

TEST_F(HandshakeTest, RefusedBeatsFromBeforeItsHelloGetOneHelloNotOneEach) {
  // A busy scheduler reads three beats before the worker's HELLO (or the
  // HELLO was lost) and refuses each. One HELLO answers them all: a second
  // one, read after the first one's assignments were sent, would list none
  // of them and the scheduler would requeue jobs the worker is running.
  std::vector<int64_t> beats;
  for (int i = 0; i < 100 && beats.size() < 3; ++i) {
    auto m = Next(100);
    if (m && m->type == Type::kHeartbeat) {
      ASSERT_TRUE(m->body.contains("beat")) << m->body.dump();
      beats.push_back(m->body["beat"].get<int64_t>());
    }
  }
  ASSERT_EQ(beats.size(), 3u) << "the worker did not beat";
  EXPECT_LT(beats[0], beats[1]);
  EXPECT_LT(beats[1], beats[2]);
  for (int64_t b : beats) Refuse(b);
  auto answered = During(600);
  EXPECT_EQ(Hellos(answered), 1);

  // A refusal of a beat from before that HELLO, arriving late, is not answered.
  Refuse(beats[0]);
  EXPECT_EQ(Hellos(During(400)), 0);

  // A beat sent after the HELLO and refused means the scheduler has lost the
  // worker (a restart): that one is answered.
  auto fresh = NextOf(Type::kHeartbeat);
  ASSERT_TRUE(fresh);
  Refuse(fresh->body["beat"].get<int64_t>());
  EXPECT_EQ(Hellos(During(400)), 1);
}

TEST_F(HandshakeTest, ARefusalWithoutABeatIsAlwaysAnswered) {
  // An older scheduler does not echo the beat: every refusal gets a HELLO.
  ASSERT_TRUE(NextOf(Type::kHeartbeat));
  for (int i = 0; i < 2; ++i) {
    Message refusal = protocol::ErrorMessage{"hello_required", "unknown worker; send HELLO"}.Encode();
    ASSERT_TRUE(scheduler_.Send(refusal).ok());
  }
  EXPECT_EQ(Hellos(During(500)), 2);
}

TEST_F(HandshakeTest, AHelloReportsTheHighestAssignSeqReceived) {
  // Before any ASSIGN the HELLO says nothing of it (the scheduler then
  // requeues whatever it held for this worker and the worker does not list).
  auto first = NextOf(Type::kHeartbeat);
  ASSERT_TRUE(first);
  const int64_t beat = first->body["beat"].get<int64_t>();
  Refuse(beat);
  auto hello = NextOf(Type::kHello, 20);
  ASSERT_TRUE(hello);
  EXPECT_FALSE(hello->body.contains("assigned_seq")) << hello->body.dump();
  for (int64_t seq : {int64_t{1'700'000'000'000'123}, int64_t{1'700'000'000'000'077}}) {
    Message assign = protocol::Make(Type::kAssign, {{"job", "j" + std::to_string(seq)},
                                                     {"attempt", 1},
                                                     {"kind", "none"},
                                                     {"seq", seq},
                                                     {"spec", nlohmann::json::object()}});
    ASSERT_TRUE(scheduler_.Send(assign).ok());
  }
  // A beat sent after both arrived, refused: the HELLO reports the higher seq.
  std::optional<int64_t> later;
  for (int i = 0; i < 50 && !later; ++i) {
    auto m = Next(100);
    if (m && m->type == Type::kHeartbeat && m->body["beat"].get<int64_t>() > beat + 1) {
      later = m->body["beat"].get<int64_t>();
    }
  }
  ASSERT_TRUE(later);
  Refuse(*later);
  hello = NextOf(Type::kHello, 20);
  ASSERT_TRUE(hello);
  EXPECT_EQ(hello->body.value("assigned_seq", int64_t{0}), int64_t{1'700'000'000'000'123});
}

TEST(StallTest, AHungHandlerIsLetGoAndTheWorkerStopsWithAnError) {
  // A handler that reports nothing for longer than the stall timeout: the
  // worker stops listing the job (the scheduler requeues it), says BYE and
  // returns an error naming it. (The handler does see the cancel that comes
  // with being let go, so no detached thread outlives the test: one that
  // never returns is detached and its worker state left to process exit.)
  // The worker's time is a fake clock the test moves: heartbeats come as it
  // moves, and the shipped 30-minute stall timeout passes in one step, with
  // no wait for it.
  const fs::path dir = fs::temp_directory_path() / ("fleetcal-stall-" + RandomHex(4));
  ScriptedScheduler scheduler;
  FakeClock clock;
  std::atomic<bool> release{false};
  HandlerRegistry reg;
  reg.Register("hang", [&release](const JobSpec&, JobContext& ctx) -> StatusOr<JobResult> {
    for (int i = 0; i < 3000 && !release.load() && !ctx.cancelled(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    return JobResult{};
  });
  WorkerOptions wo;
  wo.id = "w0";
  wo.connect = scheduler.endpoint();
  wo.clock = &clock;
  wo.heartbeat_ms = 100;
  wo.liveness = 1'000'000;  // the scripted scheduler says nothing: no reconnect however far the clock moves
  ASSERT_EQ(wo.stall_timeout_ms, 30 * 60'000);
  wo.scratch_root = (dir / "w0").string();
  Worker worker(wo, &reg);
  std::atomic<bool> stop{false};
  Status result;
  std::atomic<bool> returned{false};
  std::thread t([&] {
    result = worker.Run(stop);
    returned = true;
  });
  ASSERT_TRUE(scheduler.NextOf(Type::kHello));
  ASSERT_TRUE(scheduler.Send(protocol::Make(Type::kAssign, {{"job", "j1"}, {"attempt", 1}, {"kind", "hang"},
                                                            {"spec", {{"scenes", {"s"}}}}, {"seq", 1}}))
                  .ok());
  // The next heartbeat within `tries` steps of one heartbeat period each.
  auto next_beat = [&](int tries) -> std::optional<Message> {
    for (int i = 0; i < tries; ++i) {
      clock.Advance(wo.heartbeat_ms);
      for (auto m = scheduler.Next(50); m; m = scheduler.Next(0))
        if (m->type == Type::kHeartbeat) return m;
    }
    return std::nullopt;
  };
  auto lists_j1 = [](const Message& beat) {
    for (const auto& r : beat.body["running"])
      if (r["job"] == "j1") return true;
    return false;
  };
  bool listed = false;
  for (int i = 0; i < 50 && !listed; ++i) {
    auto beat = next_beat(5);
    listed = beat && lists_j1(*beat);
  }
  ASSERT_TRUE(listed) << "the job never ran";
  // A minute short of the timeout the job is still listed (the steps above
  // moved the clock by seconds at most); past it, it is not.
  clock.Advance(wo.stall_timeout_ms - 60'000);
  auto before = next_beat(5);
  ASSERT_TRUE(before);
  EXPECT_TRUE(lists_j1(*before)) << "let go before the stall timeout";
  EXPECT_FALSE(returned.load());
  clock.Advance(2 * 60'000);
  bool dropped = false, bye = false;
  for (int i = 0; i < 100 && !bye; ++i) {
    clock.Advance(wo.heartbeat_ms);
    for (auto m = scheduler.Next(50); m; m = scheduler.Next(0)) {
      if (m->type == Type::kHeartbeat && !lists_j1(*m)) dropped = true;
      bye |= m->type == Type::kBye;
    }
  }
  EXPECT_TRUE(dropped) << "the hung job stayed listed";
  EXPECT_TRUE(bye);
  for (int i = 0; i < 100 && !returned.load(); ++i) {
    clock.Advance(100);  // the cancel grace runs on the worker's clock
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(returned.load()) << "Run did not return";
  release = true;
  if (!returned.load()) stop = true;
  t.join();
  EXPECT_EQ(result.code(), StatusCode::kDeadlineExceeded) << result;
  EXPECT_NE(result.message().find("j1"), std::string::npos) << result;
  std::error_code ec;
  fs::remove_all(dir, ec);
}

}  // namespace
}  // namespace fleetcal::worker
