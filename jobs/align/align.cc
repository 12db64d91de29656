#include "jobs/align/align.h"

#include <chrono>
#include <cmath>
#include <numeric>
#include <string>

#include "jobs/align/align_with.h"
#include "jobs/align/init.h"

namespace fleetcal::align {
namespace {

bool AllFinite(const std::vector<float>& v) {
  for (float x : v)
    if (!std::isfinite(x)) return false;
  return true;
}

int Find(std::vector<int>& parent, int x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

double Seconds(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

}  // namespace

Eigen::Matrix4d AlignedView::cam_from_world() const {
  return Rigid3d::FromMatrix(world_from_cam).Inverse().ToMatrix();
}

Status AlignProblem::Validate() const {
  if (num_views < 2)
    return InvalidArgument("alignment needs at least 2 views, got " + std::to_string(num_views));
  if (height <= 0 || width <= 0)
    return InvalidArgument("alignment: bad image size " + std::to_string(height) + "x" + std::to_string(width));
  if (edges.empty()) return InvalidArgument("alignment: the pair graph has no edges");
  const size_t P = static_cast<size_t>(height) * width;
  std::vector<int> parent(num_views);
  std::iota(parent.begin(), parent.end(), 0);
  for (size_t e = 0; e < edges.size(); ++e) {
    const PairPrediction& ed = edges[e];
    const std::string name = "alignment: edge " + std::to_string(e) + " (" + std::to_string(ed.i) +
                             ", " + std::to_string(ed.j) + ")";
    if (ed.i < 0 || ed.j < 0 || ed.i >= num_views || ed.j >= num_views || ed.i == ed.j)
      return InvalidArgument(name + ": view index out of range [0, " + std::to_string(num_views) +
                             ") or a self-pair");
    if (ed.pts_i.size() != 3 * P || ed.pts_j.size() != 3 * P || ed.conf_i.size() != P ||
        ed.conf_j.size() != P)
      return InvalidArgument(name + ": buffers of " + std::to_string(ed.pts_i.size()) + "/" +
                             std::to_string(ed.pts_j.size()) + " points and " +
                             std::to_string(ed.conf_i.size()) + "/" + std::to_string(ed.conf_j.size()) +
                             " confidences, expected [H, W, 3] and [H, W] with H=" +
                             std::to_string(height) + " W=" + std::to_string(width));
    if (!AllFinite(ed.pts_i) || !AllFinite(ed.pts_j))
      return InvalidArgument(name + ": NaN or infinite predicted points");
    if (!AllFinite(ed.conf_i) || !AllFinite(ed.conf_j))
      return InvalidArgument(name + ": NaN or infinite confidence");
    for (const auto* c : {&ed.conf_i, &ed.conf_j})
      for (float x : *c)
        if (!(x > 0.0f)) return InvalidArgument(name + ": confidence must be > 0 (raw DUSt3R C >= 1)");
    parent[Find(parent, ed.i)] = Find(parent, ed.j);
  }
  for (int v = 0; v < num_views; ++v) {
    if (Find(parent, v) != Find(parent, 0))
      return InvalidArgument("alignment: the pair graph is disconnected (view " + std::to_string(v) +
                             " is not linked to view 0)");
  }
  return Status::Ok();
}

Status AlignOptions::Check() const {
  if (!(mu > 0.0) || !std::isfinite(mu)) return InvalidArgument("align options: mu must be > 0");
  if (reweight_period < 1) return InvalidArgument("align options: reweight_period must be >= 1");
  if (robust_warmup_iterations < 0) return InvalidArgument("align options: robust_warmup_iterations < 0");
  if (max_iterations < 1) return InvalidArgument("align options: max_iterations must be >= 1");
  if (!(tolerance >= 0.0)) return InvalidArgument("align options: tolerance must be >= 0");
  if (focal_iterations < 0) return InvalidArgument("align options: focal_iterations < 0");
  if (threads < 1) return InvalidArgument("align options: threads must be >= 1");
  if (!std::isfinite(exclusion_threshold)) return InvalidArgument("align options: thresholds must be finite");
  RETURN_IF_ERROR(pseudo_labels.Check());
  for (size_t v = 0; v < known_focals.size(); ++v)
    if (!(known_focals[v] > 0.0) || !std::isfinite(known_focals[v]))
      return InvalidArgument("align options: known focal of view " + std::to_string(v) + " must be > 0, got " +
                             std::to_string(known_focals[v]));
  if (device != "cpu" && device.rfind("cuda", 0) != 0)
    return InvalidArgument("align options: device '" + device + "' is not cpu or cuda[:N]");
  return Status::Ok();
}

StatusOr<AlignResult> GlobalAlign(const AlignProblem& problem, const AlignOptions& options) {
  const bool use_torch = options.solver == AlignSolver::kTorch ||
                         (options.solver == AlignSolver::kAuto && options.device != "cpu");
  return GlobalAlignWith(problem, options, use_torch ? OptimizeAlignmentTorch : OptimizeAlignment);
}

StatusOr<AlignResult> GlobalAlignWith(const AlignProblem& problem, const AlignOptions& options, Optimizer optimize) {
  RETURN_IF_ERROR(options.Check());
  RETURN_IF_ERROR(problem.Validate());
  if (!options.known_focals.empty() && options.known_focals.size() != static_cast<size_t>(problem.num_views))
    return InvalidArgument("align options: " + std::to_string(options.known_focals.size()) +
                           " known focals for " + std::to_string(problem.num_views) + " views");
  const auto t0 = std::chrono::steady_clock::now();
  ASSIGN_OR_RETURN(AlignmentState state, InitializeSpanningTree(problem, options));
  const auto t1 = std::chrono::steady_clock::now();
  std::vector<PairWeights> weights;
  ASSIGN_OR_RETURN(OptimizerReport report, optimize(problem, options, &state, &weights));
  const auto t2 = std::chrono::steady_clock::now();

  const int H = problem.height, W = problem.width;
  const size_t P = static_cast<size_t>(H) * W;
  AlignResult result;
  result.final_loss = report.final_loss;
  result.iterations = report.iterations;
  result.converged = report.converged;
  result.init_seconds = Seconds(t0, t1);
  result.solve_seconds = Seconds(t1, t2);
  result.views.resize(problem.num_views);
  for (int v = 0; v < problem.num_views; ++v) {
    AlignedView& out = result.views[v];
    out.world_from_cam = state.world_from_cam[v].ToMatrix();
    out.focal = state.focal[v];
    out.depth.assign(state.depth[v].begin(), state.depth[v].end());
  }
  result.pairs.resize(problem.edges.size());
  for (size_t e = 0; e < problem.edges.size(); ++e) {
    const PairPrediction& ed = problem.edges[e];
    AlignedPair& out = result.pairs[e];
    out.i = ed.i;
    out.j = ed.j;
    out.world_from_pair = state.world_from_pair[e];
    out.weight_i = std::move(weights[e].weight_i);
    out.weight_j = std::move(weights[e].weight_j);
    // Eq. 10: X~^{v,i} = T_i^{-1} T_v D_v / f_v (u', v', 1).
    const Rigid3d cam_i_from_world = state.world_from_cam[ed.i].Inverse();
    for (int s = 0; s < 2; ++s) {
      const int v = s == 0 ? ed.i : ed.j;
      const Rigid3d cam_i_from_cam_v = cam_i_from_world * state.world_from_cam[v];
      std::vector<float>& label = s == 0 ? out.label_i : out.label_j;
      label.resize(3 * P);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const size_t k = static_cast<size_t>(y) * W + x;
          const Eigen::Vector3d p =
              cam_i_from_cam_v * BackProject(x, y, state.depth[v][k], state.focal[v], W, H);
          for (int q = 0; q < 3; ++q) label[3 * k + q] = static_cast<float>(p(q));
        }
    }
  }
  // ... kept where the selection (by default: w > cutoff) says so.
  ASSIGN_OR_RETURN(PseudoLabelSelection selected,
                   SelectPseudoLabels(problem, result.pairs, options.pseudo_labels, options.conf_transform));
  for (size_t e = 0; e < result.pairs.size(); ++e) {
    result.pairs[e].valid_i = std::move(selected.valid_i[e]);
    result.pairs[e].valid_j = std::move(selected.valid_j[e]);
  }
  result.pseudo_labels = selected.summary;
  return result;
}

}  // namespace fleetcal::align
