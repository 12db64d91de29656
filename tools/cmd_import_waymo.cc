// fleetcal import-waymo: a Waymo Open Dataset segment to a native segment.
#include <iostream>
#include <memory>

#include <spdlog/spdlog.h>

#include "jobs/data/waymo_import.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct ImportWaymoOptions {
  std::string tfrecord;
  std::string out;
  int camera = 1;
  bool force = false;
  bool json = false;
};

int RunImportWaymo(const ImportWaymoOptions& o) {
  data::WaymoImportOptions opt;
  opt.camera = o.camera;
  opt.overwrite = o.force;
  auto r = data::ImportWaymoSegment(o.tfrecord, o.out, opt);
  if (!r.ok()) {
    spdlog::error("import-waymo: {}", r.status().ToString());
    // Bad input (a corrupt or wrong file, an existing output) is exit 2.
    return r.status().retryable() ? kExitFailed : kExitUsage;
  }
  if (o.json) {
    std::cout << "{\"id\":\"" << r->id << "\",\"frames\":" << r->frames << ",\"path\":\"" << o.out << "\"}\n";
  } else {
    std::cout << r->id << "\t" << o.out << "\n";
  }
  spdlog::info("import-waymo: {} frames of {} written to {}", r->frames, r->id, o.out);
  return kExitOk;
}

Command kImportWaymo("import-waymo", "Import a Waymo Open Dataset segment (.tfrecord) as a native segment",
                     [](CLI::App* app) -> RunFn {
                       auto o = std::make_shared<ImportWaymoOptions>();
                       app->add_option("tfrecord", o->tfrecord, "SEGMENT.tfrecord")->required();
                       app->add_option("--out", o->out, "output segment folder")->required();
                       app->add_option("--camera", o->camera, "camera number (1 FRONT ... 5 SIDE_RIGHT)")
                           ->capture_default_str();
                       app->add_flag("--force", o->force, "replace the output folder if it exists");
                       app->add_flag("--json", o->json, "print the result as JSON");
                       return [o] { return RunImportWaymo(*o); };
                     });

}  // namespace
}  // namespace fleetcal::tools
