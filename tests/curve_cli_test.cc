// CURVE and idempotent submit over real processes: `fleetcal keygen`, a
// scheduler started with --keys, client commands with --keys or
// $FLEETCAL_KEYS_DIR, and a client without keys that gets no answer.
#include <sys/stat.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "storage/store.h"
#include "tests/process.h"

namespace fleetcal {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class CurveCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ::unsetenv("FLEETCAL_KEYS_DIR");
    dir_ = fs::temp_directory_path() / ("fleetcal-curve-cli-" + RandomHex(4));
    fs::create_directories(dir_ / "segs" / "a");
    keys_ = (dir_ / "keys").string();
    list_ = (dir_ / "list.txt").string();
    std::ofstream(list_) << "a\t" << (dir_ / "segs" / "a").string() << "\n";
  }
  void TearDown() override {
    scheduler_.Kill();
    ::unsetenv("FLEETCAL_KEYS_DIR");
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  int Fleetcal(std::vector<std::string> args, std::string* out, std::string* err = nullptr) {
    args.insert(args.begin(), {FLEETCAL_BIN, "--log-level", "error"});
    const std::string file = (dir_ / "cli.out").string();
    int rc = testing::RunCommand(args, file, out);
    if (err) {
      std::ifstream in(file + ".err");
      err->assign(std::istreambuf_iterator<char>(in), {});
    }
    return rc;
  }
  void Keygen(const std::string& name) {
    std::string out;
    ASSERT_EQ(Fleetcal({"keygen", "--out", keys_, "--name", name}, &out), 0);
  }
  // Starts `fleetcal scheduler` with `extra` options; returns its endpoint.
  std::string StartScheduler(const std::vector<std::string>& extra) {
    const std::string endpoint_file = (dir_ / "endpoint").string();
    fs::remove(endpoint_file);
    std::vector<std::string> argv = {FLEETCAL_BIN, "scheduler", "--db", (dir_ / "f.db").string(),
                                     "--bind", "tcp://127.0.0.1:0", "--endpoint-file",
                                     endpoint_file};
    argv.insert(argv.end(), extra.begin(), extra.end());
    EXPECT_TRUE(scheduler_.Start(argv, (dir_ / "scheduler.log").string()));
    for (int i = 0; i < 1500 && !fs::exists(endpoint_file); ++i) {
      if (scheduler_.Wait(20) >= 0) break;  // exited
    }
    std::ifstream in(endpoint_file);
    std::string endpoint;
    std::getline(in, endpoint);
    return endpoint;
  }
  fs::path dir_;
  std::string keys_;
  std::string list_;
  testing::Process scheduler_;
};

