// Results that arrive too late, over the wire (and a worker's input fetch
// under a tight pull budget): a stale attempt's result and a
// result for a cancelled job are acknowledged (so the worker stops resending)
// and dropped, and the store keeps what it had. The late worker is a bare
// DEALER playing a worker; the job table's own tests (job_table_test.cc) cover
// the same rules without sockets.
#include <optional>

#include "scheduler/loop_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

// A worker spoken by hand: HELLO, RESULT, HEARTBEAT as the test says.
class HandWorker {
 public:
  HandWorker(const std::string& endpoint, const std::string& id) : id_(id) {
    sock_.set(zmq::sockopt::routing_id, id);
    sock_.set(zmq::sockopt::linger, 0);
    sock_.connect(endpoint);
  }
  void Send(protocol::Type t, json body) {
    ASSERT_TRUE(protocol::SendMessage(sock_, protocol::Make(t, std::move(body)), false).ok());
  }
  void Hello(json running = json::array()) {
    Send(protocol::Type::kHello, {{"worker", id_}, {"slots", 1}, {"prefetch", 0},
                                  {"kinds", {"short"}}, {"running", std::move(running)}});
  }
  void Beat(const std::string& job, int attempt) {
    Send(protocol::Type::kHeartbeat,
         {{"running", {{{"job", job}, {"attempt", attempt}, {"stage", "run"}, {"progress", 0.5}}}}});
  }
  // The result of `job` with one metric whose value marks who sent it.
  void Result(const std::string& job, int attempt, double marker) {
    Send(protocol::Type::kResult,
         {{"job", job}, {"attempt", attempt}, {"ok", true},
          {"metrics", {{{"scene", "s0"}, {"variant", "calibrated"}, {"name", "ate_m"}, {"value", marker}}}},
          {"artifacts", json::array()}});
  }
  // The next message of `type` within `ms` (others skipped).
  std::optional<protocol::Message> NextOf(protocol::Type type, int ms) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
    while (std::chrono::steady_clock::now() < end) {
      zmq::pollitem_t item{static_cast<void*>(sock_), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, std::chrono::milliseconds(50));
      if (!(item.revents & ZMQ_POLLIN)) continue;
      auto m = protocol::RecvMessage(sock_, false, protocol::Direction::kFromScheduler);
      if (m.ok() && m->type == type) return *m;
    }
    return std::nullopt;
  }

 private:
  std::string id_;
  zmq::context_t ctx_;
  zmq::socket_t sock_{ctx_, zmq::socket_type::dealer};
};

class LateResultTest : public LoopTest {
 protected:
  void Tune(SchedulerOptions& o) override {
    o.lease_ms = 600;  // the silent hand worker loses its job quickly
    o.backoff_base_ms = 50;
  }
  std::vector<storage::MetricRecord> StoredMetrics(const std::string& run) {
    storage::StoreOptions so;
    so.path = (dir_ / "t.db").string();
    so.read_only = true;
    auto store = storage::Store::Open(so);
    EXPECT_TRUE(store.ok()) << store.status();
    if (!store.ok()) return {};
    auto m = (*store)->ListMetrics(run);
    EXPECT_TRUE(m.ok()) << m.status();
    return m.ok() ? *m : std::vector<storage::MetricRecord>{};
  }
};

