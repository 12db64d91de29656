// Champion and candidate aliases: what a new adapter sets, promotion (one
// transaction for a batch, refusals that change nothing, a crash before the
// commit), aliases keyed by base model, the history of a scene, and Check.
#include "common/safetensors.h"
#include "storage/sqlite_db.h"
#include "storage/store.h"
#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

// A real safetensors adapter whose metadata names its base model and config.
std::string AdapterFile(const std::string& base_sha, const std::string& tag) {
  SafetensorsWriter w;
  const float weights[2] = {1.0f, static_cast<float>(tag.size())};
  w.AddF32("base_model.model.x.lora_A.weight", {1, 2}, weights);
  if (!base_sha.empty()) w.SetMetadata("base_model_sha256", base_sha);
  w.SetMetadata("run_config_sha256", std::string(64, 'c'));
  w.SetMetadata("tag", tag);
  return *w.Serialize();
}

const std::string kBaseA(64, 'a');
const std::string kBaseB(64, 'b');

class AliasTest : public StoreTest {
 protected:
  void SetUp() override {
    StoreTest::SetUp();
    store_ = OpenStore();
  }

  // A run `run` whose one calibrate job trained on `scenes` and succeeded
  // with one adapter (plus a diagnostics file); returns the adapter's id.
  int64_t CalibratedRun(const std::string& run, const std::vector<std::string>& scenes,
                        const std::string& base_sha = kBaseA) {
    RunRecord r;
    r.id = run;
    std::vector<SceneRecord> scene_rows;
    for (const auto& s : scenes) scene_rows.push_back({s, "/data/" + s, {}});
    JobRecord job = MakeJob(run + "-cal", run);
    job.scenes = scenes;
    EXPECT_TRUE(store_->CreateRun(r, scene_rows, {job}).ok());
    StartJob(*store_, job.id, 1);
    JobRecord done = *store_->GetJob(job.id);
    done.state = JobState::kSucceeded;
    ArtifactInput adapter;
    adapter.kind = "adapter";
    adapter.name = "adapter.safetensors";
    adapter.bytes = AdapterFile(base_sha, run);
    ArtifactInput diag;
    diag.kind = "diagnostics";
    diag.name = "d.json";
    diag.bytes = "{}";
    Status st = store_->CommitResult(done, {adapter, diag}, {});
    EXPECT_TRUE(st.ok()) << st;
    return store_->ListArtifacts(job.id)->at(0).id;
  }

  int64_t Champion(const std::string& scene, const std::string& base = "*") {
    auto a = store_->AliasedAdapter(scene, kChampion, base);
    return a.ok() ? a->id : 0;
  }
  int64_t Candidate(const std::string& scene) {
    auto a = store_->AliasedAdapter(scene, kCandidate);
    return a.ok() ? a->id : 0;
  }

  std::unique_ptr<Store> store_;
};

TEST_F(AliasTest, FirstAdapterOfASceneIsChampionLaterOnesOnlyCandidates) {
  auto none = store_->AliasedAdapter("s", kChampion);
  EXPECT_EQ(none.status().code(), StatusCode::kNotFound);
  EXPECT_NE(none.status().message().find("scene s"), std::string::npos) << none.status();

  const int64_t first = CalibratedRun("night1", {"s"});
  EXPECT_EQ(Champion("s"), first);
  EXPECT_EQ(Candidate("s"), first);
  const int64_t second = CalibratedRun("night2", {"s"});
  EXPECT_EQ(Champion("s"), first) << "a new adapter must not replace the champion";
  EXPECT_EQ(Candidate("s"), second);

  auto history = store_->ListAdapters("s");
  ASSERT_TRUE(history.ok()) << history.status();
  ASSERT_EQ(history->size(), 2u);
  EXPECT_EQ((*history)[0].artifact, second);  // newest first
  EXPECT_EQ((*history)[0].run, "night2");
  EXPECT_EQ((*history)[0].aliases, std::vector<std::string>{"candidate"});
  EXPECT_EQ((*history)[0].promoted_ms, 0);
  EXPECT_EQ((*history)[1].aliases, std::vector<std::string>{"champion"});
  EXPECT_EQ((*history)[1].base_sha256, kBaseA);
  EXPECT_EQ((*history)[1].config_sha256, std::string(64, 'c'));
  EXPECT_GT((*history)[1].promoted_ms, 0);
  EXPECT_NE((*history)[1].promoted_by.find("first adapter"), std::string::npos);
  // Only adapters are history: the diagnostics artifact is not.
  EXPECT_EQ(store_->ListAdapters("other").status().code(), StatusCode::kNotFound);
}

