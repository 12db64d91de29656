// Bad inputs that reach the job system rather than a handler, over
// real processes on loopback: an adapter whose stored bytes no longer match
// their checksum, a store on a full disk, a store on a read-only file system.
// Each gives a clear error and a failed job (or a refused start), never a
// crash of the scheduler or a worker, and never a changed or lost earlier
// result. The disk cases mount a small tmpfs and are skipped where that is
// not allowed (not root).
#include <sys/mount.h>

#include <cstring>
#include <fstream>
#include <sstream>

#include "common/sha256.h"
#include "tests/loopback_cluster.h"

namespace fleetcal {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string ReadAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A tmpfs of `size` at `dir`, lazily unmounted on destruction (even while a
// process still holds files there).
class Tmpfs {
 public:
  Tmpfs(const fs::path& dir, const std::string& size) : dir_(dir) {
    fs::create_directories(dir);
    mounted_ = ::mount("tmpfs", dir.c_str(), "tmpfs", 0, ("size=" + size).c_str()) == 0;
  }
  ~Tmpfs() {
    if (mounted_) ::umount2(dir_.c_str(), MNT_DETACH);
  }
  bool mounted() const { return mounted_; }
  bool RemountReadOnly() {
    return ::mount(nullptr, dir_.c_str(), nullptr, MS_REMOUNT | MS_RDONLY, nullptr) == 0;
  }

 private:
  fs::path dir_;
  bool mounted_ = false;
};

class StoreFaultsTest : public testing::LoopbackClusterTest {
 protected:
  // The artifacts of a run's jobs: job -> sha256 (one artifact per job).
  std::map<std::string, std::string> ArtifactsOf(const std::string& run) {
    std::map<std::string, std::string> out;
    auto store = OpenStore();
    if (!store) return out;
    auto jobs = store->ListJobs(run);
    EXPECT_TRUE(jobs.ok());
    if (!jobs.ok()) return out;
    for (const auto& j : *jobs) {
      auto arts = store->ListArtifacts(j.id);
      if (arts.ok() && arts->size() == 1) out[j.id] = (*arts)[0].sha256;
    }
    return out;
  }
  // Every artifact of `before` still stored under its job, its bytes verified.
  void ExpectUnchanged(const std::map<std::string, std::string>& before) {
    auto store = OpenStore();
    ASSERT_TRUE(store);
    for (const auto& [job, sha] : before) {
      auto arts = store->ListArtifacts(job);
      ASSERT_TRUE(arts.ok());
      ASSERT_EQ(arts->size(), 1u) << job;
      EXPECT_EQ((*arts)[0].sha256, sha) << job;
      EXPECT_TRUE(store->ReadBlob(sha).ok()) << job;
    }
  }
  static json Job(const json& status, const std::string& id) {
    for (const auto& j : status["jobs"]) {
      if (j["id"] == id) return j;
    }
    return json();
  }
};

TEST_F(StoreFaultsTest, AdapterThatNoLongerMatchesItsChecksumFailsItsEvaluateJobOnly) {
  StartScheduler(3000);
  // The evaluate kind has no worker yet: the adapters are stored first.
  StartWorker("cal", 1, 50, 60'000, "sleep");
  std::string run = Submit(2, "sleep", "sleep_eval");
  ASSERT_FALSE(run.empty());
  json s = WaitFor(run, 20'000, [](const json& s) { return s["counts"]["succeeded"] == 2; });
  ASSERT_TRUE(s.is_object());
  const auto adapters = ArtifactsOf(run);
  const std::string victim = run + ".c0000";
  ASSERT_EQ(adapters.size(), 2u);
  // The disk flips one byte of s0's adapter (same size, so only the checksum tells).
  fs::path blob;
  {
    auto store = OpenStore();
    ASSERT_TRUE(store);
    blob = store->BlobPath(adapters.at(victim));
  }
  std::string bytes = ReadAll(blob);
  ASSERT_FALSE(bytes.empty());
  bytes[bytes.size() / 2] ^= 0x20;
  fs::permissions(blob, fs::perms::owner_write, fs::perm_options::add);
  std::ofstream(blob, std::ios::binary | std::ios::trunc) << bytes;

  // `fleetcal pull` refuses it and writes nothing.
  std::string out;
  const fs::path pulled = dir_ / "pulled";
  int rc = testing::RunCommand({FLEETCAL_BIN, "--log-level", "error", "pull", "s0", "-o",
                                pulled.string(), "--connect", endpoint_},
                               (dir_ / "pull.out").string(), &out);
  EXPECT_NE(rc, 0);
  EXPECT_NE(ReadAll(dir_ / "pull.out.err").find("match"), std::string::npos)
      << ReadAll(dir_ / "pull.out.err");
  EXPECT_FALSE(fs::exists(pulled / "adapter.bin"));

  // The evaluate worker fetches it, sees the mismatch and fails that job for
  // good (another attempt would fetch the same bytes); the other one succeeds.
  StartWorker("ev", 1, 50, 60'000, "sleep_eval");
  s = WaitForEnd(run, 30'000);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "failed") << s.dump();
  json bad = Job(s, run + ".e0000"), good = Job(s, run + ".e0001");
  EXPECT_EQ(bad["state"], "failed") << bad.dump();
  EXPECT_EQ(bad["attempt"], 1) << bad.dump();
  EXPECT_NE(bad["error"].get<std::string>().find("does not match"), std::string::npos) << bad.dump();
  EXPECT_EQ(good["state"], "succeeded") << good.dump();
  // The worker is alive and takes work.
  std::string next = Submit(1, "sleep_eval", "");
  s = WaitForEnd(next, 20'000);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "succeeded") << s.dump();
  StopAllGracefully();
  // The stored rows are as they were; `store check` names the damaged blob.
  auto store = OpenStore();
  ASSERT_TRUE(store);
  auto arts = store->ListArtifacts(victim);
  ASSERT_TRUE(arts.ok());
  ASSERT_EQ(arts->size(), 1u);
  EXPECT_EQ((*arts)[0].sha256, adapters.at(victim));
  EXPECT_EQ(store->ReadBlob(adapters.at(victim)).status().code(), StatusCode::kDataLoss);
  auto report = store->Check();
  ASSERT_TRUE(report.ok());
  ASSERT_EQ(report->problems.size(), 1u);
  EXPECT_NE(report->problems[0].find(victim), std::string::npos) << report->problems[0];
}

TEST_F(StoreFaultsTest, FullDiskFailsTheJobRetryablyAndARetryAfterwardsSucceeds) {
  Tmpfs disk(dir_ / "disk", "3m");
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (needs root)";
  db_ = (dir_ / "disk" / "fleetcal.db").string();
  StartScheduler(3000);
  StartWorker("w", 1, 50);
  const json blob = {{"blob_bytes", 100'000}};
  std::string first = Submit(2, "sleep", "", blob);
  ASSERT_EQ(WaitForEnd(first, 20'000)["state"], "succeeded");
  const auto earlier = ArtifactsOf(first);
  ASSERT_EQ(earlier.size(), 2u);

  // The disk fills up while the job runs: its result cannot be stored.
  std::string run = Submit(1, "sleep", "", {{"blob_bytes", 100'000}, {"sleep_ms", 1000}});
  ASSERT_TRUE(WaitFor(run, 20'000, [](const json& s) { return !JobsOn(s, "w").empty(); }).is_object());
  {
    std::ofstream filler(dir_ / "disk" / "filler", std::ios::binary);
    const std::string block(64 << 10, 'x');
    while (filler.write(block.data(), block.size())) {
    }
  }
  json s = WaitForEnd(run, 30'000);
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["state"], "failed") << s.dump();
  const json job = s["jobs"][0];
  EXPECT_EQ(job["attempt"], job["max_attempts"]) << job.dump();  // retried: it was retryable
  EXPECT_NE(job["error"].get<std::string>().find("No space left"), std::string::npos) << job.dump();

  // Space again: a retry stores it, and nothing earlier changed.
  fs::remove(dir_ / "disk" / "filler");
  auto retried = Request(protocol::Type::kRetry, {{"id", job["id"]}});
  ASSERT_TRUE(retried.ok()) << retried.status();
  EXPECT_EQ(WaitForEnd(run, 30'000)["state"], "succeeded");
  StopAllGracefully();
  ExpectUnchanged(earlier);
  auto store = OpenStore();
  ASSERT_TRUE(store);
  ExpectStoreChecks(*store);
}

TEST_F(StoreFaultsTest, ReadOnlyStoreRefusesToStartWithAClearErrorAndStaysUnchanged) {
  Tmpfs disk(dir_ / "disk", "3m");
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (needs root)";
  db_ = (dir_ / "disk" / "fleetcal.db").string();
  StartScheduler(3000);
  StartWorker("w", 1, 50);
  std::string run = Submit(2, "sleep", "");
  ASSERT_EQ(WaitForEnd(run, 20'000)["state"], "succeeded");
  StopAllGracefully();
  ASSERT_TRUE(disk.RemountReadOnly()) << std::strerror(errno);
  const std::string before = Sha256Hex(ReadAll(db_));

  StartScheduler(3000);
  EXPECT_EQ(scheduler_->Wait(10'000), 1);  // a clear failure, not a crash (signal) or a hang
  const std::string log = ReadAll(dir_ / "scheduler.log");
  EXPECT_NE(log.find(db_), std::string::npos) << log;
  EXPECT_NE(log.find("not writable"), std::string::npos) << log;
  EXPECT_EQ(Sha256Hex(ReadAll(db_)), before);

  // Still readable where it lies (`fleetcal store check`, the web page): the
  // read-only open cannot create the -shm file there and reads the file as
  // immutable, since the scheduler checkpointed and left no WAL.
  EXPECT_FALSE(fs::exists(db_ + "-shm"));
  auto store = OpenStore();
  ASSERT_TRUE(store);
  auto jobs = store->ListJobs(run);
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  ASSERT_EQ(jobs->size(), 2u);
  for (const auto& j : *jobs) EXPECT_EQ(j.state, storage::JobState::kSucceeded) << j.id;
  ExpectStoreChecks(*store);
  EXPECT_EQ(Sha256Hex(ReadAll(db_)), before);
}

}  // namespace
}  // namespace fleetcal
