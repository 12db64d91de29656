// `fleetcal compare RUN_A RUN_B [--json]`: per scene both ran and per gated
// metric, the two values, the change and whether B is within the nightly
// tolerances of A; exits 1 when some metric regresses.
#include "tools/client_cli.h"
#include "tools/run_client.h"
#include "tools/run_comparison.h"
#include "tools/threshold_options.h"

namespace fleetcal::tools {
namespace {

struct CompareOptions {
  std::string run_a, run_b;
  RegressionThresholds thresholds;
  bool json = false;
  std::string connect;
};

int RunCompare(const CompareOptions& o) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect));
  if (!client.ok()) return ExitFor(client.status(), "compare");
  auto a = RunStatus(**client, o.run_a, true);
  if (!a.ok()) return ExitFor(a.status(), "compare");
  auto b = RunStatus(**client, o.run_b, true);
  if (!b.ok()) return ExitFor(b.status(), "compare");
  RunComparison c = CompareRuns(SnapshotFromStatus(*a), SnapshotFromStatus(*b), o.thresholds);
  if (o.json) {
    std::cout << RunComparisonJson(c).dump() << "\n";
  } else {
    std::cout << RunComparisonText(c);
  }
  return c.passes() ? kExitOk : kExitFailed;
}

Command kCompare("compare", "Compare two runs' metrics per scene against the nightly tolerances",
                 [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<CompareOptions>();
  app->add_option("run_a", o->run_a, "the reference run")->required();
  app->add_option("run_b", o->run_b, "the run compared with it")->required();
  AddThresholdOptions(app, &o->thresholds);
  app->add_flag("--json", o->json, "print JSON");
  AddConnectOption(app, &o->connect);
  return [o] { return RunCompare(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
