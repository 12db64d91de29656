// Results, blobs and Check: the blob-then-row commit, stale attempts, crashes
// between the two, and corrupt bytes.
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <thread>

#include "common/sha256.h"
#include "storage/blobs.h"
#include "storage/store.h"
#include "storage/store_test_util.h"

namespace fleetcal::storage {
namespace {

ArtifactInput Adapter(const std::string& bytes) {
  ArtifactInput a;
  a.kind = "adapter";
  a.name = "adapter.safetensors";
  a.bytes = bytes;
  a.sha256 = Sha256Hex(bytes);
  return a;
}

std::vector<MetricRecord> Metrics(const std::string& scene) {
  return {{"", "", scene, "calibrated", "ate_m", 0.25}, {"", "", scene, "pretrained", "ate_m", 1.5}};
}

class ResultTest : public StoreTest {
 protected:
  void SetUp() override {
    StoreTest::SetUp();
    store_ = OpenStore();
    MakeRun(*store_, "r", 2);
    StartJob(*store_, "r-j0", 1);
  }
  JobRecord Succeeded(const std::string& id, int attempt) {
    JobRecord job = *store_->GetJob(id);
    job.state = JobState::kSucceeded;
    job.attempt = attempt;
    job.lease_owner = "";
    job.timings["finished"] = 5;
    return job;
  }
  std::unique_ptr<Store> store_;
};

TEST_F(ResultTest, CommitMakesArtifactsMetricsAndJobVisibleTogether) {
  std::string bytes = "adapter weights " + std::string(1000, 'w');
  ArtifactInput traj;
  traj.kind = "trajectory";
  traj.name = "traj.txt";
  traj.bytes = "0 0 0";
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 1), {Adapter(bytes), traj},
                                   Metrics("scene-r-j0")).ok());
  EXPECT_EQ(store_->GetJob("r-j0")->state, JobState::kSucceeded);
  auto artifacts = store_->ListArtifacts("r-j0");
  ASSERT_EQ(artifacts->size(), 2u);
  const ArtifactRecord& a = (*artifacts)[0];
  EXPECT_EQ(a.sha256, Sha256Hex(bytes));
  EXPECT_EQ(a.bytes, static_cast<int64_t>(bytes.size()));
  EXPECT_EQ(a.attempt, 1);
  EXPECT_EQ((*artifacts)[1].sha256, Sha256Hex("0 0 0"));  // computed when not claimed
  // Layout: <db>.blobs/ab/abcdef...
  std::string sha = a.sha256;
  EXPECT_EQ(store_->BlobPath(sha), db_path_ + ".blobs/" + sha.substr(0, 2) + "/" + sha);
  EXPECT_TRUE(std::filesystem::exists(store_->BlobPath(sha)));
  EXPECT_EQ(*store_->ReadBlob(sha), bytes);
  EXPECT_EQ(store_->GetArtifact(a.id)->name, "adapter.safetensors");
  EXPECT_EQ(*store_->ArtifactBytes(), static_cast<int64_t>(bytes.size() + 5));

  // The adapter is found by the scene of its job, in its run or any run.
  auto latest = store_->LatestAdapterForScene("scene-r-j0");
  ASSERT_TRUE(latest.ok()) << latest.status();
  EXPECT_EQ(latest->id, a.id);
  EXPECT_TRUE(store_->LatestAdapterForScene("scene-r-j0", "r").ok());
  EXPECT_EQ(store_->LatestAdapterForScene("scene-r-j0", "other").status().code(),
            StatusCode::kNotFound);
  EXPECT_EQ(store_->LatestAdapterForScene("scene-r-j1").status().code(), StatusCode::kNotFound);

  auto metrics = store_->ListMetrics("r");
  ASSERT_EQ(metrics->size(), 2u);
  EXPECT_EQ((*metrics)[0].job, "r-j0");
  EXPECT_DOUBLE_EQ((*metrics)[0].value, 0.25);
  EXPECT_EQ(store_->ListMetricsForScene("scene-r-j0")->size(), 2u);

  auto report = store_->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->integrity_message;
  EXPECT_EQ(report->blobs_checked, 2);
  EXPECT_EQ(report->orphan_blobs, 0);
}