TEST_F(LateResultTest, AStaleAttemptsResultIsAckedAndDroppedAndTheStoreKeepsTheCurrentOne) {
  HandWorker ghost(scheduler_->endpoint(), "ghost");
  ghost.Hello();
  std::string run = Submit("short", 1);
  auto assign = ghost.NextOf(protocol::Type::kAssign, 5000);
  ASSERT_TRUE(assign) << "the hand worker got no job";
  const std::string job = assign->body["job"];
  ASSERT_EQ(assign->body["attempt"], 1);
  // The ghost goes silent (a partition): its lease expires, the job is
  // requeued as attempt 2 and a real worker runs it.
  HandlerRegistry reg;
  reg.Register("short", [](const JobSpec& spec, JobContext&) -> StatusOr<JobResult> {
    JobResult r;
    r.metrics.push_back({spec.scenes[0], "calibrated", "ate_m", 2.0});
    return r;
  });
  StartWorker(&reg);
  json b = WaitRun(run);
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  ASSERT_EQ(b["jobs"][0]["attempt"], 2) << b.dump();
  // The partition heals: the ghost reconnects and delivers attempt 1.
  ghost.Hello({{{"job", job}, {"attempt", 1}, {"stage", "upload"}, {"progress", 1.0}}});
  ghost.Result(job, 1, 1.0);
  auto ack = ghost.NextOf(protocol::Type::kAck, 5000);
  ASSERT_TRUE(ack) << "a stale result must still be acknowledged, or the worker resends forever";
  EXPECT_EQ(ack->body["job"], job);
  EXPECT_EQ(ack->body["attempt"], 1);
  // Nothing changed: still attempt 2's result, once.
  b = WaitRun(run);
  EXPECT_EQ(b["jobs"][0]["state"], "succeeded");
  EXPECT_EQ(b["jobs"][0]["attempt"], 2);
  auto metrics = StoredMetrics(run);
  ASSERT_EQ(metrics.size(), 1u);
  EXPECT_EQ(metrics[0].value, 2.0);
}

TEST_F(LateResultTest, ACancelWinsOverALateResult) {
  HandWorker ghost(scheduler_->endpoint(), "ghost");
  ghost.Hello();
  std::string run = Submit("short", 1);
  auto assign = ghost.NextOf(protocol::Type::kAssign, 5000);
  ASSERT_TRUE(assign);
  const std::string job = assign->body["job"];
  ghost.Beat(job, 1);
  auto cancelled = Ask(protocol::Type::kCancel, {{"id", job}});
  ASSERT_TRUE(cancelled.ok()) << cancelled.status();
  EXPECT_EQ(cancelled->body["cancelled"], 1);
  ASSERT_TRUE(ghost.NextOf(protocol::Type::kCancel, 5000)) << "the worker was not told";
  // It finished anyway, just before it read the CANCEL.
  ghost.Result(job, 1, 1.0);
  auto ack = ghost.NextOf(protocol::Type::kAck, 5000);
  ASSERT_TRUE(ack);
  EXPECT_EQ(ack->body["job"], job);
  json b = WaitRun(run);
  EXPECT_EQ(b["jobs"][0]["state"], "cancelled") << b.dump();
  EXPECT_TRUE(StoredMetrics(run).empty());
}

class TightPullBudgetTest : public LoopTest {
 protected:
  void Tune(SchedulerOptions& o) override {
    o.client_pull_bytes_per_s = 2 << 20;  // 2 MiB/s
    o.client_pull_burst_bytes = 256 << 10;  // one chunk
  }
};

TEST_F(TightPullBudgetTest, AWorkerFetchingItsInputWaitsOutRateLimitedReplies) {
  // A 1.5 MB adapter, then its evaluate job: the worker fetches it past the
  // byte budget's burst, is told rate_limited several times, and still gets
  // every byte (it waits and asks again rather than failing the job).
  std::string big(1'500'000, 'b');
  for (size_t i = 0; i < big.size(); i += 1000) big[i] = static_cast<char>(i / 1000);
  HandlerRegistry reg;
  RegisterAdapterWriter(&reg, "big", big);
  std::atomic<bool> intact{false};
  reg.Register("check", [&](const JobSpec& spec, JobContext&) -> StatusOr<JobResult> {
    std::ifstream in(spec.spec["inputs"]["adapter"]["path"].get<std::string>(), std::ios::binary);
    std::string got((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    intact = got == big;
    return JobResult{};
  });
  StartWorker(&reg);
  json segs = {{{"scene", "s0"}, {"path", "/x"}}};
  auto r = Ask(protocol::Type::kSubmit, {{"segments", segs}, {"kinds", {{"calibrate", "big"}, {"evaluate", "check"}}}});
  ASSERT_TRUE(r.ok()) << r.status();
  json b = WaitRun(r->body["run"].get<std::string>());
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  EXPECT_TRUE(intact.load());
}

}  // namespace
}  // namespace fleetcal::scheduler
