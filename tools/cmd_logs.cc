// `fleetcal logs JOB [--attempt N] [--follow] [--json]`.
#include <chrono>
#include <thread>

#include "tools/client_cli.h"

namespace fleetcal::tools {
namespace {

struct LogsOptions {
  std::string job;
  int attempt = -1;
  bool follow = false;
  bool json = false;  // one object per line: {seq, attempt, line}
  std::string connect;
};

int RunLogs(const LogsOptions& o) {
  int64_t after = 0;
  while (true) {
    nlohmann::json req = {{"job", o.job}, {"after", after}};
    if (o.attempt >= 0) req["attempt"] = o.attempt;
    auto reply = Ask(o.connect, protocol::Make(protocol::Type::kLogs, req));
    if (!reply.ok()) return ExitFor(reply.status(), "logs");
    for (const auto& l : reply->body["lines"]) {
      if (o.json) {
        std::cout << nlohmann::json{{"seq", l["seq"]}, {"attempt", l["attempt"]}, {"line", l["line"]}}.dump()
                  << "\n";
      } else {
        std::cout << "[" << l["attempt"].get<int>() << "] " << l["line"].get<std::string>() << "\n";
      }
      after = std::max<int64_t>(after, l["seq"].get<int64_t>());
    }
    std::cout.flush();
    std::string state = reply->body.value("state", "succeeded");
    bool done = state == "succeeded" || state == "failed" || state == "cancelled";
    if (!o.follow || done) return kExitOk;
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
}

Command kLogs("logs", "Print a job's log lines (every attempt, or --attempt N)",
              [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<LogsOptions>();
  app->add_option("job", o->job, "job id")->required();
  app->add_option("--attempt", o->attempt, "only this attempt");
  app->add_flag("--follow,-f", o->follow, "keep printing until the job ends");
  app->add_flag("--json", o->json, "one JSON object per line: {seq, attempt, line}");
  AddConnectOption(app, &o->connect);
  return [o] { return RunLogs(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
