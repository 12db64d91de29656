// `fleetcal cancel RUN|JOB` and `fleetcal retry JOB|RUN`.
#include "tools/client_cli.h"

namespace fleetcal::tools {
namespace {

struct IdOptions {
  std::string id;
  std::string connect;
};

int RunIdRequest(protocol::Type type, const IdOptions& o, const char* verb, const char* field) {
  auto reply = Ask(o.connect, protocol::Make(type, {{"id", o.id}}));
  if (!reply.ok()) return ExitFor(reply.status(), verb);
  std::cout << verb << " " << o.id << ": " << reply->body.value(field, 0) << " jobs\n";
  return kExitOk;
}

Command kCancel("cancel", "Cancel a run or a job (and what depends on it)",
                [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<IdOptions>();
  app->add_option("id", o->id, "run or job id")->required();
  AddConnectOption(app, &o->connect);
  return [o] { return RunIdRequest(protocol::Type::kCancel, *o, "cancel", "cancelled"); };
});

}  // namespace
}  // namespace fleetcal::tools
