// `fleetcal pull SCENE [-o DIR] [--run RUN]`: the newest successful adapter.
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
  std::string connect;
  bool json = false;
};

int RunPull(const PullOptions& o) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect));
  if (!client.ok()) return ExitFor(client.status(), "pull");
  nlohmann::json req = {{"scene", o.scene}};
  if (!o.run.empty()) req["run"] = o.run;
  nlohmann::json art;
  // Chunk by chunk, pinned to one artifact, checksum-verified.
  auto bytes_or = PullBytes(**client, req, &art);
  if (!bytes_or.ok()) return ExitFor(bytes_or.status(), "pull");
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

Command kPull("pull", "Download the newest successful adapter of a scene (checksum-verified)",
              [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<PullOptions>();
  app->add_option("scene", o->scene, "scene id")->required();
  app->add_option("-o,--out", o->out, "folder to write into")->capture_default_str();
  app->add_option("--run", o->run, "only adapters of this run");
  app->add_flag("--json", o->json, "print the artifact as JSON");
  AddConnectOption(app, &o->connect);
  return [o] { return RunPull(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
