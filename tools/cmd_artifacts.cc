// `fleetcal artifacts JOB [-o DIR] [--json]`: lists a job's artifacts
// (adapter, trajectories, PLY, diagnostics) and, with -o, downloads each,
// checksum-verified.
#include <filesystem>
#include <iostream>

#include "common/fs.h"
#include "tools/client_cli.h"
#include "tools/run_client.h"

namespace fleetcal::tools {
namespace {

struct ArtifactsOptions {
  std::string job;
  std::string out;
  bool json = false;
  std::string connect;
};

int RunArtifacts(const ArtifactsOptions& o) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect));
  if (!client.ok()) return ExitFor(client.status(), "artifacts");
  auto list = ListJobArtifacts(**client, o.job);
  if (!list.ok()) return ExitFor(list.status(), "artifacts");
  nlohmann::json out = nlohmann::json::array();
  for (auto a : *list) {
    if (!o.out.empty()) {
      auto bytes = PullBytes(**client, {{"job", o.job}, {"artifact", a["id"]}}, nullptr);
      if (!bytes.ok()) return ExitFor(bytes.status(), "artifacts");
      std::string path =
          (std::filesystem::path(o.out) / std::filesystem::path(a["name"].get<std::string>()).filename()).string();
      if (Status st = MakeDirs(o.out); !st.ok()) return ExitFor(st, "artifacts");
      if (Status st = WriteFileAtomic(path, *bytes); !st.ok()) return ExitFor(st, "artifacts");
      a["path"] = path;
    }
    out.push_back(a);
  }
  if (o.json) {
    std::cout << nlohmann::json({{"job", o.job}, {"artifacts", out}}).dump() << "\n";
  } else {
    for (const auto& a : out) {
      std::printf("%-8s %-32s %10lld  %s%s\n", a["kind"].get<std::string>().c_str(), a["name"].get<std::string>().c_str(),
                  static_cast<long long>(a["bytes"].get<int64_t>()), a["sha256"].get<std::string>().substr(0, 16).c_str(),
                  a.contains("path") ? ("  -> " + a["path"].get<std::string>() + " (verified)").c_str() : "");
    }
    if (out.empty()) std::cout << "job " << o.job << " has no artifacts\n";
  }
  return kExitOk;
}

Command kArtifacts("artifacts", "List a job's artifacts; with -o download them, checksum-verified",
                   [](CLI::App* app) -> RunFn {
                     auto o = std::make_shared<ArtifactsOptions>();
                     app->add_option("job", o->job, "job id")->required();
                     app->add_option("-o,--out", o->out, "folder to download into");
                     app->add_flag("--json", o->json, "print JSON");
                     AddConnectOption(app, &o->connect);
                     return [o] { return RunArtifacts(*o); };
                   });

}  // namespace
}  // namespace fleetcal::tools
