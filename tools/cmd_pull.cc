// `fleetcal pull SCENE [-o DIR] [--run RUN]`: the newest successful adapter.
#include <filesystem>

#include "common/fs.h"
#include "common/sha256.h"
#include "tools/client_cli.h"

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
  std::string bytes;
  nlohmann::json art;
  // One chunk per request until done: the scheduler never queues more than
  // one chunk for us.
  while (true) {
    req["offset"] = static_cast<int64_t>(bytes.size());
    auto reply = (*client)->Request(protocol::Make(protocol::Type::kPull, req));
    if (!reply.ok()) return ExitFor(reply.status(), "pull");
    if (reply->frames.size() != 1 || !reply->body.contains("artifact")) {
      std::cerr << "fleetcal pull: unexpected reply\n";
      return kExitFailed;
    }
    art = reply->body["artifact"];
    if (reply->body["offset"].get<int64_t>() != static_cast<int64_t>(bytes.size())) {
      std::cerr << "fleetcal pull: reply out of order\n";
      return kExitFailed;
    }
    bytes += reply->frames[0];
    req["artifact"] = art["id"];  // the same artifact even if a newer one lands
    if (reply->body["done"].get<bool>()) break;
  }
  if (Sha256Hex(bytes) != art["sha256"].get<std::string>()) {
    std::cerr << "fleetcal pull: checksum mismatch for artifact " << art["id"] << "\n";
    return kExitFailed;
  }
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
