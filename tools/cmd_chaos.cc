// `fleetcal chaos --trials R [--json] [--jobs 200] [--workers N] [--seed S]`:
// the job system under fire. Each trial starts a fresh store in a temporary
// folder, a `fleetcal scheduler` and N workers on loopback as child processes,
// submits a run of short jobs (half calibrate-like, half evaluate-like that
// fetch their calibrate job's blob as input), and SIGKILLs workers and the
// scheduler at random moments, restarting them, until the run ends. Then it
// checks the store the scheduler left behind:
//   - the run and every job succeeded, each job exactly once (one "succeeded"
//     event), with exactly one artifact and one metric;
//   - each artifact's bytes name its job and the attempt the store recorded,
//     and an evaluate job's bytes name the checksum of its calibrate job's
//     stored artifact (its input was the durable one);
//   - no artifact is duplicated or missing, every blob verifies, and
//     `PRAGMA integrity_check` is ok (Store::Check).
// It prints one line per trial and a summary, and exits 1 if any trial was
// unclean (its folder is kept for the post-mortem).
//
// The workers are this binary started with the hidden `--worker-child` flag:
// a real worker with the two chaos kinds registered for this command only, so
// the product worker never runs a fake kind.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "common/ids.h"
#include "common/job.h"
#include "common/sha256.h"
#include "scheduler/client.h"
#include "storage/store.h"
#include "tools/child_process.h"
#include "tools/command.h"
#include "tools/local_cluster.h"
#include "worker/worker.h"

