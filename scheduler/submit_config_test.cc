// SUBMIT and the run config: the scheduler checks the config of a run of the
// product kinds itself, so a raw SUBMIT (no `fleetcal submit` in front) with a
// bad config is refused naming the field, and nothing is queued or stored.
#include <gtest/gtest.h>

#include "jobs/run_config.h"
#include "scheduler/submit_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

class SubmitConfigTest : public SubmitTest {
 protected:
  static json WithConfig(json config) {
    json body = Body("");
    body["config"] = std::move(config);
    return body;
  }
};

TEST_F(SubmitConfigTest, ABadConfigIsRefusedNamingTheFieldAndNothingIsQueuedOrStored) {
  struct Bad {
    json config;
    std::string field;  // what the ERROR must name
  };
  const std::vector<Bad> bad = {
      {{{"align", {{"iteratons", 300}}}}, "align.iteratons"},  // an unknown key
      {{{"lora", {{"rank", "16"}}}}, "lora.rank"},              // a wrong type
      {{{"train", {{"epochs", -1}}}}, "train.epochs"},          // out of range
      {{{"calib_images", 1}}, "calib_images"},
      {{{"pseudo", 0.3}}, "pseudo"},                           // an object expected
  };
  for (const Bad& b : bad) {
    auto r = Ask(protocol::Type::kSubmit, WithConfig(b.config));
    ASSERT_FALSE(r.ok()) << b.config.dump();
    // The client reads ERROR bad_request as InvalidArgument, with its message.
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status();
    EXPECT_NE(r.status().message().find(b.field), std::string::npos) << r.status();
  }
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{0}, size_t{0}));
  auto status = Ask(protocol::Type::kStatus, {{"limit", 0}});
  ASSERT_TRUE(status.ok()) << status.status();
  EXPECT_TRUE(status->body["runs"].empty()) << status->body.dump();
}

TEST_F(SubmitConfigTest, ABadConfigWithAnIdempotencyKeyLeavesTheKeyUnused) {
  const std::string key = RandomHex(16);
  json bad = Body(key);
  bad["config"] = {{"lora", {{"rank", 0}}}};
  auto refused = Ask(protocol::Type::kSubmit, bad);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("lora.rank"), std::string::npos) << refused.status();
  // The key names no run, so the corrected request is a new run, not a repeat.
  auto accepted = Ask(protocol::Type::kSubmit, Body(key));
  ASSERT_TRUE(accepted.ok()) << accepted.status();
  EXPECT_FALSE(accepted->body.value("repeated", false));
  EXPECT_EQ(StoredRunsAndJobs(), std::make_pair(size_t{1}, size_t{4}));
}

TEST_F(SubmitConfigTest, AGoodConfigIsStoredInItsCanonicalForm) {
  const json partial = {{"lora", {{"rank", 8}}}};
  auto r = Ask(protocol::Type::kSubmit, WithConfig(partial));
  ASSERT_TRUE(r.ok()) << r.status();
  const json canonical = jobs::RunConfig::FromJson(partial)->ToJson();
  auto store = OpenStoreReadOnly();
  ASSERT_TRUE(store);
  const std::string run = r->body["run"].get<std::string>();
  auto stored = store->GetRun(run);
  ASSERT_TRUE(stored.ok()) << stored.status();
  EXPECT_EQ(stored->config, canonical);
  auto jobs = store->ListJobs(run);
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  for (const auto& j : *jobs) EXPECT_EQ(j.spec["config"], canonical) << j.id;
  // Stored once, in the run: no job's stored spec carries a copy.
  auto as_stored = store->ListJobs(run, storage::RunConfigInSpec::kLeftOut);
  ASSERT_TRUE(as_stored.ok()) << as_stored.status();
  for (const auto& j : *as_stored) EXPECT_FALSE(j.spec.contains("config")) << j.id;
}

TEST_F(SubmitConfigTest, AConfigOfTestKindsPassesUnread) {
  json body = WithConfig({{"sleep_ms", 5}});  // no run config field
  body["kinds"] = {{"calibrate", "sleep"}, {"evaluate", ""}};
  auto r = Ask(protocol::Type::kSubmit, body);
  ASSERT_TRUE(r.ok()) << r.status();
  auto store = OpenStoreReadOnly();
  ASSERT_TRUE(store);
  auto stored = store->GetRun(r->body["run"].get<std::string>());
  ASSERT_TRUE(stored.ok()) << stored.status();
  EXPECT_EQ(stored->config, json({{"sleep_ms", 5}}));
}

}  // namespace
}  // namespace fleetcal::scheduler
