// `fleetcal demo`: the whole system on one machine. Synthesizes segments of a
// shifted domain, starts a scheduler and two workers on loopback, submits,
// shows progress, prints a table per scene (pretrained -> calibrated), pulls
// one adapter and stops everything.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <thread>
#include <cmath>

#include "common/fs.h"
#include "jobs/data/synth.h"
#include "tools/command.h"
#include "tools/local_cluster.h"
#include "tools/run_client.h"

namespace fleetcal::tools {
namespace {

using nlohmann::json;

struct DemoOptions {
  std::string out = "fleetcal-demo";
  int segments = 3;
  std::string domain = "dusk";
  int workers = 2;
  int frames = 200;
  std::string size = "256x192";
  std::string config;  // optional run config JSON
  double timeout_min = 30;
  // Streets no training or study set has: pretraining used seeds 100 and
  // 1000, its held-out lists 200, the study 300.
  uint64_t seed = 400;
};

std::string Fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof(b), f, v);
  return b;
}

int RunDemo(const DemoOptions& o) {
  auto t0 = std::chrono::steady_clock::now();
  auto minutes = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 60; };
  std::filesystem::path out = std::filesystem::absolute(o.out);
  data::SynthOptions so;
  auto domain = data::ParseSynthDomain(o.domain);
  if (!domain.ok()) {
    std::cerr << "fleetcal demo: " << domain.status().message() << "\n";
    return kExitUsage;
  }
  so.domain = *domain;
  so.frames = o.frames;
  so.seed = o.seed;
  so.overwrite = true;
  so.threads = 2;
  if (std::sscanf(o.size.c_str(), "%dx%d", &so.width, &so.height) != 2) {
    std::cerr << "fleetcal demo: --size must be WxH\n";
    return kExitUsage;
  }
  if (Status st = so.Validate(); !st.ok()) {
    std::cerr << "fleetcal demo: " << st.message() << "\n";
    return kExitUsage;
  }
  json config = json::object();
  if (!o.config.empty()) {
    auto text = ReadFile(o.config);
    config = text.ok() ? json::parse(*text, nullptr, false) : json();
    if (!config.is_object()) {
      std::cerr << "fleetcal demo: " << o.config << " is not a JSON object\n";
      return kExitUsage;
    }
  }
  if (o.config.empty()) {
    // The paper's defaults, with the study's pair graph and sampling
    // (scripts/study_config.json): each frame paired with its two successors
    // in time order (10 and 20 frames apart, as the shipped model was trained:
    // gaps 1-25, earlier frame first) instead of the complete graph's pairs up
    // to 90 frames apart, and the calibration frames spaced like the test
    // frames.
    config["pair_graph"] = "seq-2";
    config["calib_sampling"] = "even";
  }
  // Two workers share the machine: one torch thread each unless told otherwise.
  if (!config.contains("threads")) config["threads"] = std::max(1u, std::thread::hardware_concurrency() / std::max(1, o.workers));

  std::cout << "demo: synthesizing " << o.segments << " " << o.domain << " segments (" << o.frames << " frames, "
            << o.size << ") into " << (out / "segments").string() << "\n";
  auto set = data::WriteSynthSet((out / "segments").string(), o.segments, so);
  if (!set.ok()) {
    std::cerr << "fleetcal demo: " << set.status().message() << "\n";
    return kExitFailed;
  }
  LocalClusterOptions co;
  co.dir = (out / "cluster").string();
  co.workers = o.workers;
  std::filesystem::remove(co.dir + "/fleetcal.db");
  LocalCluster cluster(co);
  if (Status st = cluster.Start(); !st.ok()) {
    std::cerr << "fleetcal demo: " << st.message() << "\n";
    return kExitFailed;
  }
  std::cout << "demo: scheduler on " << cluster.endpoint() << ", " << o.workers << " workers (logs in " << co.dir
            << ")\n";
  auto client = scheduler::Client::Connect(cluster.endpoint(), 30'000);
  if (!client.ok()) {
    std::cerr << "fleetcal demo: " << client.status().message() << "\n";
    return kExitFailed;
  }
  SubmitRequest req;
  for (const auto& s : *set) req.segments.push_back({s.id, s.path, 0});
  req.config = config;
  req.tag = "demo";
  auto run = SubmitRun(**client, req);
  if (!run.ok()) {
    std::cerr << "fleetcal demo: " << run.status().message() << "\n";
    return run.status().code() == StatusCode::kInvalidArgument ? kExitUsage : kExitFailed;
  }
  std::cout << "demo: run " << *run << " submitted\n";
  std::string last;
  auto final_status = WaitForRun(**client, *run, o.timeout_min * 60, [&](const json& st) {
    std::string line = "demo: " + Fmt("%5.1f min ", minutes());
    for (const auto& j : st["jobs"]) {
      std::string s = j["state"].get<std::string>();
      if (s == "running")
        line += "[" + j["kind"].get<std::string>().substr(0, 3) + " " + j["scenes"][0].get<std::string>() + " " +
                j.value("stage", std::string("")) + " " + Fmt("%.0f%%", 100 * j.value("progress", 0.0)) + "] ";
    }
    const json& c = st["counts"];
    line += "done " + std::to_string(c.value("succeeded", 0)) + "/" + std::to_string(st.value("jobs_total", 0));
    if (c.value("failed", 0)) line += ", failed " + std::to_string(c.value("failed", 0));
    if (line.substr(15) != last) std::cout << line << std::endl;
    last = line.substr(15);
  });
  if (!final_status.ok()) {
    std::cerr << "fleetcal demo: " << final_status.status().message() << "\n";
    return kExitFailed;
  }
  // The table: per scene, pretrained -> calibrated.
  std::map<std::string, std::map<std::string, double>> m;  // scene -> "variant/name" -> value
  for (const auto& x : (*final_status)["metrics"])
    m[x["scene"].get<std::string>()][x["variant"].get<std::string>() + "/" + x["name"].get<std::string>()] =
        x["value"].get<double>();
  std::map<std::string, double> job_minutes, adapter_bytes;
  for (const auto& j : (*final_status)["jobs"]) {
    const json& t = j["timings"];
    double mins = t.contains("finished") && t.contains("started")
                      ? (t["finished"].get<double>() - t["started"].get<double>()) / 60000.0
                      : 0;
    for (const auto& s : j["scenes"]) job_minutes[s.get<std::string>()] += mins;
    if (j["kind"] == "calibrate" && j["state"] == "succeeded") {
      auto arts = ListJobArtifacts(**client, j["id"].get<std::string>());
      if (arts.ok())
        for (const auto& a : *arts)
          if (a["kind"] == "adapter")
            for (const auto& s : j["scenes"]) adapter_bytes[s.get<std::string>()] = a["bytes"].get<double>();
    }
  }
  auto get = [&](const std::string& scene, const std::string& k) {
    auto it = m[scene].find(k);
    return it == m[scene].end() ? NAN : it->second;
  };
  std::printf("\n%-22s %22s %22s %10s %8s\n", "scene", "ATE m (pre -> cal)", "AFE % (pre -> cal)", "adapter", "minutes");
  int improved = 0, n = 0;
  for (const auto& s : *set) {
    double a0 = get(s.id, "pretrained/ate_m"), a1 = get(s.id, "calibrated/ate_m");
    double f0 = get(s.id, "pretrained/afe_pct"), f1 = get(s.id, "calibrated/afe_pct");
    std::printf("%-22s %10.3f -> %-9.3f %10.2f -> %-9.2f %7.0f KB %8.2f\n", s.id.c_str(), a0, a1, f0, f1,
                adapter_bytes[s.id] / 1024, job_minutes[s.id]);
    if (std::isfinite(a0) && std::isfinite(a1)) {
      ++n;
      improved += a1 < a0;
    }
  }
  const json& c = (*final_status)["counts"];
  std::printf("\n%d of %d scenes with lower ATE after self-calibration; jobs: %d succeeded, %d failed\n", improved, n,
              c.value("succeeded", 0), c.value("failed", 0));
  // Pull one adapter, as a user would.
  json art;
  auto bytes = PullBytes(**client, {{"scene", set->front().id}}, &art);
  int rc = c.value("failed", 0) == 0 ? kExitOk : kExitFailed;
  if (bytes.ok()) {
    std::string dir = (out / "adapters" / set->front().id).string();
    std::string path = dir + "/" + art["name"].get<std::string>();
    if (MakeDirs(dir).ok() && WriteFileAtomic(path, *bytes).ok())
      std::cout << "pulled " << path << " (" << bytes->size() << " bytes, checksum verified)\n";
  } else {
    std::cerr << "fleetcal demo: pull: " << bytes.status().message() << "\n";
    rc = kExitFailed;
  }
  cluster.Stop();
  std::printf("demo: %.1f minutes in all\n", minutes());
  return rc;
}

Command kDemo("demo", "Synthesize segments, run scheduler + 2 workers on loopback, calibrate, evaluate, print the table",
              [](CLI::App* app) -> RunFn {
                auto o = std::make_shared<DemoOptions>();
                app->add_option("--out", o->out, "working folder")->capture_default_str();
                app->add_option("--segments", o->segments, "segments to synthesize")->capture_default_str();
                app->add_option("--domain", o->domain, "day, dusk, night, fog or truck (the shipped model knows day)")
                    ->capture_default_str();
                app->add_option("--workers", o->workers, "worker processes")->capture_default_str();
                app->add_option("--frames", o->frames, "frames per segment")->capture_default_str();
                app->add_option("--size", o->size, "rendered WxH")->capture_default_str();
                app->add_option("--config", o->config, "run config JSON");
                app->add_option("--timeout-min", o->timeout_min, "give up after this long")->capture_default_str();
                app->add_option("--seed", o->seed, "synthesis seed")->capture_default_str();
                return [o] { return RunDemo(*o); };
              });

}  // namespace
}  // namespace fleetcal::tools
