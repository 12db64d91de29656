// A promotion is all or nothing across a scheduler kill -9: a real
// `fleetcal scheduler` is stopped inside its PROMOTE transaction, after the
// first scene's champion row is written and before the others'
// (FLEETCAL_STORE_PAUSE_AT=promote.first_written, storage/fault_pause.h), and
// SIGKILLed there. After a restart on the same database every scene of the
// batch still has its old champion, `store check` passes, and the same
// promotion then moves all of them.
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "storage/fault_pause.h"
#include "tests/loopback_cluster.h"

namespace fleetcal {
namespace {

class PromoteKillTest : public testing::LoopbackClusterTest {
 protected:
  // The run whose adapter is each scene's champion, as PULL serves it.
  std::map<std::string, std::string> ChampionRuns(int scenes) {
    std::map<std::string, std::string> out;
    for (int i = 0; i < scenes; ++i) {
      const std::string scene = "s" + std::to_string(i);
      auto reply = Request(protocol::Type::kPull, {{"scene", scene}}, 5000);
      EXPECT_TRUE(reply.ok()) << scene << ": " << reply.status();
      if (!reply.ok()) continue;
      const std::string job = reply->body["artifact"]["job"].get<std::string>();
      out[scene] = job.substr(0, job.rfind('.'));
    }
    return out;
  }
  bool SchedulerLogHas(const std::string& text) {
    std::ifstream in(dir_ / "scheduler.log");
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str().find(text) != std::string::npos;
  }
  std::string RunToEnd(int scenes) {
    const std::string run = Submit(scenes, "sleep", "");
    json st = WaitForEnd(run, 60'000);
    EXPECT_EQ(st.value("state", ""), "succeeded") << st.dump();
    return run;
  }
  json PromoteAll(int scenes, const std::string& run) {
    json promotions = json::array();
    for (int i = 0; i < scenes; ++i) promotions.push_back({{"scene", "s" + std::to_string(i)}, {"run", run}});
    return {{"promotions", promotions}, {"by", "promote_kill_test"}};
  }
};

TEST_F(PromoteKillTest, KillMinusNineMidPromotionLeavesEveryOldChampion) {
  constexpr int kScenes = 3;
  StartScheduler(5000);
  StartWorker("w1", 2, 10);
  const std::string night1 = RunToEnd(kScenes);
  const std::string night2 = RunToEnd(kScenes);
  // A scene's first adapter is its champion; the second night's are candidates.
  for (const auto& [scene, run] : ChampionRuns(kScenes)) EXPECT_EQ(run, night1) << scene;

  scheduler_->Signal(SIGTERM);
  ASSERT_EQ(scheduler_->Wait(10'000), 0);
  ::setenv(storage::kPauseAtEnv, storage::kFaultPromoteFirstWritten, 1);
  StartScheduler(5000);
  ::unsetenv(storage::kPauseAtEnv);
  // The reply never comes: the scheduler stops inside the transaction.
  auto reply = Request(protocol::Type::kPromote, PromoteAll(kScenes, night2), 3000);
  EXPECT_FALSE(reply.ok()) << "the promotion should have paused, not finished";
  bool paused = false;
  for (int i = 0; i < 100 && !(paused = SchedulerLogHas("store: paused at promote.first_written")); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_TRUE(paused) << "the scheduler never reached the fault point";
  scheduler_->Signal(SIGKILL);
  scheduler_->Wait(10'000);

  StartScheduler(5000);
  for (const auto& [scene, run] : ChampionRuns(kScenes)) EXPECT_EQ(run, night1) << scene << " after the kill";
  // The same promotion without the kill moves every scene.
  auto done = Request(protocol::Type::kPromote, PromoteAll(kScenes, night2), 10'000);
  ASSERT_TRUE(done.ok()) << done.status();
  EXPECT_EQ(done->body["promoted"].size(), static_cast<size_t>(kScenes)) << done->body.dump();
  for (const auto& [scene, run] : ChampionRuns(kScenes)) EXPECT_EQ(run, night2) << scene;

  StopAllGracefully();
  auto store = OpenStore();
  ASSERT_TRUE(store);
  ExpectStoreChecks(*store);
}

}  // namespace
}  // namespace fleetcal
