// The scheduler's loop in-process on loopback with an in-process worker:
// chunked uploads under credit, malformed traffic, cancel of a running job.
#include "scheduler/loop_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

TEST_F(LoopTest, LargeArtifactTravelsInChunksAndIsStoredIntact) {
  // 1.3 MB from a file (chunked) and a small one in memory (inline).
  std::string big;
  for (uint32_t i = 0; i < 1300000u; ++i) big.push_back(static_cast<char>((i * 7919u) >> 3));
  HandlerRegistry reg;
  reg.Register("big", [&big](const JobSpec& spec, JobContext& ctx) -> StatusOr<JobResult> {
    std::string path = ctx.scratch_dir() + "/adapter.safetensors";
    std::ofstream(path, std::ios::binary) << big;
    JobResult r;
    r.artifacts.push_back({"adapter", "adapter.safetensors", "", path, spec.scenes});
    r.artifacts.push_back({"diagnostics", "diag.json", "{\"ok\":true}", "", {}});
    r.metrics.push_back({spec.scenes[0], "calibrated", "ate_m", 0.25});
    return r;
  });
  StartWorker(&reg);
  std::string run = Submit("big", 2);
  json b = WaitRun(run);
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  auto pulled = Ask(protocol::Type::kPull, {{"scene", "s1"}});
  ASSERT_TRUE(pulled.ok()) << pulled.status();
  EXPECT_EQ(pulled->body["artifact"]["sha256"], Sha256Hex(big));
  EXPECT_EQ(pulled->body["artifact"]["bytes"], big.size());
  // The first chunk of the pull is the file's beginning.
  EXPECT_EQ(pulled->frames[0], big.substr(0, pulled->frames[0].size()));
}

class OneUploadAtATimeTest : public LoopTest {
 protected:
  void Tune(SchedulerOptions& o) override { o.max_active_uploads = 1; }
};

