// `fleetcal ate EST.txt GT.txt [--json]`: the absolute trajectory error of a
// TUM-format trajectory against ground truth (poses paired by order), after a
// least-squares similarity alignment (Umeyama), as the evaluate job computes it.
#include <cstdio>
#include <iostream>

#include <nlohmann/json.hpp>

#include "jobs/eval/export.h"
#include "jobs/eval/metrics.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct AteOptions {
  std::string est, gt;
  bool json = false;
};

int RunAte(const AteOptions& o) {
  auto est = eval::ReadTumTrajectory(o.est);
  auto gt = eval::ReadTumTrajectory(o.gt);
  for (const auto* t : {&est, &gt})
    if (!t->ok()) {
      std::cerr << "fleetcal ate: " << t->status().message() << "\n";
      return kExitUsage;
    }
  if (est->size() != gt->size()) {
    std::cerr << "fleetcal ate: " << o.est << " has " << est->size() << " poses, " << o.gt << " has " << gt->size()
              << "\n";
    return kExitUsage;
  }
  std::vector<Eigen::Matrix4d> a, b;
  for (const auto& p : *est) a.push_back(p.world_from_cam);
  for (const auto& p : *gt) b.push_back(p.world_from_cam);
  auto ate = eval::ComputeAteFromPoses(a, b);
  if (!ate.ok()) {
    std::cerr << "fleetcal ate: " << ate.status().message() << "\n";
    return kExitUsage;
  }
  if (o.json) {
    std::cout << nlohmann::json({{"ate_m", ate->rmse}, {"scale", ate->gt_from_est.scale}, {"poses", a.size()}}).dump()
              << "\n";
  } else {
    std::printf("ATE %.6f m over %zu poses (similarity scale %.4f)\n", ate->rmse, a.size(), ate->gt_from_est.scale);
  }
  return kExitOk;
}

Command kAte("ate", "Absolute trajectory error of a TUM trajectory against ground truth (after Umeyama)",
             [](CLI::App* app) -> RunFn {
               auto o = std::make_shared<AteOptions>();
               app->add_option("estimate", o->est, "estimated trajectory (TUM format)")->required();
               app->add_option("ground_truth", o->gt, "ground-truth trajectory (TUM format)")->required();
               app->add_flag("--json", o->json, "print JSON");
               return [o] { return RunAte(*o); };
             });

}  // namespace
}  // namespace fleetcal::tools
