// SUBMIT in parts: the assembly on its own (SubmitParts), then through a real
// scheduler loop: a large list is one run, a bad segment in any part refuses
// the whole run naming that segment, and nothing is stored before the last part.
#include <gtest/gtest.h>

#include "scheduler/submit_parts.h"
#include "scheduler/submit_request.h"
#include "scheduler/submit_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

// Paths as long as an archive's, so that 20,000 of them are over 1 MiB.
json Segments(int from, int count) {
  json segs = json::array();
  for (int i = from; i < from + count; ++i) {
    segs.push_back({{"scene", "s" + std::to_string(i)},
                    {"path", "/mnt/fleet/archive/2026/segments/drive-" + std::to_string(i)}});
  }
  return segs;
}

json Part(int part, int parts, int first, int count) {
  return {{"part", part}, {"parts", parts}, {"first", first}, {"segments", Segments(first, count)}};
}

TEST(SubmitPartsTest, ThePartsInOrderGiveTheWholeBodyOnce) {
  SubmitParts parts;
  json p0 = Part(0, 3, 0, 2);
  p0["tag"] = "big";
  auto a = parts.Add("run-a", p0, 0);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_FALSE(a->complete);
  EXPECT_EQ(a->received, 2);
  auto b = parts.Add("run-a", Part(1, 3, 2, 3), 1);
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_FALSE(b->complete);
  // A resend of a part already held changes nothing.
  auto again = parts.Add("run-a", Part(1, 3, 2, 3), 2);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->received, 5);
  auto c = parts.Add("run-a", Part(2, 3, 5, 1), 3);
  ASSERT_TRUE(c.ok()) << c.status();
  ASSERT_TRUE(c->complete);
  EXPECT_EQ(c->body["segments"], Segments(0, 6));
  EXPECT_EQ(c->body["tag"], "big");
  EXPECT_FALSE(c->body.contains("part"));
  EXPECT_FALSE(parts.Holds("run-a"));
  EXPECT_EQ(parts.bytes(), 0);
}

