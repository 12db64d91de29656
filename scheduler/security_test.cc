// CURVE on the scheduler, in-process on loopback: listed clients and workers
// are served; a peer with no key, a wrong server key or an unlisted key gets
// no answer and changes nothing in the store; and the ROUTER fails closed when
// no ZAP handler answers.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "common/curve.h"
#include "common/ids.h"
#include "scheduler/client.h"
#include "scheduler/scheduler.h"
#include "scheduler/security.h"
#include "storage/store.h"
#include "worker/worker.h"

namespace fleetcal::scheduler {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A refused peer looks like silence: this long is plenty on loopback for a
// listed one (its requests below answer in milliseconds).
constexpr int kRefusedWaitMs = 1500;

class CurveSchedulerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-curve-sched-" + RandomHex(4));
    keys_ = (dir_ / "keys").string();
    for (const char* name : {"scheduler", "worker", "client", "stranger"}) {
      ASSERT_TRUE(curve::WriteKeyPair(keys_, name, *curve::NewKeyPair(), false).ok());
    }
    std::ofstream(keys_ + "/allowed_keys")
        << "# worker and client\n"
        << *curve::ReadPublicKeyFile(keys_ + "/worker.key") << "\n"
        << *curve::ReadPublicKeyFile(keys_ + "/client.key") << "\n";
    options_.db = (dir_ / "t.db").string();
    options_.bind = "tcp://127.0.0.1:0";
    options_.heartbeat_ms = 100;
    options_.lease_ms = 2000;
    options_.secret_key_file = keys_ + "/scheduler.key_secret";
    options_.allowed_keys_file = keys_ + "/allowed_keys";
  }
  void TearDown() override {
    stop_workers_ = true;
    for (auto& t : worker_threads_) t.join();
    workers_.clear();
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    scheduler_.reset();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  void StartScheduler() {
    auto s = Scheduler::Create(options_, &clock_);
    ASSERT_TRUE(s.ok()) << s.status();
    scheduler_ = std::move(*s);
    thread_ = std::thread([this] { (void)scheduler_->Run(stop_); });
  }
  // The keys of `own` (a name in keys_), talking to the server key of `server`.
  curve::ClientKeys Keys(const std::string& own, const std::string& server = "scheduler") {
    curve::ClientKeys k;
    k.server_public = *curve::ReadPublicKeyFile(keys_ + "/" + server + ".key");
    k.own = *curve::ReadSecretKeyFile(keys_ + "/" + own + ".key_secret");
    return k;
  }
  StatusOr<protocol::Message> Ask(const curve::ClientKeys& keys, protocol::Type t, json body,
                                  int timeout_ms = 5000) {
    ASSIGN_OR_RETURN(auto c, Client::Connect(scheduler_->endpoint(), timeout_ms, &keys));
    return c->Request(protocol::Make(t, std::move(body)));
  }
  static json SubmitBody(const std::string& kind, const std::string& tag) {
    return {{"segments", {{{"scene", "s0"}, {"path", "/x"}}}},
            {"tag", tag},
            {"kinds", {{"calibrate", kind}, {"evaluate", ""}}}};
  }
  void StartWorker(const std::string& id, const curve::ClientKeys& keys,
                   const HandlerRegistry* reg) {
    worker::WorkerOptions wo;
    wo.connect = scheduler_->endpoint();
    wo.id = id;
    wo.heartbeat_ms = 100;
    wo.scratch_root = (dir_ / id).string();
    wo.curve_keys = keys;
    workers_.push_back(std::make_unique<worker::Worker>(wo, reg));
    worker::Worker* w = workers_.back().get();
    worker_threads_.emplace_back([this, w] { (void)w->Run(stop_workers_); });
  }
  // registry_ with kind "echo": counts its runs in ran_, returns an adapter.
  HandlerRegistry& EchoRegistry() {
    registry_.Register("echo", [this](const JobSpec& spec, JobContext&) -> StatusOr<JobResult> {
      ++ran_;
      JobResult r;
      r.artifacts.push_back({"adapter", "a.bin", "bytes of " + spec.job, "", spec.scenes});
      return r;
    });
    return registry_;
  }
  // The run's status once it is no longer active (or the last one seen, 10 s on).
  json WaitForEnd(const std::string& run) {
    json b;
    for (int i = 0; i < 200; ++i) {
      auto r = Ask(Keys("client"), protocol::Type::kStatus, {{"run", run}});
      if (r.ok()) {
        b = r->body;
        if (b["state"] != "active") break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return b;
  }
  // A worker `refused_id` starts first and must never hold the submitted
  // echo job; then `served_id` starts and runs it, exactly once.
  void ExpectOnlyTheSecondWorkerRuns(const std::string& refused_id,
                                     const curve::ClientKeys& refused_keys,
                                     const std::string& served_id,
                                     const curve::ClientKeys& served_keys) {
    HandlerRegistry& reg = EchoRegistry();
    StartWorker(refused_id, refused_keys, &reg);
    auto sub = Ask(Keys("client"), protocol::Type::kSubmit, SubmitBody("echo", "w"));
    ASSERT_TRUE(sub.ok()) << sub.status();
    const std::string run = sub->body["run"].get<std::string>();
    std::this_thread::sleep_for(std::chrono::milliseconds(kRefusedWaitMs));
    auto st = Ask(Keys("client"), protocol::Type::kStatus, {{"run", run}});
    ASSERT_TRUE(st.ok()) << st.status();
    EXPECT_EQ(st->body["workers"].size(), 0u) << st->body.dump();
    EXPECT_EQ(st->body["counts"]["queued"], 1) << st->body.dump();
    EXPECT_EQ(ran_.load(), 0);

    StartWorker(served_id, served_keys, &reg);
    json b = WaitForEnd(run);
    EXPECT_EQ(b["state"], "succeeded") << b.dump();
    ASSERT_EQ(b["workers"].size(), 1u) << b.dump();
    EXPECT_EQ(b["workers"][0]["id"], served_id);
    EXPECT_EQ(ran_.load(), 1);
  }
  // Runs in the store, read through a connection of its own.
  std::vector<storage::RunRecord> StoredRuns() {
    storage::StoreOptions so;
    so.path = options_.db;
    so.read_only = true;
    auto store = storage::Store::Open(so);
    EXPECT_TRUE(store.ok()) << store.status();
    if (!store.ok()) return {};
    auto runs = (*store)->ListRuns();
    EXPECT_TRUE(runs.ok()) << runs.status();
    return runs.ok() ? *runs : std::vector<storage::RunRecord>{};
  }

  SystemClock clock_;
  // Members, not locals of a test: the workers use them until TearDown joins
  // them (the unlisted one keeps reconnecting, and says HELLO with its kinds).
  HandlerRegistry registry_;
  std::atomic<int> ran_{0};
  fs::path dir_;
  std::string keys_;
  SchedulerOptions options_;
  std::unique_ptr<Scheduler> scheduler_;
  std::atomic<bool> stop_{false}, stop_workers_{false};
  std::thread thread_;
  std::vector<std::unique_ptr<worker::Worker>> workers_;
  std::vector<std::thread> worker_threads_;
};

TEST_F(CurveSchedulerTest, ListedClientIsServedOthersAreRefusedAndChangeNothing) {
  StartScheduler();
  auto listed = Ask(Keys("client"), protocol::Type::kSubmit, SubmitBody("sleep", "listed"));
  ASSERT_TRUE(listed.ok()) << listed.status();
  const std::string run = listed->body["run"].get<std::string>();

  curve::ClientKeys no_key;  // plain NULL mechanism
  curve::ClientKeys wrong_server = Keys("client", "stranger");
  curve::ClientKeys unlisted = Keys("stranger");
  for (const auto* keys : {&no_key, &wrong_server, &unlisted}) {
    SCOPED_TRACE(keys == &no_key ? "no key" : keys == &wrong_server ? "wrong server key"
                                                                    : "unlisted key");
    auto r = Ask(*keys, protocol::Type::kSubmit, SubmitBody("sleep", "refused"), kRefusedWaitMs);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kUnavailable) << r.status();
    EXPECT_FALSE(Ask(*keys, protocol::Type::kStatus, json::object(), kRefusedWaitMs).ok());
  }
  // The listed client still gets answers, and sees only its own run.
  auto status = Ask(Keys("client"), protocol::Type::kStatus, json::object());
  ASSERT_TRUE(status.ok()) << status.status();
  ASSERT_EQ(status->body["runs"].size(), 1u) << status->body.dump();
  EXPECT_EQ(status->body["runs"][0]["run"], run);
  auto stored = StoredRuns();
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_EQ(stored[0].id, run);
  EXPECT_EQ(stored[0].tag, "listed");
}

TEST_F(CurveSchedulerTest, OnlyAListedWorkerGetsJobs) {
  StartScheduler();
  // The unlisted worker never registers, so the job waits for the listed one.
  ExpectOnlyTheSecondWorkerRuns("intruder", Keys("stranger"), "listed", Keys("worker"));
}

TEST_F(CurveSchedulerTest, KeyBoundToAWorkerIdActsAsThatWorkerOnly) {
  std::ofstream(keys_ + "/allowed_keys")
      << *curve::ReadPublicKeyFile(keys_ + "/worker.key") << " worker=gpu-7  # bound\n"
      << *curve::ReadPublicKeyFile(keys_ + "/client.key") << "\n";
  StartScheduler();
  // The bound key under another worker's id is admitted by CURVE, but its
  // HELLO (and everything after) is refused, so it never holds a job; under
  // its own id the same key is served.
  ExpectOnlyTheSecondWorkerRuns("gpu-8", Keys("worker"), "gpu-7", Keys("worker"));
}

TEST_F(CurveSchedulerTest, BadKeyFilesStopStartUpBeforeTheStoreIsTouched) {
  ::chmod(options_.secret_key_file.c_str(), 0644);
  auto s = Scheduler::Create(options_, &clock_);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.status().message().find(options_.secret_key_file), std::string::npos) << s.status();
  EXPECT_FALSE(fs::exists(options_.db));

  ::chmod(options_.secret_key_file.c_str(), 0600);
  std::ofstream(options_.allowed_keys_file) << "not a key\n";
  s = Scheduler::Create(options_, &clock_);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find(options_.allowed_keys_file + " line 1"), std::string::npos)
      << s.status();
  EXPECT_FALSE(fs::exists(options_.db));
}

