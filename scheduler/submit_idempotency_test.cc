// SUBMIT with an idempotency key: a resent request (its reply was slow or
// lost) gives the same run and queues nothing, also after a restart.
#include <thread>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "scheduler/submit_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

class SubmitIdempotencyTest : public SubmitTest {};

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