namespace fleetcal::tools {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

constexpr const char* kCalibrateKind = "chaos_calibrate";
constexpr const char* kEvaluateKind = "chaos_evaluate";

struct ChaosOptions {
  int trials = 1;
  int jobs = 200;
  int workers = 3;
  int slots = 2;
  int64_t seed = -1;  // < 0: random
  int kills = 8;      // kill events per trial (fewer if the run ends first)
  int job_ms = 60;
  int timeout_s = 180;
  bool json = false;
  bool keep = false;
  // --worker-child (hidden): run as one of the trial's workers.
  bool worker_child = false;
  std::string connect, id, scratch;
  Status Check() const {
    if (trials < 1) return InvalidArgument("chaos: --trials must be at least 1");
    if (jobs < 2 || jobs % 2 != 0) {
      return InvalidArgument("chaos: --jobs must be even and >= 2 (each segment is a calibrate "
                             "and an evaluate job)");
    }
    if (workers < 1 || workers > 64) return InvalidArgument("chaos: --workers must be in 1..64");
    if (slots < 1 || slots > 16) return InvalidArgument("chaos: --slots must be in 1..16");
    if (kills < 0) return InvalidArgument("chaos: --kills must not be negative");
    if (job_ms < 0 || job_ms > 60'000) return InvalidArgument("chaos: --job-ms must be in 0..60000");
    if (timeout_s < 10) return InvalidArgument("chaos: --timeout must be at least 10 s");
    return Status::Ok();
  }
};

// ---------------------------------------------------------------------------
// The worker side: the two chaos kinds.


// The first line of every chaos blob; the store check parses it back.
std::string BlobHeader(const std::string& job, int attempt) {
  return "chaos job=" + job + " attempt=" + std::to_string(attempt) + "\n";
}

// Sleeps `job_ms` honouring cancellation, then returns one blob (a few bytes;
// every `big_every`-th job by id hash gets padding past the inline limit, so
// chunked uploads are killed mid-way too) and one metric.
StatusOr<JobResult> ChaosJob(const JobSpec& spec, JobContext& ctx, bool evaluate) {
  const json config = spec.spec.value("config", json::object());
  const int64_t ms = config.value("job_ms", 60);
  std::string blob = BlobHeader(spec.job, spec.attempt);
  if (evaluate) {
    // The input the worker fetched by artifact id and verified by checksum.
    const json inputs = spec.spec.value("inputs", json::object());
    if (!inputs.contains("adapter") || !inputs["adapter"].contains("path")) {
      return InvalidArgument("chaos: job " + spec.job + " has no adapter input");
    }
    std::ifstream in(inputs["adapter"]["path"].get<std::string>(), std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string dep = spec.spec.value("calibrate_job", "");
    if (!in || ss.str().rfind("chaos job=" + dep + " ", 0) != 0) {
      return DataLoss("chaos: job " + spec.job + ": the adapter input is not " + dep + "'s");
    }
    blob += "input=" + Sha256Hex(ss.str()) + "\n";
  }
  ctx.Log("chaos " + spec.kind + " attempt " + std::to_string(spec.attempt));
  auto end = Clock::now() + std::chrono::milliseconds(ms);
  while (Clock::now() < end) {
    if (ctx.cancelled()) return Cancelled("job " + spec.job + " cancelled");
    ctx.Progress("sleep", 0.5);
    std::this_thread::sleep_for(std::chrono::milliseconds(std::min<int64_t>(ms, 10)));
  }
  const int64_t big_every = config.value("big_every", 0);
  if (big_every > 0 && std::hash<std::string>()(spec.job) % big_every == 0) {
    const size_t pad = protocol::kMaxInlineArtifactBytes + 2 * protocol::kChunkBytes + 1234;
    blob.reserve(blob.size() + pad);
    for (size_t i = 0; i < pad; ++i) blob.push_back(static_cast<char>((i * 131 + 7) & 0xff));
  }
  JobResult r;
  JobArtifact a;
  a.kind = evaluate ? "report" : "adapter";
  a.name = evaluate ? "report.bin" : "adapter.bin";
  a.bytes = std::move(blob);
  a.scenes = spec.scenes;
  r.artifacts.push_back(std::move(a));
  r.metrics.push_back({spec.scenes.empty() ? "" : spec.scenes[0], "chaos", "job_ms",
                       static_cast<double>(ms)});
  return r;
}

int RunWorkerChild(const ChaosOptions& o) {
  worker::WorkerOptions wo;
  wo.connect = o.connect;
  wo.id = o.id;
  wo.slots = o.slots;
  wo.scratch_root = o.scratch;
  wo.heartbeat_ms = 200;
  wo.liveness = 4;
  wo.result_retry_ms = 1000;
  wo.reconnect_initial_ms = 100;
  wo.reconnect_max_ms = 1000;
  wo.drain_timeout_ms = 10'000;
  if (Status st = wo.Check(); !st.ok()) {
    spdlog::error("{}", st.message());
    return kExitUsage;
  }
  HandlerRegistry registry;
  registry.Register(kCalibrateKind, [](const JobSpec& s, JobContext& c) {
    return ChaosJob(s, c, false);
  });
  registry.Register(kEvaluateKind, [](const JobSpec& s, JobContext& c) {
    return ChaosJob(s, c, true);
  });
  worker::Worker w(wo, &registry);
  Status st = w.Run(StopRequested());
  if (!st.ok()) {
    spdlog::error("{}", st.ToString());
    return kExitFailed;
  }
  return kExitOk;
}

// ---------------------------------------------------------------------------
// The trial driver.

using Child = ChildProcess;

struct TrialResult {
  int trial = 0;
  uint64_t seed = 0;
  bool clean = false;
  int worker_kills = 0;
  int scheduler_kills = 0;
  int jobs_succeeded = 0;
  int attempts = 0;  // summed over jobs: > jobs means work was redone
  double seconds = 0;
  std::string dir;
  std::vector<std::string> problems;
  json ToJson() const {
    return {{"trial", trial},
            {"seed", seed},
            {"clean", clean},
            {"worker_kills", worker_kills},
            {"scheduler_kills", scheduler_kills},
            {"jobs_succeeded", jobs_succeeded},
            {"attempts", attempts},
            {"seconds", seconds},
            {"problems", problems},
            {"dir", clean ? json(nullptr) : json(dir)}};
  }
};

class Trial {
 public:
  Trial(const ChaosOptions& o, int index, uint64_t seed) : o_(o), rng_(seed) {
    result_.trial = index;
    result_.seed = seed;
  }

  TrialResult Run() {
    auto t0 = Clock::now();
    Status st = Drive();
    if (!st.ok()) result_.problems.push_back(st.message());
    StopAll();
    CheckStore();
    result_.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    result_.clean = result_.problems.empty();
    std::error_code ec;
    if (result_.clean && !o_.keep) fs::remove_all(dir_, ec);
    return result_;
  }

 private:
  Status StartScheduler() {
    scheduler_ = std::make_unique<Child>();
    return scheduler_->Start({exe_, "--log-level", "warn", "scheduler", "--db", db_, "--bind",
                              endpoint_, "--heartbeat-ms", "200", "--lease-ms", "1500",
                              "--backoff-ms", "50", "--backoff-max-ms", "500"},
                             (dir_ / "scheduler.log").string());
  }
  Status StartWorker(int slot, bool new_name) {
    if (new_name || names_[slot].empty()) {
      names_[slot] = "w" + std::to_string(slot) + "." + std::to_string(generation_++);
    }
    workers_[slot] = std::make_unique<Child>();
    return workers_[slot]->Start(
        {exe_, "--log-level", "warn", "chaos", "--worker-child", "--connect", endpoint_, "--id",
         names_[slot], "--slots", std::to_string(o_.slots), "--scratch",
         (dir_ / "scratch" / names_[slot]).string()},
        (dir_ / ("worker" + std::to_string(slot) + ".log")).string());
  }

  // A STATUS summary from a fresh connection (the scheduler may be down).
  StatusOr<json> Summary() {
    ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, 1000));
    ASSIGN_OR_RETURN(auto reply,
                     client->Request(protocol::Make(protocol::Type::kStatus, {{"limit", 1}})));
    for (const auto& r : reply.body["runs"]) {
      if (r["run"] == run_) return r;
    }
    return NotFound("chaos: run " + run_ + " not listed");
  }

