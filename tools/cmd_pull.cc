// `fleetcal pull SCENE [-o DIR] [--candidate | --run RUN | --artifact ID]
// [--base SHA]`: the scene's champion adapter (the approved one), or its
// candidate (the newest), a run's, or one by id; checksum-verified.
#include <filesystem>

#include "common/fs.h"
#include "tools/client_cli.h"
#include "tools/run_client.h"

namespace fleetcal::tools {
namespace {

struct PullOptions {
  std::string scene;
  std::string out = ".";
  std::string run;
  int64_t artifact = 0;
  bool candidate = false;
  std::string base;
  std::string connect;
  bool json = false;
};

// A scene without a champion: say how to get the adapter it does have.
Status WithPullHint(const Status& st, const PullOptions& o) {
  if (st.code() != StatusCode::kNotFound || o.candidate || !o.run.empty() || o.artifact > 0) {
    return st;
  }
  return NotFound(st.message() + ". `fleetcal pull " + o.scene +
                  " --candidate` fetches its newest adapter; `fleetcal adapters " + o.scene +
                  "` lists them and `fleetcal promote " + o.scene +
                  " --run RUN` approves one");
}

int RunPull(const PullOptions& o) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect));
  if (!client.ok()) return ExitFor(client.status(), "pull");
  nlohmann::json req = {{"scene", o.scene}};
  if (!o.run.empty()) req["run"] = o.run;
  if (o.artifact > 0) req = {{"artifact", o.artifact}};
  if (o.candidate) req["alias"] = "candidate";
  if (!o.base.empty()) req["base"] = o.base;
  nlohmann::json art;
  // Chunk by chunk, pinned to one artifact, checksum-verified.
  auto bytes_or = PullBytes(**client, req, &art);
  if (!bytes_or.ok()) return ExitFor(WithPullHint(bytes_or.status(), o), "pull");
  const std::string& bytes = *bytes_or;
  if (Status st = MakeDirs(o.out); !st.ok()) return ExitFor(st, "pull");
  std::string path = (std::filesystem::path(o.out) / art["name"].get<std::string>()).string();
  if (Status st = WriteFileAtomic(path, bytes); !st.ok()) return ExitFor(st, "pull");
  if (o.json) {
    art["path"] = path;
    std::cout << art.dump() << "\n";
  } else {
    std::cout << path << " (" << bytes.size() << " bytes, job " << art["job"].get<std::string>()
              << ", sha256 " << art["sha256"].get<std::string>().substr(0, 12) << ")\n";
  }
  return kExitOk;
}

Command kPull("pull", "Download a scene's champion adapter, or its candidate, a run's or one by id (checksum-verified)",
              [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<PullOptions>();
  app->add_option("scene", o->scene, "scene id")->required();
  app->add_option("-o,--out", o->out, "folder to write into")->capture_default_str();
  auto* which = app->add_option_group("which adapter", "default: the scene's champion");
  which->add_flag("--candidate", o->candidate, "the scene's newest adapter, approved or not");
  which->add_option("--run", o->run, "the scene's adapter of this run");
  which->add_option("--artifact", o->artifact, "the adapter with this artifact id")
      ->check(CLI::PositiveNumber);
  which->require_option(0, 1);
  app->add_option("--base", o->base,
                  "SHA-256 of the base model the adapter must be for (needed once the scene "
                  "has adapters of several)");
  app->add_flag("--json", o->json, "print the artifact as JSON");
  AddConnectOption(app, &o->connect);
  return [o] { return RunPull(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