TEST(SubmitPartsTest, APartOutOfOrderDropsTheUpload) {
  SubmitParts parts;
  ASSERT_TRUE(parts.Add("run-a", Part(0, 3, 0, 2), 0).ok());
  auto skipped = parts.Add("run-a", Part(2, 3, 2, 2), 0);
  EXPECT_EQ(skipped.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(skipped.status().message().find("part 1 comes first"), std::string::npos)
      << skipped.status();
  EXPECT_FALSE(parts.Holds("run-a"));
  EXPECT_EQ(parts.bytes(), 0);
  // With the upload gone, a later part is NotFound: the client starts again.
  EXPECT_EQ(parts.Add("run-a", Part(1, 3, 2, 2), 0).status().code(), StatusCode::kNotFound);
}

TEST(SubmitPartsTest, SegmentsThatDoNotFollowOnAreRefused) {
  SubmitParts parts;
  ASSERT_TRUE(parts.Add("run-a", Part(0, 2, 0, 2), 0).ok());
  auto gap = parts.Add("run-a", Part(1, 2, 3, 1), 0);
  EXPECT_EQ(gap.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(gap.status().message().find("start at segments[3], but 2 arrived"), std::string::npos)
      << gap.status();
}

TEST(SubmitPartsTest, LimitsBoundWhatIsHeldAndIdleUploadsExpire) {
  SubmitPartsLimits limits;
  limits.max_uploads = 1;
  limits.max_bytes = 2000;
  limits.idle_ms = 100;
  SubmitParts parts(limits);
  ASSERT_TRUE(parts.Add("run-a", Part(0, 3, 0, 2), 0).ok());
  EXPECT_EQ(parts.Add("run-b", Part(0, 3, 0, 2), 10).status().code(),
            StatusCode::kFailedPrecondition);
  auto too_big = parts.Add("run-a", Part(1, 3, 2, 50), 20);
  EXPECT_EQ(too_big.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(parts.bytes(), 0);
  ASSERT_TRUE(parts.Add("run-a", Part(0, 3, 0, 2), 30).ok());
  // run-a has been idle past idle_ms: dropped, and run-b may start.
  EXPECT_TRUE(parts.Add("run-b", Part(0, 3, 0, 2), 200).ok());
  EXPECT_FALSE(parts.Holds("run-a"));
}

TEST(SubmitSplitTest, PartsStayUnderTheSizeAndKeepEverySegmentInOrder) {
  json body = {{"segments", Segments(0, 1000)}, {"tag", "t"}, {"idempotency_key", "k-12345678"}};
  auto parts = SplitSubmit(body, 4096);
  ASSERT_GT(parts.size(), 5u);
  json all = json::array();
  for (size_t i = 0; i < parts.size(); ++i) {
    EXPECT_LE(parts[i].dump().size(), 4096u + 120) << i;
    EXPECT_EQ(parts[i]["part"], i);
    EXPECT_EQ(parts[i]["parts"], parts.size());
    EXPECT_EQ(parts[i]["first"], all.size());
    EXPECT_EQ(parts[i]["idempotency_key"], "k-12345678");
    EXPECT_EQ(parts[i].contains("tag"), i == 0);
    for (const auto& s : parts[i]["segments"]) all.push_back(s);
  }
  EXPECT_EQ(all, Segments(0, 1000));
  // A list that fits is the body itself.
  auto one = SplitSubmit(json{{"segments", Segments(0, 3)}, {"idempotency_key", "k-12345678"}}, 4096);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_FALSE(one[0].contains("parts"));
}

class SubmitInPartsTest : public SubmitTest {
 protected:
  // A calibrate-only run of test kinds: no run config to validate.
  static json Big(int scenes, const std::string& key) {
    return {{"segments", Segments(0, scenes)},
            {"tag", "big"},
            {"kinds", {{"calibrate", "noop"}, {"evaluate", ""}}},
            {"idempotency_key", key}};
  }
  StatusOr<protocol::Message> Send(json body, size_t part_bytes) {
    curve::ClientKeys plain;
    ASSIGN_OR_RETURN(auto c, Client::Connect(scheduler_->endpoint(), 20'000, &plain));
    return SendSubmit(*c, std::move(body), 2, part_bytes);
  }
};

TEST_F(SubmitInPartsTest, TwentyThousandSegmentsAreOneRunAndAResendQueuesNothing) {
  const json body = Big(20'001, RandomHex(16));
  ASSERT_GT(body.dump().size(), protocol::kMaxBodyBytes);  // one message could not carry it
  auto reply = Send(body, kSubmitPartBytes);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->body["jobs_total"], 20'001);
  EXPECT_FALSE(reply->body.contains("jobs"));  // too many ids for one reply
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{20'001}));
  auto again = Send(body, kSubmitPartBytes);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->body["run"], reply->body["run"]);
  EXPECT_TRUE(again->body.value("repeated", false));
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{20'001}));
  auto st = Ask(protocol::Type::kStatus, json::object());
  ASSERT_TRUE(st.ok()) << st.status();
  EXPECT_EQ(st->body["runs"][0]["counts"]["queued"], 20'001);
}

TEST_F(SubmitInPartsTest, ABadSegmentInALaterPartRefusesTheRunNamingIt) {
  json body = Big(3'000, RandomHex(16));
  body["segments"][2'500]["path"] = 7;
  auto reply = Send(body, 16 * 1024);
  ASSERT_FALSE(reply.ok());
  EXPECT_EQ(reply.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(reply.status().message().find("segments[2500]: field 'path'"), std::string::npos)
      << reply.status();
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{0}, size_t{0}));
}

TEST_F(SubmitInPartsTest, ADuplicateSceneAcrossPartsRefusesTheRunNamingBoth) {
  json body = Big(3'000, RandomHex(16));
  body["segments"][2'999]["scene"] = "s7";
  auto reply = Send(body, 16 * 1024);
  ASSERT_FALSE(reply.ok());
  EXPECT_NE(reply.status().message().find("segments[7] and segments[2999]"), std::string::npos)
      << reply.status();
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{0}, size_t{0}));
}

TEST_F(SubmitInPartsTest, NothingIsStoredBeforeTheLastPartAndALostUploadIsNotFound) {
  const std::string key = RandomHex(16);
  auto parts = SplitSubmit(Big(3'000, key), 16 * 1024);
  ASSERT_GT(parts.size(), 2u);
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    auto ack = Ask(protocol::Type::kSubmit, parts[i]);
    ASSERT_TRUE(ack.ok()) << ack.status();
    EXPECT_EQ(ack->body["part"], i);
  }
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{0}, size_t{0}));
  // A restart loses the parts held: the last one alone is NotFound, and a
  // fresh upload from part 0 queues the run.
  Stop();
  Start();
  EXPECT_EQ(Ask(protocol::Type::kSubmit, parts.back()).status().code(), StatusCode::kNotFound);
  for (const auto& p : parts) ASSERT_TRUE(Ask(protocol::Type::kSubmit, p).ok());
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{3'000}));
}

TEST_F(SubmitInPartsTest, APartWithoutAnIdempotencyKeyIsRefused) {
  json part = Part(0, 2, 0, 2);
  auto reply = Ask(protocol::Type::kSubmit, part);
  EXPECT_EQ(reply.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(reply.status().message().find("idempotency_key"), std::string::npos) << reply.status();
}

}  // namespace
}  // namespace fleetcal::scheduler