TEST_F(CurveCliTest, KeygenWritesThePairAndRefusesToOverwrite) {
  std::string out, err;
  ASSERT_EQ(Fleetcal({"keygen", "--out", keys_, "--name", "worker", "--json"}, &out), 0);
  json j = json::parse(out);
  EXPECT_EQ(j["public_key"].get<std::string>().size(), 40u);
  struct stat st {};
  ASSERT_EQ(::stat((keys_ + "/worker.key_secret").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  std::ifstream pub(keys_ + "/worker.key");
  std::string text((std::istreambuf_iterator<char>(pub)), {});
  EXPECT_NE(text.find(j["public_key"].get<std::string>()), std::string::npos);

  EXPECT_EQ(Fleetcal({"keygen", "--out", keys_, "--name", "worker"}, &out, &err), 2);
  EXPECT_NE(err.find("worker.key"), std::string::npos) << err;
  EXPECT_NE(err.find("--force"), std::string::npos) << err;
  ASSERT_EQ(Fleetcal({"keygen", "--out", keys_, "--name", "worker", "--force", "--json"}, &out), 0);
  EXPECT_NE(json::parse(out)["public_key"], j["public_key"]);
}

TEST_F(CurveCliTest, KeyedSchedulerServesListedClientsOnly) {
  for (const char* name : {"scheduler", "client", "worker"}) Keygen(name);
  {
    std::ofstream allowed(keys_ + "/allowed_keys");
    for (const char* name : {"client", "worker"}) {
      std::ifstream in(keys_ + "/" + name + ".key");
      allowed << in.rdbuf();
    }
  }
  const std::string endpoint = StartScheduler({"--keys", keys_});
  ASSERT_FALSE(endpoint.empty()) << "the scheduler did not start";

  // --keys, and the same through the environment; the idempotency key makes a
  // repeated command the same run.
  std::string out, again;
  ASSERT_EQ(Fleetcal({"submit", list_, "--job-kinds", "sleep,", "--idempotency-key",
                      "cli-test-0001", "--connect", endpoint, "--keys", keys_},
                     &out),
            0);
  ::setenv("FLEETCAL_KEYS_DIR", keys_.c_str(), 1);
  ASSERT_EQ(Fleetcal({"submit", list_, "--job-kinds", "sleep,", "--idempotency-key",
                      "cli-test-0001", "--connect", endpoint},
                     &again),
            0);
  EXPECT_EQ(again, out);
  ASSERT_EQ(Fleetcal({"status", "--json", "--connect", endpoint}, &out), 0);
  EXPECT_EQ(json::parse(out)["runs"].size(), 1u) << out;
  ::unsetenv("FLEETCAL_KEYS_DIR");

  // A worker with the worker pair registers; one without keys never does.
  testing::Process keyed, plain;
  ASSERT_TRUE(keyed.Start({FLEETCAL_BIN, "worker", "--connect", endpoint, "--device", "cpu",
                           "--id", "keyed", "--keys", keys_},
                          (dir_ / "keyed.log").string()));
  ASSERT_TRUE(plain.Start({FLEETCAL_BIN, "worker", "--connect", endpoint, "--device", "cpu",
                           "--id", "plain"},
                          (dir_ / "plain.log").string()));
  json workers;
  for (int i = 0; i < 60 && workers.empty(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    if (Fleetcal({"status", "--json", "--connect", endpoint, "--keys", keys_}, &out) == 0) {
      workers = json::parse(out)["workers"];
    }
  }
  std::this_thread::sleep_for(std::chrono::seconds(2));  // time for "plain" to show, were it let in
  ASSERT_EQ(Fleetcal({"status", "--json", "--connect", endpoint, "--keys", keys_}, &out), 0);
  workers = json::parse(out)["workers"];
  ASSERT_EQ(workers.size(), 1u) << out;
  EXPECT_EQ(workers[0]["id"], "keyed");
  keyed.Kill();
  plain.Kill();

  // No keys: silence, exit 1, and a hint at the keys.
  std::string err;
  EXPECT_EQ(Fleetcal({"status", "--connect", endpoint}, &out, &err), 1);
  EXPECT_NE(err.find("FLEETCAL_KEYS_DIR"), std::string::npos) << err;
  scheduler_.Signal(SIGTERM);
  EXPECT_EQ(scheduler_.Wait(10'000), 0);
  storage::StoreOptions so;
  so.path = (dir_ / "f.db").string();
  so.read_only = true;
  auto store = storage::Store::Open(so);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ((*store)->ListRuns()->size(), 1u);
}

TEST_F(CurveCliTest, SchedulerRefusesBadKeysAndAnOpenBindWithout) {
  Keygen("scheduler");
  std::string out, err;
  // No allowlist in the folder.
  StartScheduler({"--keys", keys_});
  EXPECT_EQ(scheduler_.Wait(10'000), 2);
  std::ifstream log((dir_ / "scheduler.log").string());
  std::string text((std::istreambuf_iterator<char>(log)), {});
  EXPECT_NE(text.find(keys_ + "/allowed_keys"), std::string::npos) << text;
  EXPECT_FALSE(fs::exists(dir_ / "f.db"));
  // A public bind without keys.
  testing::Process open;
  ASSERT_TRUE(open.Start({FLEETCAL_BIN, "scheduler", "--db", (dir_ / "f.db").string(), "--bind",
                          "tcp://0.0.0.0:0"},
                         (dir_ / "open.log").string()));
  EXPECT_EQ(open.Wait(10'000), 2);
  std::ifstream olog((dir_ / "open.log").string());
  std::string otext((std::istreambuf_iterator<char>(olog)), {});
  EXPECT_NE(otext.find("--insecure"), std::string::npos) << otext;
  // A client and a worker whose key files are missing stop at once (exit 2),
  // naming the file, instead of talking without CURVE or timing out.
  EXPECT_EQ(Fleetcal({"status", "--connect", "tcp://127.0.0.1:1", "--keys", keys_}, &out, &err),
            2);
  EXPECT_NE(err.find(keys_ + "/client.key_secret"), std::string::npos) << err;
  EXPECT_EQ(Fleetcal({"worker", "--connect", "tcp://127.0.0.1:1", "--device", "cpu", "--keys",
                      keys_},
                     &out, &err),
            2);
  std::ifstream wlog((dir_ / "cli.out").string());
  std::string wtext((std::istreambuf_iterator<char>(wlog)), {});
  EXPECT_NE((wtext + err).find(keys_ + "/worker.key_secret"), std::string::npos) << wtext << err;
}

}  // namespace
}  // namespace fleetcal
