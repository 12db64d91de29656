// SUBMIT with an idempotency key: a resent request (its reply was slow or
// lost) gives the same run and queues nothing, also after a restart.
#include <filesystem>
#include <thread>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "common/ids.h"
#include "scheduler/client.h"
#include "scheduler/scheduler.h"
#include "storage/store.h"

namespace fleetcal::scheduler {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class SubmitIdempotencyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-idem-" + RandomHex(4));
    fs::create_directories(dir_);
    Start();
  }
  void TearDown() override {
    Stop();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  void Start() {
    SchedulerOptions o;
    o.db = (dir_ / "t.db").string();
    o.bind = "tcp://127.0.0.1:0";
    auto s = Scheduler::Create(o, &clock_);
    ASSERT_TRUE(s.ok()) << s.status();
    scheduler_ = std::move(*s);
    stop_ = false;
    thread_ = std::thread([this] { (void)scheduler_->Run(stop_); });
  }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    scheduler_.reset();
  }
  StatusOr<protocol::Message> Ask(protocol::Type t, json body) {
    curve::ClientKeys plain;
    ASSIGN_OR_RETURN(auto c, Client::Connect(scheduler_->endpoint(), 5000, &plain));
    return c->Request(protocol::Make(t, std::move(body)));
  }
  static json Body(const std::string& key, int scenes = 2) {
    json segs = json::array();
    for (int i = 0; i < scenes; ++i) {
      segs.push_back({{"scene", "s" + std::to_string(i)}, {"path", "/x/" + std::to_string(i)}});
    }
    json b = {{"segments", segs}, {"tag", "idem"}};  // calibrate + evaluate per scene
    if (!key.empty()) b["idempotency_key"] = key;
    return b;
  }
  // Every run and job in the store, read through a connection of its own.
  std::pair<size_t, size_t> StoredRunsAndJobs() {
    storage::StoreOptions so;
    so.path = (dir_ / "t.db").string();
    so.read_only = true;
    auto store = storage::Store::Open(so);
    EXPECT_TRUE(store.ok()) << store.status();
    if (!store.ok()) return {0, 0};
    auto runs = (*store)->ListRuns();
    size_t jobs = 0;
    for (const auto& r : *runs) jobs += (*store)->ListJobs(r.id)->size();
    return {runs->size(), jobs};
  }

  SystemClock clock_;
  fs::path dir_;
  std::unique_ptr<Scheduler> scheduler_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

TEST_F(SubmitIdempotencyTest, TheSameSubmitTwiceGivesOneRunAndOneSetOfJobs) {
  const std::string key = RandomHex(16);
  auto first = Ask(protocol::Type::kSubmit, Body(key));
  ASSERT_TRUE(first.ok()) << first.status();
  auto second = Ask(protocol::Type::kSubmit, Body(key));
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_EQ(second->body["run"], first->body["run"]);
  EXPECT_EQ(second->body["jobs"], first->body["jobs"]);
  EXPECT_EQ(first->body["jobs"].size(), 4u);  // 2 calibrate + 2 evaluate
  EXPECT_FALSE(first->body.value("repeated", false));
  EXPECT_TRUE(second->body.value("repeated", false));
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{4}));
  // The run's jobs are queued once in the scheduler too, not only in the store.
  auto st = Ask(protocol::Type::kStatus, {{"run", first->body["run"]}});
  ASSERT_TRUE(st.ok()) << st.status();
  EXPECT_EQ(st->body["jobs"].size(), 4u);
  EXPECT_EQ(st->body["counts"]["queued"], 2);
  EXPECT_EQ(st->body["counts"]["pending"], 2);
}