TEST(SchedulerOptionsTest, PublicBindNeedsKeysOrInsecure) {
  SchedulerOptions o;
  o.bind = "tcp://0.0.0.0:5555";
  EXPECT_EQ(o.Check().code(), StatusCode::kInvalidArgument);
  o.secret_key_file = "scheduler.key_secret";
  EXPECT_EQ(o.Check().code(), StatusCode::kInvalidArgument);  // no allowlist
  o.allowed_keys_file = "allowed_keys";
  EXPECT_TRUE(o.Check().ok());
  SchedulerOptions insecure;
  insecure.bind = "tcp://0.0.0.0:5555";
  insecure.insecure = true;
  EXPECT_TRUE(insecure.Check().ok());
}

TEST(SchedulerOptionsTest, PublicWebPageNeedsHttpPublicEvenWithKeys) {
  // The web page and JSON API have no authentication and serve artifacts:
  // CURVE keys on the ZeroMQ socket do not cover them, nor does --insecure.
  SchedulerOptions o;
  o.secret_key_file = "scheduler.key_secret";
  o.allowed_keys_file = "allowed_keys";
  o.bind = "tcp://0.0.0.0:5555";
  for (const std::string http : {"127.0.0.1:8080", "8080", "localhost:0", "[::1]:8080"}) {
    o.http = http;
    EXPECT_TRUE(o.Check().ok()) << http << ": " << o.Check();
  }
  for (const std::string http : {"0.0.0.0:8080", "10.1.2.3:8080", "[::]:8080"}) {
    o.http = http;
    o.insecure = true;
    Status st = o.Check();
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << http;
    EXPECT_NE(st.message().find("--http-public"), std::string::npos) << st;
    o.http_public = true;
    EXPECT_TRUE(o.Check().ok()) << http << ": " << o.Check();
    o.http_public = false;
  }
}

