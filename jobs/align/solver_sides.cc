#include "jobs/align/solver_sides.h"

#include <cmath>

namespace fleetcal::align {

void MakeSides(const AlignProblem& problem, const AlignOptions& options, std::vector<Side>* sides,
               std::vector<double>* pair_norm) {
  const int n_edges = static_cast<int>(problem.edges.size());
  const size_t P = static_cast<size_t>(problem.height) * problem.width;
  sides->assign(2 * n_edges, Side());
  pair_norm->assign(n_edges, 0.0);
  for (int e = 0; e < n_edges; ++e) {
    const auto& ed = problem.edges[e];
    for (int s = 0; s < 2; ++s) {
      Side& sd = (*sides)[2 * e + s];
      sd.edge = e;
      sd.view = s == 0 ? ed.i : ed.j;
      sd.pts = s == 0 ? ed.pts_i.data() : ed.pts_j.data();
      const auto& conf = s == 0 ? ed.conf_i : ed.conf_j;
      sd.base.resize(P);
      for (size_t k = 0; k < P; ++k) sd.base[k] = BaseWeight(conf[k], options);
      sd.w = sd.base;
      sd.beta.assign(P, 0.0f);
      for (size_t k = 0; k < P; ++k)
        (*pair_norm)[e] += Eigen::Vector3d(sd.pts[3 * k], sd.pts[3 * k + 1], sd.pts[3 * k + 2]).norm();
    }
    (*pair_norm)[e] /= 2.0 * P;
  }
}

Status FinishSolve(const AlignmentState& state, double final_loss, const std::string& solver,
                   std::vector<Side>* sides, std::vector<PairWeights>* weights) {
  for (size_t v = 0; v < state.focal.size(); ++v) {
    bool ok = std::isfinite(state.focal[v]) && state.world_from_cam[v].ToMatrix().allFinite();
    for (double d : state.depth[v]) ok = ok && std::isfinite(d);
    if (!ok) return FailedPrecondition(solver + " produced non-finite values for view " + std::to_string(v));
  }
  if (!std::isfinite(final_loss)) return FailedPrecondition(solver + ": non-finite final loss");
  const size_t n_edges = sides->size() / 2;
  weights->assign(n_edges, PairWeights());
  for (size_t e = 0; e < n_edges; ++e) {
    (*weights)[e].weight_i = std::move((*sides)[2 * e].w);
    (*weights)[e].weight_j = std::move((*sides)[2 * e + 1].w);
  }
  return Status::Ok();
}

}  // namespace fleetcal::align
