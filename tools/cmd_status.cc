// `fleetcal status [RUN] [--watch] [--json] [--wait]`.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "tools/client_cli.h"

namespace fleetcal::tools {
namespace {

using nlohmann::json;

struct StatusOptions {
  std::string run;
  bool json = false;
  bool watch = false;
  bool wait = false;
  double interval_s = 1.0;
  std::string connect;
  // One page of the run's jobs (a run may hold 200,000).
  int64_t limit = 1000;
  int64_t page = 1;
  std::vector<std::string> states;
  std::string scene;
};

constexpr size_t kWatchRows = 20;  // jobs a --watch screen lists

std::string Str(const json& v) { return v.is_string() ? v.get<std::string>() : ""; }

// The documented shape: {run, state, counts, jobs:[{id, kind, scenes, state,
// attempt, worker, error}]} (plus tag), stable for scripts.
json RunJson(const json& body) {
  json jobs = json::array();
  for (const auto& j : body["jobs"]) {
    json o = {{"id", j["id"]},           {"kind", j["kind"]},       {"scenes", j["scenes"]},
              {"state", j["state"]},     {"attempt", j["attempt"]}, {"worker", j["worker"]},
              {"error", j["error"]}};
    if (j.contains("stage")) {
      o["stage"] = j["stage"];
      o["progress"] = j["progress"];
    }
    jobs.push_back(o);
  }
  return {{"run", body["run"]},
          {"tag", body.value("tag", "")},
          {"state", body["state"]},
          {"counts", body["counts"]},
          {"jobs_total", body.value("jobs_total", json(nullptr))},
          {"jobs_matched", body.value("jobs_matched", json(nullptr))},
          {"jobs_offset", body.value("jobs_offset", 0)},
          {"next_offset", body.value("next_offset", json(nullptr))},
          {"jobs", jobs}};
}

// The STATUS request of `fleetcal status RUN`: one page of jobs. --watch
// shows only the running and failed ones, at most a screen of them.
json RunRequest(const StatusOptions& o, bool compact, size_t max_rows) {
  json req = {{"run", o.run}};
  if (compact) {
    req["jobs_limit"] = static_cast<int64_t>(max_rows);
    req["states"] = json::array({"running", "failed"});
    return req;
  }
  req["jobs_limit"] = o.limit;
  req["jobs_offset"] = (o.page - 1) * o.limit;
  if (!o.states.empty()) req["states"] = o.states;
  if (!o.scene.empty()) req["scene"] = o.scene;
  return req;
}

std::string CountsLine(const json& c) {
  std::string out;
  for (const char* s : {"pending", "queued", "running", "succeeded", "failed", "cancelled"}) {
    int n = c.value(s, 0);
    if (n == 0) continue;
    if (!out.empty()) out += " ";
    out += std::string(s) + "=" + std::to_string(n);
  }
  return out.empty() ? "-" : out;
}

// The page of jobs the reply holds; with `compact` (the --watch view, which
// asked for running and failed jobs only, kWatchRows of them) under a bar of
// the run's progress, so a run of any size redraws in one screen.
void PrintRun(const json& b, bool compact = false) {
  std::printf("run %s  %s  tag '%s'  %s\n", Str(b["run"]).c_str(), Str(b["state"]).c_str(),
              b.value("tag", "").c_str(), CountsLine(b["counts"]).c_str());
  std::vector<json> rows;
  if (compact) {
    const json& c = b["counts"];
    const int total = [&] {
      int n = 0;
      for (const auto& [k, v] : c.items()) n += v.get<int>();
      return n;
    }();
    const int done = c.value("succeeded", 0) + c.value("failed", 0) + c.value("cancelled", 0);
    const int width = 40, filled = total > 0 ? width * done / total : 0;
    std::printf("[%s%s] %d/%d done\n", std::string(filled, '#').c_str(),
                std::string(width - filled, '.').c_str(), done, total);
    for (const auto& j : b["jobs"]) rows.push_back(j);
  } else {
    for (const auto& j : b["jobs"]) rows.push_back(j);
  }
  if (compact && rows.empty()) return;
  std::printf("%-34s %-10s %-10s %3s %-24s %s\n", "JOB", "KIND", "STATE", "TRY", "WORKER",
              "PROGRESS / ERROR");
  size_t shown = 0;
  for (const auto& j : rows) {
    ++shown;
    std::string detail;
    if (j.contains("stage")) {
      char buf[64];
      std::snprintf(buf, sizeof(buf), "%s %3.0f%%", Str(j["stage"]).c_str(),
                    100.0 * j["progress"].get<double>());
      detail = buf;
    } else if (j["error"].is_string()) {
      detail = Str(j["error"]).substr(0, 60);
    }
    std::printf("%-34s %-10s %-10s %3d %-24s %s\n", Str(j["id"]).c_str(), Str(j["kind"]).c_str(),
                Str(j["state"]).c_str(), j["attempt"].get<int>(), Str(j["worker"]).c_str(),
                detail.c_str());
  }
  const int64_t matched = b.value("jobs_matched", json(nullptr)).is_number()
                              ? b["jobs_matched"].get<int64_t>()
                              : -1;
  if (compact) {
    if (matched > static_cast<int64_t>(shown)) {
      std::printf("... and %lld more running or failed\n", static_cast<long long>(matched - shown));
    }
  } else if (b.value("next_offset", json(nullptr)).is_number()) {
    const int64_t first = b.value("jobs_offset", int64_t{0});
    const std::string of = matched >= 0 ? " of " + std::to_string(matched) : "";
    std::printf("jobs %lld-%lld%s; the next: --page %lld\n", static_cast<long long>(first + 1),
                static_cast<long long>(first + shown), of.c_str(),
                static_cast<long long>(b["next_offset"].get<int64_t>() / std::max<size_t>(shown, 1) + 1));
  }
}

void PrintRuns(const json& b) {
  std::printf("%-34s %-10s %-16s %s\n", "RUN", "STATE", "TAG", "JOBS");
  for (const auto& r : b["runs"]) {
    std::printf("%-34s %-10s %-16s %s\n", Str(r["run"]).c_str(), Str(r["state"]).c_str(),
                r.value("tag", "").c_str(), CountsLine(r["counts"]).c_str());
  }
  std::printf("\n%-34s %-8s %5s %7s\n", "WORKER", "DEVICE", "SLOTS", "RUNNING");
  for (const auto& w : b["workers"]) {
    std::printf("%-34s %-8s %5d %7d%s\n", Str(w["id"]).c_str(), Str(w["device"]).c_str(),
                w["slots"].get<int>(), w["running"].get<int>(),
                w.value("draining", false) ? " draining" : "");
  }
}

int RunStatus(const StatusOptions& o) {
  if (o.limit < 0 || o.limit > 10'000 || o.page < 1) {
    std::fprintf(stderr, "fleetcal status: --limit must be 0..10000 and --page at least 1\n");
    return kExitUsage;
  }
  json req = json::object();
  if (!o.run.empty()) req = RunRequest(o, o.watch && !o.json, kWatchRows);
  // --wait polls the counts only, and asks for the jobs once the run ended.
  json poll = req;
  if (o.wait && !o.watch && !o.run.empty()) poll["jobs_limit"] = 0;
  while (true) {
    auto reply = Ask(o.connect, protocol::Make(protocol::Type::kStatus, poll));
    if (!reply.ok()) return ExitFor(reply.status(), "status");
    bool finished = !o.run.empty() && reply->body["state"] != "active";
    if (finished && poll != req) {
      reply = Ask(o.connect, protocol::Make(protocol::Type::kStatus, req));
      if (!reply.ok()) return ExitFor(reply.status(), "status");
    }
    const json& b = reply->body;
    if (!(o.wait && !finished && !o.watch)) {
      // --watch --json: one JSON object per line, for scripts (no redraw).
      if (o.watch && !o.json) std::printf("\033[H\033[2J");
      if (o.json) {
        std::printf("%s\n", (o.run.empty() ? b : RunJson(b)).dump().c_str());
      } else if (o.run.empty()) {
        PrintRuns(b);
      } else {
        PrintRun(b, o.watch);
      }
      std::fflush(stdout);
    }
    if (o.run.empty() ? !o.watch : (finished || (!o.watch && !o.wait))) {
      if (o.run.empty()) return kExitOk;
      return b["state"] == "failed" || (o.wait && b["state"] != "succeeded") ? kExitFailed
                                                                              : kExitOk;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(o.interval_s * 1000)));
  }
}

Command kStatus("status", "Show runs, or one run's jobs ([RUN] --watch --json --wait)",
                [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<StatusOptions>();
  app->add_option("run", o->run, "run id (none: the list of runs and workers)");
  app->add_flag("--json", o->json, "print JSON");
  app->add_flag("--watch", o->watch, "redraw until the run ends (Ctrl-C to stop)");
  app->add_flag("--wait", o->wait, "block until the run ends; exit 0 only if it succeeded");
  app->add_option("--interval", o->interval_s, "seconds between redraws")->capture_default_str();
  app->add_option("--limit", o->limit, "jobs of the run to list, 0..10000 (0: counts only)")
      ->capture_default_str();
  app->add_option("--page", o->page, "which page of --limit jobs (1: the first)")
      ->capture_default_str();
  app->add_option("--state", o->states,
                  "list only jobs in this state (pending, queued, running, succeeded, failed, "
                  "cancelled); repeat for several");
  app->add_option("--scene", o->scene, "list only the jobs of this scene");
  AddConnectOption(app, &o->connect);
  return [o] { return RunStatus(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