TEST(ZapVerdictTest, AdmitsOnlyListedCurveKeysInOurDomain) {
  auto pair = *curve::NewKeyPair();
  uint8_t raw[32];
  ASSERT_NE(zmq_z85_decode(raw, pair.public_key.c_str()), nullptr);
  const std::string key(reinterpret_cast<const char*>(raw), 32);
  const std::set<std::string> allowed = {pair.public_key};
  auto request = [&](std::string version, std::string domain, std::string mech, std::string cred) {
    return std::vector<std::string>{version, "7", domain, "127.0.0.1", "", mech, cred};
  };
  EXPECT_EQ(ZapVerdict(request("1.0", "fleetcal", "CURVE", key), allowed), "200");
  EXPECT_EQ(ZapVerdict(request("1.0", "fleetcal", "CURVE", key), {}), "400");
  EXPECT_EQ(ZapVerdict(request("1.0", "other", "CURVE", key), allowed), "400");
  EXPECT_EQ(ZapVerdict(request("1.0", "fleetcal", "PLAIN", key), allowed), "400");
  EXPECT_EQ(ZapVerdict(request("1.0", "fleetcal", "CURVE", key.substr(1)), allowed), "400");
  EXPECT_EQ(ZapVerdict(request("2.0", "fleetcal", "CURVE", key), allowed), "500");
  EXPECT_EQ(ZapVerdict({"1.0", "7"}, allowed), "500");
  auto null_mech = request("1.0", "fleetcal", "NULL", "");
  null_mech.pop_back();  // NULL carries no credentials frame
  EXPECT_EQ(ZapVerdict(null_mech, allowed), "400");
}