TEST_F(ResultTest, NewerAdapterForASceneWins) {
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 1), {Adapter("old")}, {}).ok());
  StartJob(*store_, "r-j1", 1);
  ArtifactInput newer = Adapter("new");
  newer.scenes = {"scene-r-j0", "scene-r-j1"};  // a multi-scene adapter
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j1", 1), {newer}, {}).ok());
  EXPECT_EQ(store_->LatestAdapterForScene("scene-r-j0")->sha256, Sha256Hex("new"));
}

TEST_F(ResultTest, StaleOrDuplicateAttemptChangesNothing) {
  // The job was requeued and is running attempt 2 elsewhere.
  StartJob(*store_, "r-j0", 2);
  JobRecord before = *store_->GetJob("r-j0");
  size_t events_before = store_->ListEvents("r-j0")->size();
  std::string bytes = "late bytes of attempt 1";
  Status status = store_->CommitResult(Succeeded("r-j0", 1), {Adapter(bytes)}, Metrics("s"));
  EXPECT_EQ(status.code(), StatusCode::kFailedPrecondition) << status;
  JobRecord after = *store_->GetJob("r-j0");
  EXPECT_EQ(after.state, JobState::kRunning);
  EXPECT_EQ(after.attempt, 2);
  EXPECT_EQ(after.timings, before.timings);
  EXPECT_TRUE(store_->ListArtifacts("r-j0")->empty());
  EXPECT_TRUE(store_->ListMetrics("r")->empty());
  EXPECT_EQ(store_->ListEvents("r-j0")->size(), events_before);
  EXPECT_FALSE(std::filesystem::exists(store_->BlobPath(Sha256Hex(bytes))));

  // The current attempt commits; a duplicate of it afterwards stores nothing.
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 2), {Adapter("a2")}, Metrics("s")).ok());
  EXPECT_EQ(store_->CommitResult(Succeeded("r-j0", 2), {Adapter("a2")}, Metrics("s")).code(),
            StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->ListArtifacts("r-j0")->size(), 1u);
  EXPECT_EQ(store_->ListMetrics("r")->size(), 2u);

  // A job that is not running (queued, cancelled, ...) takes no result either.
  EXPECT_EQ(store_->CommitResult(Succeeded("r-j1", 0), {}, {}).code(),
            StatusCode::kFailedPrecondition);
  JobRecord ghost = MakeJob("ghost", "r", JobState::kSucceeded);
  EXPECT_EQ(store_->CommitResult(ghost, {}, {}).code(), StatusCode::kNotFound);
}

TEST_F(ResultTest, WrongClaimedChecksumStoresNothing) {
  ArtifactInput a = Adapter("real bytes");
  a.sha256 = Sha256Hex("other bytes");
  EXPECT_EQ(store_->CommitResult(Succeeded("r-j0", 1), {a}, {}).code(), StatusCode::kDataLoss);
  EXPECT_EQ(store_->GetJob("r-j0")->state, JobState::kRunning);
  EXPECT_TRUE(store_->ListArtifacts("r-j0")->empty());
}

TEST_F(ResultTest, FaultAfterBlobsAreDurableLeavesNoVisibleArtifact) {
  StoreOptions options;
  options.path = db_path_;
  std::vector<std::string> points;
  options.fault_hook = [&points](const std::string& point) {
    points.push_back(point);
    return IoError("injected crash at " + point);
  };
  auto faulty = OpenStore(options);
  std::string bytes = "adapter that never commits";
  Status status = faulty->CommitResult(Succeeded("r-j0", 1), {Adapter(bytes)}, Metrics("s"));
  EXPECT_FALSE(status.ok());
  EXPECT_EQ(points, std::vector<std::string>{kFaultResultBlobsDurable});
  faulty.reset();

  // The bytes reached disk (durable before the row), yet nothing shows them.
  EXPECT_TRUE(std::filesystem::exists(store_->BlobPath(Sha256Hex(bytes))));
  EXPECT_TRUE(store_->ListArtifacts("r-j0")->empty());
  EXPECT_TRUE(store_->ListMetrics("r")->empty());
  EXPECT_EQ(store_->LatestAdapterForScene("scene-r-j0").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(store_->GetJob("r-j0")->state, JobState::kRunning);
  auto report = store_->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok());
  EXPECT_EQ(report->orphan_blobs, 1);

  // The retried result commits normally and adopts the orphan.
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 1), {Adapter(bytes)}, {}).ok());
  EXPECT_EQ(store_->Check()->orphan_blobs, 0);
}

