// `fleetcal promote SCENE --run RUN | --artifact ID`: makes that adapter the
// scene's champion on its base model (what `fleetcal pull SCENE` serves).
#include "tools/client_cli.h"
#include "tools/run_client.h"

namespace fleetcal::tools {
namespace {

struct PromoteOptions {
  std::string scene;
  std::string run;
  int64_t artifact = 0;
  std::string connect;
};

int RunPromote(const PromoteOptions& o) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect));
  if (!client.ok()) return ExitFor(client.status(), "promote");
  nlohmann::json promotion = {{"scene", o.scene}};
  if (o.artifact > 0) {
    promotion["artifact"] = o.artifact;
  } else {
    promotion["run"] = o.run;
  }
  auto done = PromoteAdapters(**client, nlohmann::json::array({promotion}), "fleetcal promote");
  if (!done.ok()) return ExitFor(done.status(), "promote");
  for (const auto& p : *done) {
    std::cout << "champion of " << p["scene"].get<std::string>() << ": artifact "
              << p["artifact"].get<int64_t>() << "\n";
  }
  return kExitOk;
}

Command kPromote("promote", "Make a run's (or an artifact's) adapter the champion of a scene",
                 [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<PromoteOptions>();
  app->add_option("scene", o->scene, "scene id")->required();
  auto* which = app->add_option_group("which adapter");
  which->add_option("--run", o->run, "the scene's adapter of this run");
  which->add_option("--artifact", o->artifact, "the adapter with this artifact id")
      ->check(CLI::PositiveNumber);
  which->require_option(1);
  AddConnectOption(app, &o->connect);
  return [o] { return RunPromote(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