TEST_F(AliasTest, PromoteMovesTheChampionAndRecordsByWhatWithAnEvent) {
  const int64_t first = CalibratedRun("night1", {"s"});
  const int64_t second = CalibratedRun("night2", {"s"});
  ASSERT_TRUE(store_->Promote({{"s", second}}, "fleetcal promote").ok());
  EXPECT_EQ(Champion("s"), second);
  auto history = *store_->ListAdapters("s");
  EXPECT_EQ(history[0].aliases, (std::vector<std::string>{"champion", "candidate"}));
  EXPECT_EQ(history[0].promoted_by, "fleetcal promote");
  EXPECT_TRUE(history[1].aliases.empty());
  bool event = false;
  const std::vector<EventRecord> events_of_second = *store_->ListEvents("night2-cal");
  for (const auto& e : events_of_second) {
    event |= e.what.find("champion of scene s") != std::string::npos &&
             e.what.find("was " + std::to_string(first)) != std::string::npos &&
             e.what.find("fleetcal promote") != std::string::npos;
  }
  EXPECT_TRUE(event) << "the alias change is not an event";
  // Back to the first one: promotion works both ways; again is a no-op.
  ASSERT_TRUE(store_->Promote({{"s", first}}, "rollback").ok());
  EXPECT_EQ(Champion("s"), first);
  const size_t events = store_->ListEvents("night1-cal")->size();
  ASSERT_TRUE(store_->Promote({{"s", first}}, "again").ok());
  EXPECT_EQ(store_->ListEvents("night1-cal")->size(), events);
}