// A raw CURVE ROUTER and a listed client in one context: whether the client's
// message gets through within `wait_ms`.
bool ClientGetsThrough(zmq::context_t& ctx, const curve::KeyPair& server, bool* enforced,
                       int wait_ms) {
  zmq::socket_t router(ctx, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  EXPECT_TRUE(curve::ApplyServerKeys(router, server, enforced).ok());
  router.bind("tcp://127.0.0.1:*");
  const std::string endpoint = router.get(zmq::sockopt::last_endpoint);
  zmq::context_t client_ctx;
  zmq::socket_t dealer(client_ctx, zmq::socket_type::dealer);
  dealer.set(zmq::sockopt::linger, 0);
  curve::ClientKeys keys;
  keys.server_public = server.public_key;
  keys.own = *curve::NewKeyPair();
  EXPECT_TRUE(curve::ApplyClientKeys(dealer, keys).ok());
  dealer.connect(endpoint);
  dealer.send(zmq::str_buffer("hello"), zmq::send_flags::dontwait);
  zmq::pollitem_t item{static_cast<void*>(router), 0, ZMQ_POLLIN, 0};
  return zmq::poll(&item, 1, std::chrono::milliseconds(wait_ms)) > 0;
}

TEST(FailClosedTest, NothingIsAcceptedWhileTheZapHandlerDoesNotAnswer) {
  zmq::context_t ctx;
  // A handler that takes requests and never replies, as a hung one would.
  zmq::socket_t silent(ctx, zmq::socket_type::rep);
  silent.set(zmq::sockopt::linger, 0);
  silent.bind("inproc://zeromq.zap.01");
  EXPECT_FALSE(ClientGetsThrough(ctx, *curve::NewKeyPair(), nullptr, kRefusedWaitMs));
  // The handshake did reach the handler and waited for its verdict.
  zmq::pollitem_t item{static_cast<void*>(silent), 0, ZMQ_POLLIN, 0};
  EXPECT_GT(zmq::poll(&item, 1, std::chrono::milliseconds(0)), 0);
}

TEST(FailClosedTest, WithoutAnyZapHandler) {
  zmq::context_t ctx;
  bool enforced = false;
  const bool through = ClientGetsThrough(ctx, *curve::NewKeyPair(), &enforced, kRefusedWaitMs);
  if (enforced) {
    // libzmq with ZMQ_ZAP_ENFORCE_DOMAIN: no handler means no admission.
    EXPECT_FALSE(through);
  } else {
    // A stable libzmq build without the draft option admits any CURVE peer
    // when no handler is bound: why CurveServer binds its handler before the
    // ROUTER and outlives it. This pins that reason down.
    EXPECT_TRUE(through);
    RecordProperty("zap_enforce_domain", "unavailable in this libzmq build");
  }
}

}  // namespace
}  // namespace fleetcal::scheduler