TEST_F(SubmitIdempotencyTest, ARetryAfterTheClientGaveUpQueuesNothingNew) {
  // The reported bug: a client gives up waiting (here at once: timeout 0)
  // and sends its SUBMIT again. Without a key that queues the run twice.
  curve::ClientKeys plain;
  auto retry = [&](const json& body) {
    auto impatient = Client::Connect(scheduler_->endpoint(), 0, &plain);
    EXPECT_TRUE(impatient.ok());
    const size_t runs_before = StoredRunsAndJobs().first;
    auto first = (*impatient)->Request(protocol::Make(protocol::Type::kSubmit, body));
    EXPECT_EQ(first.status().code(), StatusCode::kUnavailable);
    // The first copy did arrive (it is only its reply that came too late).
    for (int i = 0; i < 100 && StoredRunsAndJobs().first == runs_before; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return Ask(protocol::Type::kSubmit, body);
  };
  auto unkeyed = retry(Body(""));
  ASSERT_TRUE(unkeyed.ok()) << unkeyed.status();
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{2}, size_t{8}));  // the bug
  auto keyed = retry(Body(RandomHex(16)));
  ASSERT_TRUE(keyed.ok()) << keyed.status();
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{3}, size_t{12}));  // one more run only
}

TEST_F(SubmitIdempotencyTest, TwoCopiesInFlightAtOnceQueueOneRun) {
  // What a client that resends before the first reply arrives puts on the
  // wire: both copies reach the same loop iteration.
  zmq::context_t ctx;
  zmq::socket_t dealer(ctx, zmq::socket_type::dealer);
  dealer.set(zmq::sockopt::linger, 0);
  dealer.connect(scheduler_->endpoint());
  const protocol::Message m = protocol::Make(protocol::Type::kSubmit, Body(RandomHex(16)));
  for (int copy = 0; copy < 2; ++copy) ASSERT_TRUE(protocol::SendMessage(dealer, m, false).ok());
  std::vector<std::string> runs;
  for (int i = 0; i < 2; ++i) {
    zmq::pollitem_t item{static_cast<void*>(dealer), 0, ZMQ_POLLIN, 0};
    ASSERT_GT(zmq::poll(&item, 1, std::chrono::milliseconds(5000)), 0);
    auto reply = protocol::RecvMessage(dealer, false, protocol::Direction::kFromScheduler);
    ASSERT_TRUE(reply.ok()) << reply.status();
    ASSERT_EQ(reply->type, protocol::Type::kSubmit) << reply->body.dump();
    runs.push_back(reply->body["run"].get<std::string>());
  }
  EXPECT_EQ(runs[0], runs[1]);
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{4}));
}

TEST_F(SubmitIdempotencyTest, TheKeyHoldsAcrossARestart) {
  const std::string key = RandomHex(16);
  auto first = Ask(protocol::Type::kSubmit, Body(key));
  ASSERT_TRUE(first.ok()) << first.status();
  Stop();
  Start();
  auto again = Ask(protocol::Type::kSubmit, Body(key));
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->body["run"], first->body["run"]);
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{4}));
}

TEST_F(SubmitIdempotencyTest, AReusedKeyWithADifferentRequestIsRefused) {
  const std::string key = RandomHex(16);
  ASSERT_TRUE(Ask(protocol::Type::kSubmit, Body(key, 2)).ok());
  auto other = Ask(protocol::Type::kSubmit, Body(key, 3));
  ASSERT_FALSE(other.ok());
  EXPECT_EQ(other.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(other.status().message().find("different request"), std::string::npos)
      << other.status();
  json retagged = Body(key, 2);
  retagged["tag"] = "other";
  EXPECT_EQ(Ask(protocol::Type::kSubmit, retagged).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{4}));
}

TEST_F(SubmitIdempotencyTest, WithoutAKeyEverySubmitIsANewRunAndBadKeysAreRefused) {
  auto a = Ask(protocol::Type::kSubmit, Body(""));
  auto b = Ask(protocol::Type::kSubmit, Body(""));
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NE(a->body["run"], b->body["run"]);
  for (const json& bad : {json("short"), json(std::string(129, 'k')), json("has space in it"),
                          json(12345678)}) {
    json body = Body("");
    body["idempotency_key"] = bad;
    auto r = Ask(protocol::Type::kSubmit, body);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(r.status().message().find("idempotency_key"), std::string::npos) << r.status();
  }
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{2}, size_t{8}));
}

}  // namespace
}  // namespace fleetcal::scheduler
