// STATUS of a run a page at a time: from the table while the run is in
// memory, from the store once it finished; old clients (no jobs_limit) get
// every job of a run up to one reply's worth and a clear refusal beyond it.
#include "scheduler/loop_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

std::vector<std::string> Ids(const json& body) {
  std::vector<std::string> ids;
  for (const auto& j : body["jobs"]) ids.push_back(j["id"]);
  return ids;
}

class StatusPagesTest : public LoopTest {
 protected:
  json AskStatus(json body) {
    auto r = Ask(protocol::Type::kStatus, std::move(body));
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? r->body : json();
  }
  // Every page of `limit` jobs, concatenated, checking the cursor on the way.
  std::vector<std::string> Walk(const std::string& run, int64_t limit) {
    std::vector<std::string> ids;
    json req = {{"run", run}, {"jobs_limit", limit}, {"jobs_offset", 0}};
    for (int pages = 0; pages < 100; ++pages) {
      json b = AskStatus(req);
      EXPECT_EQ(b["jobs_offset"], req["jobs_offset"]);
      EXPECT_LE(b["jobs"].size(), static_cast<size_t>(limit));
      for (const auto& id : Ids(b)) ids.push_back(id);
      if (!b["next_offset"].is_number()) break;
      EXPECT_EQ(b["next_offset"], req["jobs_offset"].get<int64_t>() + limit);
      req["jobs_offset"] = b["next_offset"];
    }
    return ids;
  }
  // The pages and filters of a run of 25 queued or cancelled "noop" jobs.
  void ExpectPagesAndFilters(const std::string& run, const char* state) {
    const json all = AskStatus({{"run", run}});  // a client from before pages: all 25
    ASSERT_EQ(all["jobs"].size(), 25u);
    EXPECT_EQ(all["jobs_total"], 25);
    EXPECT_EQ(Walk(run, 10), Ids(all));
    EXPECT_EQ(Walk(run, 25), Ids(all));
    json in_state =
        AskStatus({{"run", run}, {"jobs_limit", 5}, {"states", json::array({state})}});
    EXPECT_EQ(in_state["jobs_matched"], 25);
    EXPECT_EQ(in_state["jobs"].size(), 5u);
    json none = AskStatus(
        {{"run", run}, {"jobs_limit", 5}, {"states", json::array({"failed", "running"})}});
    EXPECT_EQ(none["jobs_matched"], 0);
    EXPECT_TRUE(none["jobs"].empty());
    EXPECT_TRUE(none["next_offset"].is_null());
    json scene = AskStatus({{"run", run}, {"jobs_limit", 5}, {"scene", "s3"}});  // not s13, s23
    ASSERT_EQ(scene["jobs"].size(), 1u);
    EXPECT_EQ(scene["jobs"][0]["scenes"], json::array({"s3"}));
    json counts_only = AskStatus({{"run", run}, {"jobs_limit", 0}});
    EXPECT_TRUE(counts_only["jobs"].empty());
    EXPECT_EQ(counts_only["counts"][state], 25);
    auto bad = Ask(protocol::Type::kStatus,
                   {{"run", run}, {"jobs_limit", 5}, {"states", json::array({"done"})}});
    ASSERT_FALSE(bad.ok());
    EXPECT_NE(bad.status().message().find("'done' is not a job state"), std::string::npos)
        << bad.status();
    bad = Ask(protocol::Type::kStatus, {{"run", run}, {"jobs_limit", 10'001}});
    ASSERT_FALSE(bad.ok());
    EXPECT_NE(bad.status().message().find("jobs_limit"), std::string::npos) << bad.status();
    bad = Ask(protocol::Type::kStatus, {{"run", run}, {"jobs_limit", -1}});
    EXPECT_FALSE(bad.ok());
  }
};

TEST_F(StatusPagesTest, ARunInMemoryAndAFinishedOneComeAPageAtATime) {
  const std::string run = Submit("noop", 25);  // no worker: all queued
  ExpectPagesAndFilters(run, "queued");
  ASSERT_TRUE(Ask(protocol::Type::kCancel, {{"id", run}}).ok());
  EXPECT_EQ(WaitRun(run)["state"], "cancelled");  // finished: evicted, read from the store
  ExpectPagesAndFilters(run, "cancelled");
}

TEST_F(StatusPagesTest, AClientWithoutPagesIsToldToAskForThemWhenARunIsTooLarge) {
  const std::string run = Submit("noop", 10'001);
  auto old = Ask(protocol::Type::kStatus, {{"run", run}});
  ASSERT_FALSE(old.ok());
  EXPECT_EQ(old.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(old.status().message().find("10001 jobs"), std::string::npos) << old.status();
  EXPECT_NE(old.status().message().find("jobs_limit"), std::string::npos) << old.status();
  json page = AskStatus({{"run", run}, {"jobs_limit", 3}, {"jobs_offset", 10'000}});
  EXPECT_EQ(page["jobs_total"], 10'001);
  ASSERT_EQ(page["jobs"].size(), 1u);
  EXPECT_TRUE(page["next_offset"].is_null());
}

}  // namespace
}  // namespace fleetcal::scheduler
