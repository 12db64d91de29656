#include "jobs/eval/align_benchmark.h"

#include <chrono>
#include <ctime>

#include "jobs/eval/metrics.h"

namespace fleetcal::eval {

StatusOr<AlignerFigures> EvaluateAligner(const align::AlignBenchmark& bench, const align::AlignOptions& options,
                                         align::Optimizer optimize) {
  // CPU time as well: on a shared machine wall time measures the neighbours.
  timespec c0{}, c1{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
  const auto t0 = std::chrono::steady_clock::now();
  ASSIGN_OR_RETURN(align::AlignResult r, optimize ? align::GlobalAlignWith(bench.problem, options, optimize)
                                                  : align::GlobalAlign(bench.problem, options));
  const auto t1 = std::chrono::steady_clock::now();
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
  AlignerFigures fig;
  fig.seconds = std::chrono::duration<double>(t1 - t0).count();
  fig.cpu_seconds = static_cast<double>(c1.tv_sec - c0.tv_sec) + 1e-9 * static_cast<double>(c1.tv_nsec - c0.tv_nsec);
  fig.final_loss = r.final_loss;
  fig.iterations = r.iterations;
  std::vector<Eigen::Matrix4d> poses;
  std::vector<double> focals;
  for (const auto& v : r.views) {
    poses.push_back(v.world_from_cam);
    focals.push_back(v.focal);
  }
  ASSIGN_OR_RETURN(AteResult ate, ComputeAteFromPoses(poses, bench.gt_world_from_cam));
  fig.ate_m = ate.rmse;
  ASSIGN_OR_RETURN(double afe, MeanRelativeFocalError(focals, bench.gt_focal));
  fig.afe_pct = 100.0 * afe;
  ASSIGN_OR_RETURN(RotationErrorStats rre, RelativeRotationError(poses, bench.gt_world_from_cam));
  fig.rre_mean_deg = rre.mean_deg;
  std::vector<float> all_depth, all_gt;
  for (size_t v = 0; v < r.views.size(); ++v) {
    all_depth.insert(all_depth.end(), r.views[v].depth.begin(), r.views[v].depth.end());
    all_gt.insert(all_gt.end(), bench.gt_depth[v].begin(), bench.gt_depth[v].end());
  }
  ASSIGN_OR_RETURN(fig.depth_rel_err, MedianRelativeDepthError(all_depth, all_gt, ate.gt_from_est.scale));

  std::vector<double> calibrated, raw;
  std::vector<uint8_t> inlier;
  size_t kept = 0, kept_outliers = 0;
  for (size_t e = 0; e < r.pairs.size(); ++e) {
    const auto& pair = r.pairs[e];
    const auto& pred = bench.problem.edges[e];
    for (int s = 0; s < 2; ++s) {
      const auto& w = s == 0 ? pair.weight_i : pair.weight_j;
      const auto& c = s == 0 ? pred.conf_i : pred.conf_j;
      const auto& o = s == 0 ? bench.outlier_i[e] : bench.outlier_j[e];
      const auto& valid = s == 0 ? pair.valid_i : pair.valid_j;
      for (size_t k = 0; k < w.size(); ++k) {
        calibrated.push_back(w[k]);
        raw.push_back(c[k]);
        inlier.push_back(o[k] ? 0 : 1);
        if (valid[k]) {
          ++kept;
          kept_outliers += o[k] ? 1 : 0;
        }
      }
    }
  }
  ASSIGN_OR_RETURN(fig.auc_calibrated, RocAuc(calibrated, inlier));
  ASSIGN_OR_RETURN(fig.auc_raw, RocAuc(raw, inlier));
  fig.pseudo_coverage = static_cast<double>(kept) / static_cast<double>(calibrated.size());
  fig.pseudo_outlier_frac = kept ? static_cast<double>(kept_outliers) / static_cast<double>(kept) : 0.0;
  return fig;
}

StatusOr<OfficialFigures> EvaluateOfficial(const align::AlignBenchmark& bench) {
  OfficialFigures fig;
  if (bench.official_world_from_cam.empty()) return fig;
  fig.present = true;
  ASSIGN_OR_RETURN(AteResult ate, ComputeAteFromPoses(bench.official_world_from_cam, bench.gt_world_from_cam));
  fig.ate_m = ate.rmse;
  ASSIGN_OR_RETURN(double afe, MeanRelativeFocalError(bench.official_focal, bench.gt_focal));
  fig.afe_pct = 100.0 * afe;
  return fig;
}

}  // namespace fleetcal::eval