TEST_F(ResultTest, ProcessKilledBeforeRowCommitLeavesNoVisibleArtifact) {
  std::string bytes = "adapter of a process that dies";
  store_.reset();
  pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // The child dies the hard way, with the transaction open, as kill -9 would.
    StoreOptions options;
    options.path = db_path_;
    options.fault_hook = [](const std::string&) -> Status { _exit(42); };
    auto store = Store::Open(options);
    if (!store.ok()) _exit(1);
    JobRecord job = *(*store)->GetJob("r-j0");
    job.state = JobState::kSucceeded;
    (void)(*store)->CommitResult(job, {Adapter(bytes)}, Metrics("s"));
    _exit(2);
  }
  int wstatus = 0;
  ASSERT_EQ(waitpid(child, &wstatus, 0), child);
  ASSERT_TRUE(WIFEXITED(wstatus));
  ASSERT_EQ(WEXITSTATUS(wstatus), 42);

  auto store = OpenStore();
  EXPECT_TRUE(std::filesystem::exists(store->BlobPath(Sha256Hex(bytes))));
  EXPECT_TRUE(store->ListArtifacts("r-j0")->empty());
  EXPECT_TRUE(store->ListMetrics("r")->empty());
  EXPECT_EQ(store->GetJob("r-j0")->state, JobState::kRunning);
  auto report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->integrity_message;
}

TEST_F(ResultTest, CorruptBlobIsDataLossOnReadAndInCheck) {
  std::string bytes = "sixteen bytes!!!";
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 1), {Adapter(bytes)}, {}).ok());
  std::string sha = Sha256Hex(bytes);
  { std::ofstream(store_->BlobPath(sha), std::ios::binary | std::ios::trunc) << "sixteen bytes!!?"; }
  auto read = store_->ReadBlob(sha);
  EXPECT_EQ(read.status().code(), StatusCode::kDataLoss) << read.status();
  auto report = store_->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_FALSE(report->ok());
  ASSERT_EQ(report->problems.size(), 1u);
  EXPECT_NE(report->problems[0].find("corrupt"), std::string::npos) << report->problems[0];

  std::filesystem::remove(store_->BlobPath(sha));
  EXPECT_EQ(store_->ReadBlob(sha).status().code(), StatusCode::kNotFound);
  report = store_->Check();
  ASSERT_EQ(report->problems.size(), 1u);
  EXPECT_NE(report->problems[0].find("missing"), std::string::npos) << report->problems[0];
  EXPECT_EQ(store_->ReadBlob("../../etc/passwd").status().code(), StatusCode::kInvalidArgument);
}

TEST_F(ResultTest, SpooledFileBecomesAnArtifact) {
  std::string bytes(100000, 'z');
  std::string file = (dir_ / "upload.part").string();
  { std::ofstream(file, std::ios::binary) << bytes; }
  EXPECT_EQ(store_->PutBlobFile(file, Sha256Hex("not it")).code(), StatusCode::kDataLoss);
  ASSERT_TRUE(store_->PutBlobFile(file, Sha256Hex(bytes)).ok());
  EXPECT_FALSE(std::filesystem::exists(file));  // moved, not copied
  ArtifactInput a;
  a.kind = "ply";
  a.name = "scene.ply";
  a.sha256 = Sha256Hex(bytes);  // no bytes: they are in the blob folder already
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 1), {a}, {}).ok());
  EXPECT_EQ(store_->ListArtifacts("r-j0")->at(0).bytes, 100000);
  EXPECT_EQ(store_->ReadBlob(a.sha256)->size(), bytes.size());
}

