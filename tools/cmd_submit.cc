// `fleetcal submit segments.txt`: one run, calibrate + evaluate jobs per segment.
#include <filesystem>

#include <nlohmann/json.hpp>

#include "common/fs.h"
#include "common/segment_list.h"
#include "jobs/run_config.h"
#include "tools/client_cli.h"
#include "tools/run_client.h"

namespace fleetcal::tools {
namespace {

struct SubmitOptions {
  std::string list;
  int group_size = 1;
  int priority = 0;
  std::string tag;
  std::string config;
  int max_attempts = 0;
  std::string job_kinds;  // testing: "CALIBRATE_KIND,EVALUATE_KIND"
  bool json = false;
  std::string idempotency_key;  // default: a random one per invocation
  std::string connect;
};

int RunSubmit(const SubmitOptions& o) {
  auto segments = ReadSegmentList(o.list);
  if (!segments.ok()) return ExitFor(segments.status(), "submit");
  // Check every path before anything is queued: a bad line queues nothing.
  for (const auto& s : *segments) {
    std::error_code ec;
    if (!std::filesystem::is_directory(s.path, ec)) {
      std::cerr << "fleetcal submit: " << o.list << ": segment list line " << s.line
                << ": segment folder " << s.path << " does not exist\n";
      return kExitUsage;
    }
  }
  nlohmann::json body = {{"segments", nlohmann::json::array()}, {"tag", o.tag},
                         {"priority", o.priority}, {"group_size", o.group_size}};
  if (o.group_size < 1) {
    std::cerr << "fleetcal submit: --group-size must be at least 1\n";
    return kExitUsage;
  }
  for (const auto& s : *segments) body["segments"].push_back({{"scene", s.scene}, {"path", s.path}});
  body["config"] = nlohmann::json::object();
  if (!o.config.empty()) {
    auto text = ReadFile(o.config);
    if (!text.ok()) return ExitFor(InvalidArgument(text.status().message()), "submit");
    auto cfg = nlohmann::json::parse(*text, nullptr, false);
    if (cfg.is_discarded() || !cfg.is_object()) {
      std::cerr << "fleetcal submit: " << o.config << ": not a JSON object\n";
      return kExitUsage;
    }
    body["config"] = cfg;
  }
  // Every method setting is validated before anything is queued; the run
  // stores the canonical form (defaults filled), whose hash is the lineage.
  // Test kinds (--job-kinds) take a free-form config of their own.
  if (o.job_kinds.empty()) {
    auto run_config = jobs::RunConfig::FromJson(body["config"]);
    if (!run_config.ok()) {
      std::cerr << "fleetcal submit: " << (o.config.empty() ? std::string("run config") : o.config)
                << ": " << run_config.status().message() << "\n";
      return kExitUsage;
    }
    body["config"] = run_config->ToJson();
  }
  if (o.max_attempts > 0) body["max_attempts"] = o.max_attempts;
  if (!o.job_kinds.empty()) {
    size_t comma = o.job_kinds.find(',');
    std::string cal = o.job_kinds.substr(0, comma);
    std::string eval = comma == std::string::npos ? "" : o.job_kinds.substr(comma + 1);
    body["kinds"] = {{"calibrate", cal}, {"evaluate", eval}};
  }
  if (!o.idempotency_key.empty()) body["idempotency_key"] = o.idempotency_key;
  // The last part of a long list is answered once the whole run is stored:
  // about a second per 10,000 jobs on a loaded machine, so the wait grows
  // with the list.
  const int timeout_ms = 10'000 + 2 * static_cast<int>(segments->size());
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect), timeout_ms);
  if (!client.ok()) return ExitFor(client.status(), "submit");
  auto reply = SendSubmit(**client, body);
  if (!reply.ok()) return ExitFor(reply.status(), "submit");
  if (o.json) {
    std::cout << reply->body.dump() << "\n";
  } else {
    std::cout << reply->body["run"].get<std::string>() << "\n";
  }
  return kExitOk;
}

Command kSubmit("submit", "Submit a segment list as a run; prints the run id",
                [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<SubmitOptions>();
  app->add_option("segments", o->list, "segment list: PATH or SCENE_ID<TAB>PATH per line")
      ->required();
  app->add_option("--group-size", o->group_size, "scenes per calibrate job (multi-scene, App. A.8)")
      ->capture_default_str();
  app->add_option("--priority", o->priority, "higher runs first")->capture_default_str();
  app->add_option("--tag", o->tag, "a label for the run");
  app->add_option("--config", o->config, "run config JSON (method settings)");
  app->add_option("--max-attempts", o->max_attempts, "attempts per job (default: scheduler's)");
  app->add_option("--job-kinds", o->job_kinds,
                  "for testing only: CALIBRATE_KIND,EVALUATE_KIND (empty evaluate: none)")
      ->group("");  // hidden: the product path is calibrate + evaluate
  app->add_flag("--json", o->json, "print the reply as JSON");
  app->add_option("--idempotency-key", o->idempotency_key,
                  "the same key submits at most one run, however often the command is "
                  "repeated (default: a random key; a lost reply is resent with it)");
  AddConnectOption(app, &o->connect);
  return [o] { return RunSubmit(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