  Status Submit() {
    json body = {{"segments", json::array()},
                 {"tag", "chaos"},
                 {"kinds", {{"calibrate", kCalibrateKind}, {"evaluate", kEvaluateKind}}},
                 // Lost workers cost attempts; the check is about what the
                 // store keeps, not the retry budget.
                 {"max_attempts", 1000},
                 {"config", {{"job_ms", o_.job_ms}, {"big_every", 8}}}};
    for (int i = 0; i < o_.jobs / 2; ++i) {
      body["segments"].push_back({{"scene", "s" + std::to_string(i)}, {"path", "/chaos/none"}});
    }
    // Submit once, after the scheduler answers: a retried SUBMIT whose reply
    // was only slow would queue the run twice.
    for (int i = 0; i < 100; ++i) {
      auto c = scheduler::Client::Connect(endpoint_, 500);
      if (c.ok() && (*c)->Request(protocol::Make(protocol::Type::kStatus, {{"limit", 1}})).ok()) {
        ASSIGN_OR_RETURN(auto client, scheduler::Client::Connect(endpoint_, 30'000));
        ASSIGN_OR_RETURN(auto reply, client->Request(protocol::Make(protocol::Type::kSubmit, body)));
        run_ = reply.body["run"].get<std::string>();
        return Status::Ok();
      }
      if (!scheduler_->Alive()) return Internal("chaos: the scheduler exited at start-up");
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return Unavailable("chaos: the scheduler did not answer on " + endpoint_);
  }

  // Random gap in [lo, hi] ms.
  int64_t Gap(int64_t lo, int64_t hi) { return std::uniform_int_distribution<int64_t>(lo, hi)(rng_); }

  Status Drive() {
    dir_ = fs::temp_directory_path() / ("fleetcal-chaos-" + RandomHex(4));
    fs::create_directories(dir_);
    result_.dir = dir_.string();
    db_ = (dir_ / "fleetcal.db").string();
    exe_ = SelfExe();
    int port = FreeLoopbackPort();
    if (port == 0) return Unavailable("chaos: no free loopback port");
    endpoint_ = "tcp://127.0.0.1:" + std::to_string(port);
    RETURN_IF_ERROR(StartScheduler());
    names_.assign(o_.workers, "");
    workers_.resize(o_.workers);
    for (int i = 0; i < o_.workers; ++i) RETURN_IF_ERROR(StartWorker(i, true));
    RETURN_IF_ERROR(Submit());

    // Kill events: the first two are one of each kind (in random order), then
    // a scheduler kill with probability 1/4. Each victim restarts after a
    // random pause; a worker half the time under a new name (its old leases
    // then expire) and half the time under its old one (it reconnects without
    // its jobs).
    std::vector<bool> kill_scheduler;
    for (int k = 0; k < o_.kills; ++k) kill_scheduler.push_back(Gap(0, 3) == 0);
    if (o_.kills >= 2) {
      bool first = Gap(0, 1) == 0;
      kill_scheduler[0] = first;
      kill_scheduler[1] = !first;
    }
    size_t next_kill = 0;
    auto deadline = Clock::now() + std::chrono::seconds(o_.timeout_s);
    auto next_event = Clock::now() + std::chrono::milliseconds(Gap(150, 700));
    std::map<int, Clock::time_point> restart_worker_at;  // slot -> when
    std::optional<Clock::time_point> restart_scheduler_at;
    std::map<int, bool> restart_new_name;
    auto next_poll = Clock::now();
    while (Clock::now() < deadline) {
      auto now = Clock::now();
      if (restart_scheduler_at && now >= *restart_scheduler_at) {
        RETURN_IF_ERROR(StartScheduler());
        restart_scheduler_at.reset();
      } else if (!restart_scheduler_at && !scheduler_->Alive()) {
        // Exited by itself (e.g. a port not yet free): note it and restart.
        result_.problems.push_back("the scheduler exited with code " +
                                   std::to_string(scheduler_->exit_code()) + " on its own");
        RETURN_IF_ERROR(StartScheduler());
      }
      for (auto it = restart_worker_at.begin(); it != restart_worker_at.end();) {
        if (now >= it->second) {
          RETURN_IF_ERROR(StartWorker(it->first, restart_new_name[it->first]));
          it = restart_worker_at.erase(it);
        } else {
          ++it;
        }
      }
      if (next_kill < kill_scheduler.size() && now >= next_event) {
        if (kill_scheduler[next_kill] && !restart_scheduler_at) {
          scheduler_->Kill();
          ++result_.scheduler_kills;
          restart_scheduler_at = now + std::chrono::milliseconds(Gap(50, 800));
        } else {
          int slot = static_cast<int>(Gap(0, o_.workers - 1));
          if (!restart_worker_at.count(slot)) {
            workers_[slot]->Kill();
            ++result_.worker_kills;
            restart_new_name[slot] = Gap(0, 1) == 0;
            restart_worker_at[slot] = now + std::chrono::milliseconds(Gap(0, 1000));
          }
        }
        ++next_kill;
        next_event = now + std::chrono::milliseconds(Gap(100, 900));
      }
      if (now >= next_poll && !restart_scheduler_at) {
        next_poll = now + std::chrono::milliseconds(150);
        auto s = Summary();
        if (s.ok() && (*s)["state"] != "active") {
          if (restart_worker_at.empty()) return Status::Ok();
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return DeadlineExceeded("chaos: the run did not finish within " +
                            std::to_string(o_.timeout_s) + " s");
  }

  // Graceful stop: workers drain and the scheduler persists; each must exit 0.
  void StopAll() {
    for (size_t i = 0; i < workers_.size(); ++i) {
      if (!workers_[i]) continue;
      int rc = workers_[i]->Terminate(15'000);
      if (rc != 0) {
        result_.problems.push_back("worker " + names_[i] + " exited with " + std::to_string(rc) +
                                   " on SIGTERM (expected 0)");
      }
    }
    if (scheduler_) {
      int rc = scheduler_->Terminate(15'000);
      if (rc != 0) {
        result_.problems.push_back("the scheduler exited with " + std::to_string(rc) +
                                   " on SIGTERM (expected 0)");
      }
    }
  }

  void Problem(const std::string& p) {
    // Many jobs failing the same way would flood the line: keep the first few.
    if (result_.problems.size() < 20) result_.problems.push_back(p);
  }

  void CheckStore() {
    if (run_.empty()) return;
    storage::StoreOptions so;
    so.path = db_;
    so.read_only = true;
    auto store = storage::Store::Open(so);
    if (!store.ok()) return Problem("cannot open the store: " + store.status().ToString());
    storage::Store& s = **store;
    auto run = s.GetRun(run_);
    if (!run.ok()) return Problem("run " + run_ + ": " + run.status().ToString());
    if (run->status != "succeeded") Problem("run " + run_ + " is " + run->status);
    auto jobs = s.ListJobs(run_);
    if (!jobs.ok()) return Problem("jobs: " + jobs.status().ToString());
    if (static_cast<int>(jobs->size()) != o_.jobs) {
      Problem(std::to_string(jobs->size()) + " jobs stored, " + std::to_string(o_.jobs) +
              " submitted");
    }
    std::map<std::string, std::string> sha_of_job;  // the stored artifact's checksum
    std::set<std::string> shas;
    std::map<std::string, std::string> input_of_job;  // evaluate -> input sha in its bytes
    for (const auto& j : *jobs) {
      result_.attempts += j.attempt;
      if (j.state != storage::JobState::kSucceeded) {
        Problem("job " + j.id + " is " + storage::JobStateName(j.state) + ": " + j.error);
        continue;
      }
      ++result_.jobs_succeeded;
      auto events = s.ListEvents(j.id);
      int successes = 0;
      if (events.ok()) {
        for (const auto& e : *events) successes += e.what.rfind("succeeded", 0) == 0;
      }
      if (successes != 1) {
        Problem("job " + j.id + " succeeded " + std::to_string(successes) + " times");
      }
      auto arts = s.ListArtifacts(j.id);
      if (!arts.ok()) {
        Problem("artifacts of " + j.id + ": " + arts.status().ToString());
        continue;
      }
      if (arts->size() != 1) {
        Problem("job " + j.id + " has " + std::to_string(arts->size()) + " artifacts, not 1");
        if (arts->empty()) continue;
      }
      const storage::ArtifactRecord& a = (*arts)[0];
      if (a.attempt != j.attempt) {
        Problem("job " + j.id + ": artifact of attempt " + std::to_string(a.attempt) +
                ", job succeeded at attempt " + std::to_string(j.attempt));
      }
      if (!shas.insert(a.sha256).second) Problem("artifact " + a.sha256 + " stored twice");
      sha_of_job[j.id] = a.sha256;
      auto bytes = s.ReadBlob(a.sha256);  // verifies the checksum
      if (!bytes.ok()) {
        Problem("job " + j.id + ": " + bytes.status().ToString());
        continue;
      }
      if (bytes->rfind(BlobHeader(j.id, j.attempt), 0) != 0) {
        Problem("job " + j.id + ": the stored bytes are not those of attempt " +
                std::to_string(j.attempt));
      }
      if (j.kind == kEvaluateKind) {
        size_t at = bytes->find("\ninput=");
        input_of_job[j.id] = at == std::string::npos ? "" : bytes->substr(at + 7, 64);
      }
    }
    for (const auto& j : *jobs) {
      if (j.kind != kEvaluateKind || j.depends_on.size() != 1 || !input_of_job.count(j.id)) continue;
      if (input_of_job[j.id] != sha_of_job[j.depends_on[0]]) {
        Problem("job " + j.id + " ran on an input that is not " + j.depends_on[0] +
                "'s stored artifact");
      }
    }
    auto metrics = s.ListMetrics(run_);
    if (metrics.ok()) {
      std::map<std::string, int> per_job;
      for (const auto& m : *metrics) ++per_job[m.job];
      for (const auto& j : *jobs) {
        if (per_job[j.id] != 1) {
          Problem("job " + j.id + " has " + std::to_string(per_job[j.id]) + " metrics, not 1");
        }
      }
    } else {
      Problem("metrics: " + metrics.status().ToString());
    }
    auto report = s.Check();
    if (!report.ok()) return Problem("store check: " + report.status().ToString());
    if (!report->integrity_ok) Problem("integrity_check: " + report->integrity_message);
    for (const auto& p : report->problems) Problem("store check: " + p);
  }

  const ChaosOptions& o_;
  std::mt19937_64 rng_;
  TrialResult result_;
  fs::path dir_;
  std::string db_, exe_, endpoint_, run_;
  std::unique_ptr<Child> scheduler_;
  std::vector<std::unique_ptr<Child>> workers_;
  std::vector<std::string> names_;
  int generation_ = 0;
};

int RunChaos(const ChaosOptions& o) {
  if (o.worker_child) return RunWorkerChild(o);
  RestoreDefaultStopSignals();  // the driver itself: Ctrl-C stops it
  if (Status st = o.Check(); !st.ok()) {
    std::cerr << st.message() << "\n";
    return kExitUsage;
  }
  const uint64_t seed = o.seed >= 0 ? static_cast<uint64_t>(o.seed) : std::random_device{}();
  int clean = 0;
  for (int t = 1; t <= o.trials; ++t) {
    TrialResult r = Trial(o, t, seed + static_cast<uint64_t>(t - 1)).Run();
    clean += r.clean;
    if (o.json) {
      std::cout << r.ToJson().dump() << std::endl;
      continue;
    }
    std::printf("trial %d/%d seed %llu: %s  %d/%d jobs succeeded once, %d attempts, kills: %d "
                "worker %d scheduler, %.1f s\n",
                t, o.trials, static_cast<unsigned long long>(r.seed), r.clean ? "clean" : "UNCLEAN",
                r.jobs_succeeded, o.jobs, r.attempts, r.worker_kills, r.scheduler_kills, r.seconds);
    for (const auto& p : r.problems) std::printf("    problem: %s\n", p.c_str());
    if (!r.clean) std::printf("    kept %s\n", r.dir.c_str());
    std::fflush(stdout);
  }
  if (o.json) {
    std::cout << json{{"summary", {{"trials", o.trials}, {"clean", clean}, {"seed", seed},
                                   {"jobs", o.jobs}, {"workers", o.workers}}}}
                     .dump()
              << std::endl;
  } else {
    std::printf("chaos: %d of %d trials clean (%d jobs, %d workers x %d slots, seed %llu)\n",
                clean, o.trials, o.jobs, o.workers, o.slots, static_cast<unsigned long long>(seed));
  }
  return clean == o.trials ? kExitOk : kExitFailed;
}

Command kChaos("chaos", "Kill workers and the scheduler at random during runs; check the store",
               [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<ChaosOptions>();
  app->add_option("--trials", o->trials, "trials, each a fresh store and run")
      ->capture_default_str();
  app->add_option("--jobs", o->jobs, "jobs per run (even: calibrate + evaluate per segment)")
      ->capture_default_str();
  app->add_option("--workers", o->workers, "worker processes")->capture_default_str();
  app->add_option("--slots", o->slots, "slots per worker")->capture_default_str();
  app->add_option("--seed", o->seed, "random seed of trial 1 (trial k: seed + k - 1); default random");
  app->add_option("--kills", o->kills, "SIGKILLs per trial (fewer if the run ends first)")
      ->capture_default_str();
  app->add_option("--job-ms", o->job_ms, "how long each job sleeps")->capture_default_str();
  app->add_option("--timeout", o->timeout_s, "seconds a trial's run may take")
      ->capture_default_str();
  app->add_flag("--json", o->json, "one JSON object per trial, then a summary object");
  app->add_flag("--keep", o->keep, "keep the trial folders even when clean");
  // The trial's worker processes (this binary again); not for users.
  app->add_flag("--worker-child", o->worker_child)->group("");
  app->add_option("--connect", o->connect)->group("");
  app->add_option("--id", o->id)->group("");
  app->add_option("--scratch", o->scratch)->group("");
  return [o] { return RunChaos(*o); };
}, OnStopSignal::kDrain);

}  // namespace
}  // namespace fleetcal::tools