TEST_F(OneUploadAtATimeTest, ResultsFinishingTogetherUploadInTurnAndAllArrive) {
  // Six results finish at once; only one upload holds credit at a time, the
  // others wait their turn, and every adapter arrives intact (each differs).
  HandlerRegistry reg;
  reg.Register("big", [](const JobSpec& spec, JobContext& ctx) -> StatusOr<JobResult> {
    std::string bytes(700'000, 'x');
    bytes.replace(0, spec.job.size(), spec.job);
    std::string path = ctx.scratch_dir() + "/adapter.safetensors";
    std::ofstream(path, std::ios::binary) << bytes;
    JobResult r;
    r.artifacts.push_back({"adapter", "adapter.safetensors", "", path, spec.scenes});
    return r;
  });
  StartWorker(&reg, 6);
  std::string run = Submit("big", 6);
  json b = WaitRun(run);
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  for (const auto& j : b["jobs"]) {
    std::string expected(700'000, 'x');
    expected.replace(0, j["id"].get<std::string>().size(), j["id"].get<std::string>());
    auto pulled = Ask(protocol::Type::kPull, {{"scene", j["scenes"][0]}});
    ASSERT_TRUE(pulled.ok()) << pulled.status();
    EXPECT_EQ(pulled->body["artifact"]["sha256"], Sha256Hex(expected)) << j.dump();
  }
  size_t spooled_left = 0;
  for (auto& e : fs::directory_iterator(dir_ / "t.db.blobs" / "spool")) {
    (void)e;
    ++spooled_left;
  }
  EXPECT_EQ(spooled_left, 0u);
}

TEST_F(LoopTest, MalformedTrafficIsAnsweredAndChangesNothing) {
  zmq::context_t ctx;
  zmq::socket_t s(ctx, zmq::socket_type::dealer);
  s.set(zmq::sockopt::linger, 0);
  s.connect(scheduler_->endpoint());
  // Each with what the ERROR reply must say: the codec's refusal, or for a
  // type with a message struct its handler's decoding, which names the field.
  const std::vector<std::pair<std::vector<std::string>, std::string>> bad = {
      {{"garbage"}, "needs protocol, type and body"},
      {{"fleetcal/9", "HELLO", "{}"}, "wrong protocol version"},
      {{"fleetcal/1", "HELLO", "{not json"}, "not valid JSON"},
      {{"fleetcal/1", "NOPE", "{}"}, "unknown message type"},
      {{"fleetcal/1", "RESULT", R"({"job":1})"}, "RESULT: field 'job' must be a string"},
      {{"fleetcal/1", "HELLO", R"({"worker":"w","slots":"2"})"}, "HELLO: field 'slots' must be an integer"},
      {{"fleetcal/1", "HEARTBEAT", R"({"running":[{"job":"j"}]})"}, "running[0]: missing field 'attempt'"},
      {{"fleetcal/1", "LOG", R"({"job":"j","attempt":1})"}, "LOG: missing field 'lines'"},
      {{"fleetcal/1", "CHUNK", R"({"job":"j","attempt":1,"name":"a","offset":-1})", "x"},
       "CHUNK: field 'offset' must not be negative"},
      {{"fleetcal/1", "ERROR", R"({"code":"c"})"}, "ERROR: missing field 'message'"},
  };
  for (const auto& [frames, error] : bad) {
    for (size_t i = 0; i < frames.size(); ++i) {
      s.send(zmq::buffer(frames[i]),
             i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
    }
    zmq::pollitem_t item{static_cast<void*>(s), 0, ZMQ_POLLIN, 0};
    ASSERT_EQ(zmq::poll(&item, 1, std::chrono::milliseconds(3000)), 1);
    auto reply = protocol::RecvMessage(s, false, protocol::Direction::kFromScheduler);
    ASSERT_TRUE(reply.ok()) << reply.status();
    ASSERT_EQ(reply->type, protocol::Type::kError) << frames[0];
    EXPECT_EQ(reply->body["code"], "bad_request") << reply->body.dump();
    EXPECT_NE(reply->body["message"].get<std::string>().find(error), std::string::npos)
        << reply->body.dump();
  }
  // Still serving, and nothing was stored; the malformed HELLO registered
  // no worker.
  auto st = Ask(protocol::Type::kStatus, json::object());
  ASSERT_TRUE(st.ok()) << st.status();
  EXPECT_TRUE(st->body["runs"].empty());
  EXPECT_TRUE(st->body["workers"].empty()) << st->body.dump();
  EXPECT_FALSE(Ask(protocol::Type::kStatus, {{"run", "run-none"}}).ok());
}

TEST_F(LoopTest, CancelStopsARunningJobAndItsResultIsDropped) {
  std::atomic<bool> saw_cancel{false};
  HandlerRegistry reg;
  reg.Register("slow", [&](const JobSpec&, JobContext& ctx) -> StatusOr<JobResult> {
    for (int i = 0; i < 500 && !ctx.cancelled(); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    saw_cancel = ctx.cancelled();
    return JobResult{};  // a late "success" after the cancel
  });
  StartWorker(&reg);
  std::string run = Submit("slow", 1);
  for (int i = 0; i < 100; ++i) {
    auto r = Ask(protocol::Type::kStatus, {{"run", run}});
    if (r.ok() && r->body["counts"]["running"] == 1) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  auto c = Ask(protocol::Type::kCancel, {{"id", run}});
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->body["cancelled"], 1);
  json b = WaitRun(run);
  EXPECT_EQ(b["state"], "cancelled");
  for (int i = 0; i < 100 && !saw_cancel; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_TRUE(saw_cancel.load());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  b = WaitRun(run);
  EXPECT_EQ(b["jobs"][0]["state"], "cancelled");
  // Retry brings it back with a fresh attempt.
  auto rt = Ask(protocol::Type::kRetry, {{"id", b["jobs"][0]["id"]}});
  ASSERT_TRUE(rt.ok()) << rt.status();
  EXPECT_EQ(rt->body["retried"], 1);
  // And a second cancel ends it for good (the handler returns promptly).
  ASSERT_TRUE(Ask(protocol::Type::kCancel, {{"id", run}}).ok());
  EXPECT_EQ(WaitRun(run)["state"], "cancelled");
}

// A single-slot worker with the default prefetch of 1 holds the next job
// while it runs one: never two handlers at once, every job once, and a held
// job that is cancelled never starts.
TEST_F(LoopTest, PrefetchedJobsRunOneAtATimeInTheSlotAndACancelledOneNeverStarts) {
  std::atomic<int> now{0}, peak{0}, calls{0};
  HandlerRegistry reg;
  reg.Register("short", [&](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
    int n = ++now;
    for (int p = peak.load(); n > p && !peak.compare_exchange_weak(p, n);) {
    }
    ++calls;
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    --now;
    return JobResult{};
  });
  reg.Register("slow", [&](const JobSpec&, JobContext& ctx) -> StatusOr<JobResult> {
    ++calls;
    for (int i = 0; i < 300 && !ctx.cancelled(); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return JobResult{};
  });
  StartWorker(&reg, 1);
  std::string run = Submit("short", 8);
  json b = WaitRun(run);
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  EXPECT_EQ(calls.load(), 8);
  EXPECT_EQ(peak.load(), 1);
  for (const auto& j : b["jobs"]) EXPECT_EQ(j["attempt"], 1) << j.dump();

  calls = 0;
  run = Submit("slow", 3);  // one runs, one is held on the worker, one waits here
  bool held = false;
  for (int i = 0; i < 100 && !held; ++i) {
    auto r = Ask(protocol::Type::kStatus, {{"run", run}});
    held = r.ok() && r->body["counts"]["running"] == 2;
    if (!held) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(held) << "the worker did not hold a second job";
  ASSERT_TRUE(Ask(protocol::Type::kCancel, {{"id", run}}).ok());
  EXPECT_EQ(WaitRun(run)["state"], "cancelled");
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(calls.load(), 1) << "a cancelled held job started";
  // The worker is free again: a new run completes.
  run = Submit("short", 2);
  EXPECT_EQ(WaitRun(run)["state"], "succeeded");
}

// The store refuses the scheduler's transition writes for longer than the
// old give-up point (50 tries 100 ms apart): the scheduler keeps going, sends
// no assignment whose transition is not durable, and once the store works
// again the run completes with each job run exactly once.
class FailingStoreTest : public LoopTest {
 protected:
  void Tune(SchedulerOptions& o) override {
    o.store_retry_max_ms = 2000;  // capped at two heartbeats (200 ms here)
    o.store_fault_hook = [this](const std::string& point) -> Status {
      if (point != storage::kFaultJobsUpdate || !failing_.load()) return Status::Ok();
      ++refused_;
      return IoError("injected: disk full");
    };
  }
  std::atomic<bool> failing_{false};
  std::atomic<int> refused_{0};
};

TEST_F(FailingStoreTest, OutageOfTransitionWritesIsWaitedOutAndNothingRunsUntilDurable) {
  std::atomic<int> runs{0};
  HandlerRegistry reg;
  reg.Register("count", [&runs](const JobSpec&, JobContext&) -> StatusOr<JobResult> {
    ++runs;
    return JobResult{};
  });
  StartWorker(&reg, 2);
  failing_ = true;
  std::string run = Submit("count", 4);
  ASSERT_FALSE(run.empty());
  std::this_thread::sleep_for(std::chrono::milliseconds(6000));
  EXPECT_EQ(runs.load(), 0) << "a job ran before its transition was durable";
  EXPECT_GE(refused_.load(), 5);
  EXPECT_FALSE(run_returned_.load()) << "the scheduler gave up on the store";
  failing_ = false;
  json b = WaitRun(run);
  ASSERT_EQ(b["state"], "succeeded") << b.dump();
  EXPECT_EQ(runs.load(), 4);
  for (const auto& j : b["jobs"]) EXPECT_EQ(j["attempt"], 1) << j.dump();
  EXPECT_FALSE(run_returned_.load());
}

TEST_F(LoopTest, StatusListsEachWorkerWithWhatItsHelloTold) {
  HandlerRegistry reg;
  worker::WorkerOptions wo;
  wo.connect = scheduler_->endpoint();
  wo.id = "gpu0";
  wo.heartbeat_ms = 100;
  wo.slots = 2;
  wo.device = "cuda:0";
  wo.gpu_mem_mb = 81559;
  wo.build = "fleetcal 0.1.0 (abc123)";
  wo.scratch_root = (dir_ / "gpu0").string();
  workers_.push_back(std::make_unique<worker::Worker>(wo, &reg));
  worker::Worker* w = workers_.back().get();
  worker_threads_.emplace_back([this, w] { (void)w->Run(stop_workers_); });
  json found;
  for (int i = 0; i < 100 && found.is_null(); ++i) {
    auto r = Ask(protocol::Type::kStatus, json::object());
    ASSERT_TRUE(r.ok()) << r.status();
    for (const auto& x : r->body["workers"])
      if (x["id"] == "gpu0") found = x;
    if (found.is_null()) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(found.is_object()) << "the worker never showed up";
  EXPECT_EQ(found["device"], "cuda:0");
  EXPECT_EQ(found["slots"], 2);
  EXPECT_EQ(found["gpu_mem_mb"], 81559);
  EXPECT_EQ(found["build"], "fleetcal 0.1.0 (abc123)");
}

TEST_F(LoopTest, AWorkerWithManySlotsGetsAJobInEverySlotAtOnce) {
  // 300 jobs that each wait until all 300 run: one dispatch sends 300
  // ASSIGNs to one worker. They must all get through (an ASSIGN refused by a
  // full pipe counts the worker as gone: with a high-water mark of 100, a
  // fifth of `bench memory`'s jobs were lost that way).
  constexpr int kJobs = 300;
  std::atomic<int> arrived{0};
  HandlerRegistry reg;
  reg.Register("gang", [&arrived](const JobSpec&, JobContext& ctx) -> StatusOr<JobResult> {
    ++arrived;
    for (int i = 0; i < 3000 && arrived.load() < kJobs && !ctx.cancelled(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (arrived.load() < kJobs) return Unavailable("not every job started at once");
    return JobResult{};
  });
  worker::WorkerOptions wo;
  wo.connect = scheduler_->endpoint();
  wo.id = "wide";
  wo.slots = kJobs;
  wo.prefetch = 0;
  wo.heartbeat_ms = 100;
  wo.drain_timeout_ms = 2000;  // a failing run must not hold up the test's end
  wo.scratch_root = (dir_ / "wide").string();
  workers_.push_back(std::make_unique<worker::Worker>(wo, &reg));
  worker::Worker* w = workers_.back().get();
  worker_threads_.emplace_back([this, w] { (void)w->Run(stop_workers_); });
  json b = WaitRun(Submit("gang", kJobs));
  ASSERT_EQ(b["state"], "succeeded") << b["counts"].dump();
  for (const auto& j : b["jobs"]) EXPECT_EQ(j["attempt"], 1) << j.dump();
}

}  // namespace
}  // namespace fleetcal::scheduler