TEST_F(AliasTest, OneBadPromotionInABatchChangesNoChampion) {
  const int64_t s1_old = CalibratedRun("night1", {"s1"});
  const int64_t s2_old = CalibratedRun("night1b", {"s2"});
  const int64_t s1_new = CalibratedRun("night2", {"s1"});
  const int64_t s2_new = CalibratedRun("night2b", {"s2"});
  const int64_t diagnostics = store_->ListArtifacts("night2-cal")->at(1).id;
  struct Case {
    std::vector<Promotion> batch;
    StatusCode code;
    std::string says;
  };
  const std::vector<Case> cases = {
      {{{"s1", s1_new}, {"s2", s1_new}}, StatusCode::kInvalidArgument, "not trained on scene s2"},
      {{{"s1", s1_new}, {"s2", 999}}, StatusCode::kNotFound, "artifact 999"},
      {{{"s1", s1_new}, {"s2", diagnostics}}, StatusCode::kInvalidArgument, "not an adapter"},
      {{{"s1", s1_new}, {"s1", s1_old}}, StatusCode::kInvalidArgument, "twice"},
      {{{"s1", s1_new}, {"", s2_new}}, StatusCode::kInvalidArgument, "empty scene"},
      {{}, StatusCode::kInvalidArgument, "no promotions"},
  };
  for (const auto& c : cases) {
    Status st = store_->Promote(c.batch, "test");
    EXPECT_EQ(st.code(), c.code) << st;
    EXPECT_NE(st.message().find(c.says), std::string::npos) << st;
    EXPECT_EQ(Champion("s1"), s1_old);
    EXPECT_EQ(Champion("s2"), s2_old);
  }
  EXPECT_EQ(store_->Promote({{"s1", s1_new}}, "").code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(store_->Promote({{"s1", s1_new}, {"s2", s2_new}}, "nightly night2").ok());
  EXPECT_EQ(Champion("s1"), s1_new);
  EXPECT_EQ(Champion("s2"), s2_new);
}

TEST_F(AliasTest, AnAdapterOfAFailedJobIsNotPromotable) {
  const int64_t ok = CalibratedRun("night1", {"s"});
  const int64_t later = CalibratedRun("night2", {"s"});
  JobRecord job = *store_->GetJob("night2-cal");
  job.state = JobState::kFailed;  // as an operator's cleanup or a test would
  ASSERT_TRUE(store_->UpdateJob(job, "failed").ok());
  Status st = store_->Promote({{"s", later}}, "test");
  EXPECT_EQ(st.code(), StatusCode::kFailedPrecondition) << st;
  EXPECT_EQ(Champion("s"), ok);
}

TEST_F(AliasTest, ACrashBeforeThePromotionCommitsLeavesEveryOldChampion) {
  const int64_t s1_old = CalibratedRun("night1", {"s1", "s2"});
  const int64_t s_new = CalibratedRun("night2", {"s1", "s2"});
  store_.reset();
  StoreOptions faulty;
  faulty.fault_hook = [](const std::string& point) {
    return point == kFaultPromoteWritten ? Unavailable("killed") : Status::Ok();
  };
  store_ = OpenStore(faulty);
  EXPECT_FALSE(store_->Promote({{"s1", s_new}, {"s2", s_new}}, "nightly night2").ok());
  store_ = OpenStore();
  EXPECT_EQ(Champion("s1"), s1_old);
  EXPECT_EQ(Champion("s2"), s1_old);
  auto report = store_->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << (report->problems.empty() ? "" : report->problems[0]);
  ASSERT_TRUE(store_->Promote({{"s1", s_new}, {"s2", s_new}}, "nightly night2").ok());
  EXPECT_EQ(Champion("s1"), s_new);
  EXPECT_EQ(Champion("s2"), s_new);
}

TEST_F(AliasTest, AliasesAreKeptPerBaseModel) {
  const int64_t on_a = CalibratedRun("night1", {"s"}, kBaseA);
  const int64_t on_b = CalibratedRun("night2", {"s"}, kBaseB);
  // Each base's first adapter is that base's champion.
  EXPECT_EQ(Champion("s", kBaseA), on_a);
  EXPECT_EQ(Champion("s", kBaseB), on_b);
  auto ambiguous = store_->AliasedAdapter("s", kChampion);
  EXPECT_EQ(ambiguous.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(ambiguous.status().message().find("2 base models"), std::string::npos)
      << ambiguous.status();
  EXPECT_EQ(store_->AliasedAdapter("s", kChampion, std::string(64, 'f')).status().code(),
            StatusCode::kNotFound);
  // An adapter file without lineage is kept under the unknown base ''.
  const int64_t unknown = CalibratedRun("night3", {"t"}, "");
  EXPECT_EQ(Champion("t", ""), unknown);
  EXPECT_EQ(store_->AliasedAdapter("s", "best").status().code(), StatusCode::kInvalidArgument);
}

TEST_F(AliasTest, CheckReportsAnAliasThatNamesNoAdapterOfItsScene) {
  CalibratedRun("night1", {"s"});
  const int64_t diagnostics = store_->ListArtifacts("night1-cal")->at(1).id;
  EXPECT_TRUE(store_->Check()->ok());
  {
    Db db;
    ASSERT_TRUE(db.Open(db_path_, SQLITE_OPEN_READWRITE).ok());
    ASSERT_TRUE(db.Exec("UPDATE aliases SET artifact = " + std::to_string(diagnostics) +
                        " WHERE alias = 'champion'").ok());
  }
  auto report = store_->Check();
  ASSERT_TRUE(report.ok());
  ASSERT_FALSE(report->ok());
  EXPECT_NE(report->problems[0].find("champion of scene s"), std::string::npos)
      << report->problems[0];
}

}  // namespace
}  // namespace fleetcal::storage
