// PULL by scene, PROMOTE and ADAPTERS through the real loop: the champion is
// what PULL serves, a bad PROMOTE is an ERROR naming what is wrong and moves
// no champion, and ADAPTERS shows each adapter's run and alias.
#include "scheduler/loop_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

class AdaptersRequestTest : public LoopTest {
 protected:
  // Two runs of two scenes, each adapter's bytes naming its job.
  void SetUp() override {
    LoopTest::SetUp();
    reg_.Register("cal", [](const JobSpec& spec, JobContext&) -> StatusOr<JobResult> {
      JobResult r;
      r.artifacts.push_back({"adapter", "adapter.bin", "adapter of " + spec.job, "", spec.scenes});
      return r;
    });
    StartWorker(&reg_);
    for (std::string* run : {&first_, &second_}) {
      *run = Submit("cal", 2);
      ASSERT_EQ(WaitRun(*run)["state"], "succeeded");
    }
  }
  std::string PulledRun(const json& body) {
    auto pulled = Ask(protocol::Type::kPull, body);
    if (!pulled.ok()) return "error: " + pulled.status().message();
    return pulled->frames[0].find(first_) != std::string::npos    ? first_
           : pulled->frames[0].find(second_) != std::string::npos ? second_
                                                                  : "?";
  }
  HandlerRegistry reg_;
  std::string first_, second_;
};

TEST_F(AdaptersRequestTest, PullServesTheChampionUntilAPromotionMovesIt) {
  EXPECT_EQ(PulledRun({{"scene", "s0"}}), first_);  // the first adapter is champion
  EXPECT_EQ(PulledRun({{"scene", "s0"}, {"alias", "candidate"}}), second_);
  EXPECT_EQ(PulledRun({{"scene", "s0"}, {"run", first_}}), first_);

  auto promoted = Ask(protocol::Type::kPromote,
                      {{"promotions", {{{"scene", "s0"}, {"run", second_}}}}, {"by", "test"}});
  ASSERT_TRUE(promoted.ok()) << promoted.status();
  EXPECT_EQ(PulledRun({{"scene", "s0"}}), second_);
  EXPECT_EQ(PulledRun({{"scene", "s1"}}), first_) << "promoting s0 moved s1";

  auto listed = Ask(protocol::Type::kAdapters, {{"scene", "s0"}});
  ASSERT_TRUE(listed.ok()) << listed.status();
  const json& adapters = listed->body["adapters"];
  ASSERT_EQ(adapters.size(), 2u);
  EXPECT_EQ(adapters[0]["run"], second_);
  EXPECT_EQ(adapters[0]["aliases"], json::array({"champion", "candidate"}));
  EXPECT_EQ(adapters[0]["promoted_by"], "test");
  EXPECT_EQ(adapters[1]["run"], first_);
  EXPECT_EQ(adapters[1]["aliases"], json::array());
}

TEST_F(AdaptersRequestTest, ABadPromoteIsAnErrorNamingItAndMovesNoChampion) {
  const std::vector<std::pair<json, std::string>> bad = {
      {{{"promotions", {{{"scene", "s0"}, {"run", second_}}, {{"scene", "s1"}, {"run", "no-such-run"}}}}},
       "promotions[1]"},
      {{{"promotions", {{{"scene", "s0"}, {"run", second_}}, {{"scene", "s1"}, {"artifact", 9999}}}}},
       "artifact 9999"},
      {{{"promotions", {{{"scene", "s0"}}}}}, "promotions[0]"},
      {{{"promotions", json::array()}}, "'promotions'"},
  };
  for (const auto& [body, says] : bad) {
    auto r = Ask(protocol::Type::kPromote, body);
    ASSERT_FALSE(r.ok()) << body.dump();
    EXPECT_NE(r.status().message().find(says), std::string::npos) << r.status();
    EXPECT_EQ(PulledRun({{"scene", "s0"}}), first_) << body.dump();
    EXPECT_EQ(PulledRun({{"scene", "s1"}}), first_) << body.dump();
  }
  auto unknown = Ask(protocol::Type::kAdapters, {{"scene", "nowhere"}});
  EXPECT_EQ(unknown.status().code(), StatusCode::kNotFound);
  EXPECT_NE(unknown.status().message().find("nowhere"), std::string::npos);
  auto no_champion = Ask(protocol::Type::kPull, {{"scene", "nowhere"}});
  EXPECT_NE(no_champion.status().message().find("scene nowhere has no champion"), std::string::npos)
      << no_champion.status();
}

}  // namespace
}  // namespace fleetcal::scheduler
