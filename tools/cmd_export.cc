// `fleetcal export JOB --format colmap|ply|tum -o DIR [--json]`: the
// reconstruction an evaluate job made with the calibrated model, for the tools
// downstream: COLMAP's text model (3D Gaussian Splatting, NeRF), the coloured
// PLY, or the TUM trajectories (calibrated, pretrained, ground truth). Read
// from the scheduler's store over the protocol, as `fleetcal pull` does, each
// artifact checksum-verified.
#include <algorithm>
#include <filesystem>
#include <iostream>
#include <map>

#include "common/fs.h"
#include "jobs/eval/colmap_text.h"
#include "tools/client_cli.h"
#include "tools/run_client.h"

namespace fleetcal::tools {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct ExportOptions {
  std::string job;
  std::string format;
  std::string out;
  bool json = false;
  std::string connect;
};

// The job as the scheduler knows it (STATUS of its run: job ids are
// <run>.<kind letter><number>, docs/PROTOCOL.md), refused unless it is a
// succeeded evaluate job.
Status CheckExportable(scheduler::Client& client, const std::string& job) {
  const size_t dot = job.rfind('.');
  const Status unknown = NotFound("job " + job + " is not known to the scheduler");
  if (dot == std::string::npos || dot == 0) return unknown;
  auto status = RunStatus(client, job.substr(0, dot), /*with_metrics=*/false);
  if (!status.ok()) return status.status().code() == StatusCode::kNotFound ? unknown : status.status();
  for (const auto& j : status->value("jobs", json::array())) {
    if (j.value("id", std::string()) != job) continue;
    const std::string kind = j.value("kind", std::string());
    if (kind != "evaluate")
      return InvalidArgument("job " + job + " is a " + kind +
                             " job; export writes the reconstruction of an evaluate job");
    const std::string state = j.value("state", std::string());
    if (state != "succeeded")
      return FailedPrecondition("job " + job + " is " + state + "; export needs it succeeded");
    return Status::Ok();
  }
  return unknown;
}

// The job's artifacts by name, the bytes of those in `wanted`.
StatusOr<std::map<std::string, std::string>> Download(scheduler::Client& client, const std::string& job,
                                                      const std::vector<std::string>& wanted) {
  ASSIGN_OR_RETURN(std::vector<json> list, ListJobArtifacts(client, job));
  std::map<std::string, std::string> out;
  for (const auto& a : list) {
    const std::string name = a.value("name", std::string());
    if (std::find(wanted.begin(), wanted.end(), name) == wanted.end()) continue;
    ASSIGN_OR_RETURN(out[name], PullBytes(client, {{"job", job}, {"artifact", a["id"]}}, nullptr));
  }
  for (const auto& name : wanted)
    if (!out.count(name))
      return FailedPrecondition("job " + job + " has no artifact " + name +
                                (name == "cameras_calibrated.json"
                                     ? " (it was evaluated by a worker that did not store its cameras yet; "
                                       "evaluate the scene again to export COLMAP)"
                                     : ""));
  return out;
}

StatusOr<std::vector<std::string>> Export(scheduler::Client& client, const ExportOptions& o) {
  RETURN_IF_ERROR(CheckExportable(client, o.job));
  RETURN_IF_ERROR(MakeDirs(o.out));
  std::vector<std::string> written;
  auto write = [&](const std::string& name, const std::string& bytes) -> Status {
    const std::string path = (fs::path(o.out) / name).string();
    RETURN_IF_ERROR(WriteFileAtomic(path, bytes));
    written.push_back(path);
    return Status::Ok();
  };
  if (o.format == "ply") {
    ASSIGN_OR_RETURN(auto files, Download(client, o.job, {"calibrated.ply"}));
    RETURN_IF_ERROR(write("calibrated.ply", files["calibrated.ply"]));
  } else if (o.format == "tum") {
    const std::vector<std::string> names = {"trajectory_calibrated.txt", "trajectory_pretrained.txt",
                                            "trajectory_gt.txt"};
    ASSIGN_OR_RETURN(auto files, Download(client, o.job, names));
    for (const auto& name : names) RETURN_IF_ERROR(write(name, files[name]));
  } else {
    ASSIGN_OR_RETURN(auto files, Download(client, o.job, {"cameras_calibrated.json", "calibrated.ply"}));
    auto rec = eval::ParseReconstruction(files["cameras_calibrated.json"]);
    if (!rec.ok()) return rec.status().WithContext("job " + o.job + " cameras_calibrated.json");
    auto points = eval::ParsePly(files["calibrated.ply"]);
    if (!points.ok()) return points.status().WithContext("job " + o.job + " calibrated.ply");
    const eval::ColmapTextModel model = eval::FormatColmapText(*rec, *points);
    RETURN_IF_ERROR(write("cameras.txt", model.cameras));
    RETURN_IF_ERROR(write("images.txt", model.images));
    RETURN_IF_ERROR(write("points3D.txt", model.points3d));
  }
  return written;
}

int RunExport(const ExportOptions& o) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(o.connect));
  if (!client.ok()) return ExitFor(client.status(), "export");
  auto written = Export(**client, o);
  if (!written.ok()) return ExitFor(written.status(), "export");
  if (o.json) {
    std::cout << json({{"job", o.job}, {"format", o.format}, {"files", *written}}).dump() << "\n";
  } else {
    for (const auto& path : *written) std::cout << path << "\n";
  }
  return kExitOk;
}

Command kExport("export", "Write an evaluate job's reconstruction as COLMAP text, PLY or TUM trajectories",
                [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<ExportOptions>();
  app->add_option("job", o->job, "evaluate job id")->required();
  app->add_option("--format", o->format,
                  "colmap (cameras.txt, images.txt, points3D.txt), ply (calibrated.ply) or tum "
                  "(trajectory_{calibrated,pretrained,gt}.txt)")
      ->required()
      ->check(CLI::IsMember({"colmap", "ply", "tum"}));
  app->add_option("-o,--out", o->out, "folder to write into")->required();
  app->add_flag("--json", o->json, "print {job, format, files} as JSON");
  AddConnectOption(app, &o->connect);
  return [o] { return RunExport(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
