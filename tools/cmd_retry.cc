// `fleetcal retry JOB|RUN`: failed or cancelled jobs run again.
#include "tools/client_cli.h"

namespace fleetcal::tools {
namespace {

struct RetryOptions {
  std::string id;
  std::string connect;
};

Command kRetry("retry", "Retry a failed or cancelled job (or every such job of a run)",
               [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<RetryOptions>();
  app->add_option("id", o->id, "job or run id")->required();
  AddConnectOption(app, &o->connect);
  return [o] {
    auto reply = Ask(o->connect, protocol::Make(protocol::Type::kRetry, {{"id", o->id}}));
    if (!reply.ok()) return ExitFor(reply.status(), "retry");
    std::cout << "retry " << o->id << ": " << reply->body.value("retried", 0) << " jobs\n";
    return kExitOk;
  };
});

}  // namespace
}  // namespace fleetcal::tools