TEST_F(ResultTest, PutBlobIsIdempotentAndLeavesNoTemporaries) {
  auto a = store_->PutBlob("same");
  auto b = store_->PutBlob("same");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a, *b);
  EXPECT_EQ(*a, Sha256Hex("same"));
  size_t files = 0;
  for (auto& e : std::filesystem::recursive_directory_iterator(db_path_ + ".blobs")) {
    if (e.is_regular_file()) {
      ++files;
      EXPECT_EQ(e.path().filename().string(), *a);
    }
  }
  EXPECT_EQ(files, 1u);
}

TEST_F(ResultTest, BatchCommitsEachResultOrRefusesItAlone) {
  MakeRun(*store_, "b", 3);
  StartJob(*store_, "b-j0", 1);
  StartJob(*store_, "b-j1", 2);  // requeued: attempt 1's result is stale
  StartJob(*store_, "b-j2", 1);
  ArtifactInput corrupt = Adapter("real bytes");
  corrupt.sha256 = Sha256Hex("claimed bytes");
  std::vector<Store::ResultInput> batch(4);
  batch[0] = {Succeeded("b-j0", 1), {Adapter("a0")}, Metrics("scene-b-j0")};
  batch[1] = {Succeeded("b-j1", 1), {Adapter("stale")}, Metrics("scene-b-j1")};
  batch[2] = {Succeeded("b-j2", 1), {corrupt}, Metrics("scene-b-j2")};
  batch[3] = {Succeeded("r-j0", 1), {Adapter("r0")}, {}};
  std::vector<Status> st = store_->CommitResults(std::move(batch));
  ASSERT_EQ(st.size(), 4u);
  EXPECT_TRUE(st[0].ok()) << st[0];
  EXPECT_EQ(st[1].code(), StatusCode::kFailedPrecondition) << st[1];
  EXPECT_EQ(st[2].code(), StatusCode::kDataLoss) << st[2];
  EXPECT_TRUE(st[3].ok()) << st[3];
  EXPECT_EQ(store_->GetJob("b-j0")->state, JobState::kSucceeded);
  EXPECT_EQ(store_->GetJob("r-j0")->state, JobState::kSucceeded);
  EXPECT_EQ(store_->GetJob("b-j1")->state, JobState::kRunning);
  EXPECT_EQ(store_->GetJob("b-j1")->attempt, 2);
  EXPECT_EQ(store_->GetJob("b-j2")->state, JobState::kRunning);
  EXPECT_EQ(store_->ListArtifacts("b-j0")->size(), 1u);
  EXPECT_TRUE(store_->ListArtifacts("b-j1")->empty());
  EXPECT_TRUE(store_->ListArtifacts("b-j2")->empty());
  EXPECT_FALSE(std::filesystem::exists(store_->BlobPath(Sha256Hex("stale"))));
  EXPECT_EQ(store_->ListMetrics("b")->size(), 2u);  // b-j0's two only
  EXPECT_TRUE(store_->Check()->ok());
}

TEST_F(ResultTest, FaultInABatchLeavesNoneOfItsResultsVisible) {
  store_.reset();
  StoreOptions o;
  o.fault_hook = [](const std::string& point) {
    return point == kFaultResultBlobsDurable ? IoError("crash") : Status::Ok();
  };
  store_ = OpenStore(o);
  StartJob(*store_, "r-j1", 1);
  std::vector<Store::ResultInput> batch(2);
  batch[0] = {Succeeded("r-j0", 1), {Adapter("x0")}, Metrics("s0")};
  batch[1] = {Succeeded("r-j1", 1), {Adapter("x1")}, Metrics("s1")};
  std::vector<Status> st = store_->CommitResults(std::move(batch));
  EXPECT_FALSE(st[0].ok());
  EXPECT_FALSE(st[1].ok());
  for (const char* id : {"r-j0", "r-j1"}) {
    EXPECT_EQ(store_->GetJob(id)->state, JobState::kRunning) << id;
    EXPECT_TRUE(store_->ListArtifacts(id)->empty()) << id;
  }
  EXPECT_TRUE(store_->ListMetrics("r")->empty());
}

