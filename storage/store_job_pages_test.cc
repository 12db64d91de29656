// Pages of a run's jobs and their counts by kind and state, against reading
// every row and filtering in the test.
#include <map>

#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

class JobPagesTest : public StoreTest {
 protected:
  // 30 jobs of two kinds; scene ids that are substrings of each other and
  // one that needs escaping in JSON; states spread by index.
  void SetUp() override {
    StoreTest::SetUp();
    store_ = OpenStore();
    ASSERT_NE(store_, nullptr);
    RunRecord run;
    run.id = "run-p";
    std::vector<SceneRecord> scenes;
    std::vector<JobRecord> jobs;
    for (int i = 0; i < 30; ++i) {
      const std::string scene = i == 7 ? "s\"1" : "s" + std::to_string(i % 12);
      if (i < 12 || i == 7) scenes.push_back({scene, "/d/" + scene, {}});
      JobRecord j = MakeJob("run-p.j" + std::to_string(100 + i), "run-p");
      j.kind = i % 3 == 0 ? "calibrate" : "evaluate";
      j.scenes = {scene};
      if (i % 5 == 0) j.scenes.push_back("s1");  // a group holding s1 as well
      jobs.push_back(j);
    }
    ASSERT_TRUE(store_->CreateRun(run, scenes, jobs).ok());
    // Another run's jobs never show.
    MakeRun(*store_, "run-other", 3);
    std::vector<std::pair<JobRecord, std::string>> writes;
    for (int i = 0; i < 30; ++i) {
      JobRecord j = jobs[i];
      j.state = static_cast<JobState>(i % 6);
      writes.emplace_back(j, "moved");
    }
    ASSERT_TRUE(store_->UpdateJobs(writes).ok());
    auto all = store_->ListJobs("run-p");
    ASSERT_TRUE(all.ok());
    all_ = *all;
  }

  std::vector<std::string> Expected(const JobFilter& f, int64_t offset, int64_t limit) {
    std::vector<std::string> ids;
    int64_t seen = 0;
    for (const auto& j : all_) {
      if (!f.Matches(j)) continue;
      if (seen >= offset && (limit < 0 || seen < offset + limit)) ids.push_back(j.id);
      ++seen;
    }
    return ids;
  }

  std::vector<std::string> Page(const JobFilter& f, int64_t offset, int64_t limit) {
    auto page = store_->ListJobPage("run-p", f, offset, limit);
    EXPECT_TRUE(page.ok()) << page.status();
    std::vector<std::string> ids;
    for (const auto& j : page.ok() ? *page : std::vector<JobRecord>{}) ids.push_back(j.id);
    return ids;
  }

  std::unique_ptr<Store> store_;
  std::vector<JobRecord> all_;
};

TEST_F(JobPagesTest, PagesAreTheFilteredListInSubmitOrder) {
  const std::vector<JobFilter> filters = {
      {},
      {{JobState::kFailed}, ""},
      {{JobState::kQueued, JobState::kSucceeded}, ""},
      {{}, "s1"},    // not s10 or s11, and the groups that hold s1 too
      {{}, "s\"1"},  // quoted in the stored JSON
      {{JobState::kPending}, "s1"},
      {{}, "s"},     // a prefix of every scene, the scene of none
  };
  for (size_t k = 0; k < filters.size(); ++k) {
    for (int64_t offset : {0, 1, 4, 29, 40}) {
      for (int64_t limit : {-1, 0, 1, 3, 100}) {
        EXPECT_EQ(Page(filters[k], offset, limit), Expected(filters[k], offset, limit))
            << "filter " << k << " offset " << offset << " limit " << limit;
      }
    }
  }
  EXPECT_FALSE(Expected({{}, "s1"}, 0, -1).empty());
  EXPECT_TRUE(Expected({{}, "s"}, 0, -1).empty());
}

TEST_F(JobPagesTest, APageLeavesTheSpecsOutAndKeepsEveryOtherField) {
  auto page = store_->ListJobPage("run-p", {}, 0, -1);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->size(), all_.size());
  for (size_t i = 0; i < all_.size(); ++i) {
    const JobRecord& a = (*page)[i];
    const JobRecord& b = all_[i];
    EXPECT_TRUE(a.spec.empty()) << a.id;
    EXPECT_FALSE(b.spec.empty()) << b.id;
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.kind, b.kind);
    EXPECT_EQ(a.scenes, b.scenes);
    EXPECT_EQ(a.state, b.state);
    EXPECT_EQ(a.timings, b.timings);
    EXPECT_EQ(a.seq, b.seq);
  }
}

TEST_F(JobPagesTest, CountsByKindAreARecount) {
  std::map<std::pair<std::string, JobState>, int64_t> want;
  for (const auto& j : all_) ++want[{j.kind, j.state}];
  auto got = store_->CountJobsByKind("run-p");
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(*got, want);
  auto none = store_->CountJobsByKind("run-none");
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->empty());
}

}  // namespace
}  // namespace fleetcal::storage