TEST_F(ResultTest, BackgroundCheckpointerKeepsTheWalFromGrowing) {
  store_.reset();
  StoreOptions o;
  o.background_checkpoint = true;
  o.checkpoint_interval_ms = 10;
  store_ = OpenStore(o);
  // Autocheckpoint is off on the writer: only the background thread copies
  // the WAL back. Write well past SQLite's 1000-page default, in rounds.
  MakeRun(*store_, "big", 200);
  for (int round = 0; round < 50 && store_->BackgroundCheckpoints() == 0; ++round) {
    for (int i = 0; i < 200; ++i) StartJob(*store_, "big-j" + std::to_string(i), round + 1);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_GT(store_->BackgroundCheckpoints(), 0);
  // What was written is all there, read through a second connection too.
  StoreOptions ro;
  ro.read_only = true;
  auto reader = OpenStore(ro);
  ASSERT_TRUE(reader);
  EXPECT_EQ(reader->GetJob("big-j7")->state, JobState::kRunning);
  EXPECT_TRUE(store_->Check()->ok());
  o.checkpoint_interval_ms = 0;
  o.path = db_path_ + "-other";
  EXPECT_EQ(Store::Open(o).status().code(), StatusCode::kInvalidArgument);
}

TEST_F(ResultTest, SpooledUploadBecomesABlobOnlyWhenItsHashMatches) {
  std::string part1(300'000, 'a'), part2 = "tail of the adapter";
  std::string sha = Sha256Hex(part1 + part2);
  auto spool = store_->StartSpool();
  ASSERT_TRUE(spool.ok()) << spool.status();
  ASSERT_TRUE((*spool)->Append(part1).ok());
  ASSERT_TRUE((*spool)->Append(part2).ok());
  EXPECT_EQ((*spool)->size(), static_cast<int64_t>(part1.size() + part2.size()));
  auto done = (*spool)->Finish(sha);
  ASSERT_TRUE(done.ok()) << done.status();
  EXPECT_EQ(*done, sha);
  EXPECT_EQ(*store_->ReadBlob(sha), part1 + part2);
  ArtifactInput a;
  a.kind = "adapter";
  a.name = "adapter.safetensors";
  a.sha256 = sha;  // bytes empty: the blob is already durable
  ASSERT_TRUE(store_->CommitResult(Succeeded("r-j0", 1), {a}, {}).ok());
  EXPECT_EQ((*store_->ListArtifacts("r-j0"))[0].bytes,
            static_cast<int64_t>(part1.size() + part2.size()));

  // Corrupt in transit: DataLoss, no blob under either name, no temporary.
  auto bad = store_->StartSpool();
  ASSERT_TRUE(bad.ok());
  ASSERT_TRUE((*bad)->Append("not what was claimed").ok());
  std::string claimed = Sha256Hex("what was claimed");
  EXPECT_EQ((*bad)->Finish(claimed).status().code(), StatusCode::kDataLoss);
  bad->reset();
  EXPECT_FALSE(std::filesystem::exists(store_->BlobPath(claimed)));
  EXPECT_FALSE(std::filesystem::exists(store_->BlobPath(Sha256Hex("not what was claimed"))));
  // Abandoned half way (the worker died): the temporary goes with the spool.
  auto abandoned = store_->StartSpool();
  ASSERT_TRUE(abandoned.ok());
  ASSERT_TRUE((*abandoned)->Append("half").ok());
  abandoned->reset();
  size_t left = 0;
  for (auto& e : std::filesystem::directory_iterator(db_path_ + ".blobs/spool")) {
    (void)e;
    ++left;
  }
  EXPECT_EQ(left, 0u);
  EXPECT_TRUE(store_->Check()->ok());
}

}  // namespace
}  // namespace fleetcal::storage
