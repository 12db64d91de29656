// The alignment objective of optimizer.h handed to Ceres: the same residuals
// (every valid pixel of every pair side, chi_v(p) - sigma_e T_e X), the same
// IRLS weights for Eq. 6's L1 distance, the same Eq. 9 re-weighting and
// schedule (SolveSchedule) and the same gauge; only the inner solve differs.
// Where the Eigen solver alternates closed-form pair similarities and a
// per-view Gauss-Newton step with the depths eliminated by hand, this one
// takes Levenberg-Marquardt steps on all parameters at once, each depth a
// 1-parameter block that DENSE_SCHUR eliminates (the bundle-adjustment
// structure Ceres is built for). `fleetcal bench align` runs both on the same
// input; the figures decide which one jobs run.
#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <string>

#include "jobs/align/optimizer_ceres.h"
#include "jobs/align/solver_sides.h"

namespace fleetcal::align {
namespace {

// Levenberg-Marquardt iterations per outer iteration, at most: the weights
// change between outer iterations, so each weighted problem is solved only
// until Ceres's own tolerances stop it or this many steps; far from the
// solution (a 5 % outlier scene's initialization) its first steps are
// rejected until the trust region shrinks, so fewer would not move.
constexpr int kStepsPerOuterIteration = 10;

// One pixel of one pair side. Parameters: the pair's [rotation increment (3),
// translation (3), log scale], the view's [rotation increment (3), translation
// (3)], the view's log focal and the pixel's depth. Rotations are increments on
// the rotations the residual points at, folded in after every solve, so the
// angle-axis vector stays small.
struct PixelResidual {
  const float* x;        // X, the pair's prediction in its own frame [3]
  double ax, ay;         // pixel offsets from the principal point
  const float* beta;     // IRLS weight of the squared residual, read at each evaluation
  const Eigen::Matrix3d* pair_rotation;
  const Eigen::Matrix3d* view_rotation;

  template <typename T>
  bool operator()(const T* pair, const T* view, const T* log_focal, const T* depth, T* residual) const {
    const Eigen::Matrix3d& rp = *pair_rotation;
    const Eigen::Matrix3d& rv = *view_rotation;
    T y[3], ry[3], c[3], rc[3];
    for (int q = 0; q < 3; ++q) y[q] = T(rp(q, 0) * x[0] + rp(q, 1) * x[1] + rp(q, 2) * x[2]);
    ceres::AngleAxisRotatePoint(pair, y, ry);
    const T inv_f = exp(-log_focal[0]);
    const T u = T(ax) * inv_f, v = T(ay) * inv_f;
    for (int q = 0; q < 3; ++q) c[q] = rv(q, 0) * u + rv(q, 1) * v + T(rv(q, 2));
    ceres::AngleAxisRotatePoint(view, c, rc);
    const T scale = exp(pair[6]);
    const T w = T(std::sqrt(static_cast<double>(*beta)));
    for (int q = 0; q < 3; ++q)
      residual[q] = w * (depth[0] * rc[q] + view[3 + q] - (scale * ry[q] + pair[3 + q]));
    return true;
  }
};

// The gauge. The objective shrinks with the world (scaling every pair scale,
// translation and depth by k scales every residual by k), so a joint step
// would collapse it, which the Eigen solver's closed-form pair steps cannot
// do; fixing one pair's scale or two camera centres instead leaves partial
// collapses (all other pairs shrink, or every view's rays fold onto its axis
// as its focal grows). This prior holds the sum of the log pair scales at 0
// (their product at 1, the Eigen solver's gauge) through each solve:
// sqrt(lambda) * sum_e log sigma_e, one residual over every pair block.
class ScaleGaugePrior : public ceres::CostFunction {
 public:
  ScaleGaugePrior(int pairs, const double* sqrt_weight) : sqrt_weight_(sqrt_weight) {
    set_num_residuals(1);
    for (int e = 0; e < pairs; ++e) mutable_parameter_block_sizes()->push_back(7);
  }
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const size_t pairs = parameter_block_sizes().size();
    double sum = 0;
    for (size_t e = 0; e < pairs; ++e) sum += parameters[e][6];
    residuals[0] = *sqrt_weight_ * sum;
    if (jacobians)
      for (size_t e = 0; e < pairs; ++e)
        if (jacobians[e]) {
          std::fill(jacobians[e], jacobians[e] + 7, 0.0);
          jacobians[e][6] = *sqrt_weight_;
        }
    return true;
  }

 private:
  const double* sqrt_weight_;
};

// The solver's parameters, in the blocks Ceres sees, and their state form.
struct CeresParameters {
  std::vector<std::array<double, 7>> pair;  // rotation increment, translation, log scale
  std::vector<Eigen::Matrix3d> pair_rotation;
  std::vector<std::array<double, 6>> view;  // rotation increment, translation
  std::vector<Eigen::Matrix3d> view_rotation;
  std::vector<double> log_focal;
  bool focal_fixed = false;  // known focals: constant blocks, the state's values stay bit for bit

  void From(const AlignmentState& s) {
    pair.resize(s.world_from_pair.size());
    pair_rotation.resize(pair.size());
    for (size_t e = 0; e < pair.size(); ++e) {
      const Sim3d& S = s.world_from_pair[e];
      pair[e] = {0, 0, 0, S.translation.x(), S.translation.y(), S.translation.z(), std::log(S.scale)};
      pair_rotation[e] = S.rotation;
    }
    view.resize(s.world_from_cam.size());
    view_rotation.resize(view.size());
    log_focal.resize(view.size());
    for (size_t v = 0; v < view.size(); ++v) {
      const Rigid3d& T = s.world_from_cam[v];
      view[v] = {0, 0, 0, T.translation.x(), T.translation.y(), T.translation.z()};
      view_rotation[v] = T.rotation;
      log_focal[v] = std::log(s.focal[v]);
    }
  }

  // Folds the rotation increments in (and zeroes them) and writes the state.
  void To(AlignmentState* s) {
    for (size_t e = 0; e < pair.size(); ++e) {
      auto& p = pair[e];
      pair_rotation[e] = ExpSO3(Eigen::Vector3d(p[0], p[1], p[2])) * pair_rotation[e];
      p[0] = p[1] = p[2] = 0;
      Sim3d& S = s->world_from_pair[e];
      S.rotation = pair_rotation[e];
      S.translation = Eigen::Vector3d(p[3], p[4], p[5]);
      S.scale = std::exp(p[6]);
    }
    for (size_t v = 0; v < view.size(); ++v) {
      auto& p = view[v];
      view_rotation[v] = ExpSO3(Eigen::Vector3d(p[0], p[1], p[2])) * view_rotation[v];
      p[0] = p[1] = p[2] = 0;
      s->world_from_cam[v].rotation = view_rotation[v];
      s->world_from_cam[v].translation = Eigen::Vector3d(p[3], p[4], p[5]);
      if (!focal_fixed) s->focal[v] = std::exp(log_focal[v]);
    }
  }
};

// Loss with the current weights, Eq. 9 when `reweight`, and the IRLS weights,
// for one edge: what optimizer.cc's residual pass computes, without the
// moments of its closed-form pair step.
double ResidualPass(const AlignmentState& s, int e, double pair_norm, const AlignOptions& options, int H, int W,
                    bool reweight, Side* sides) {
  const Sim3d& S = s.world_from_pair[e];
  const double zeta = S.scale * pair_norm;
  const double eps = 1e-2 * zeta, inv_mu = 1.0 / (options.mu * zeta);
  const size_t P = static_cast<size_t>(H) * W;
  double loss = 0.0;
  for (int side = 0; side < 2; ++side) {
    Side& sd = sides[side];
    const Rigid3d& T = s.world_from_cam[sd.view];
    double side_loss = 0.0;
    for (size_t k = 0; k < P; ++k) {
      if (sd.base[k] == 0.0f) continue;
      const int x = static_cast<int>(k % W), y = static_cast<int>(k / W);
      const Eigen::Vector3d chi = T * BackProject(x, y, s.depth[sd.view][k], s.focal[sd.view], W, H);
      const Eigen::Vector3d X(sd.pts[3 * k], sd.pts[3 * k + 1], sd.pts[3 * k + 2]);
      const double n = (chi - S * X).norm();
      if (reweight) {
        const double q = 1.0 + n * inv_mu;
        sd.w[k] = static_cast<float>(sd.base[k] / (q * q));
      }
      side_loss += sd.w[k] * n;
      sd.beta[k] = static_cast<float>(sd.w[k] / std::max(n, eps));
    }
    loss += side_loss / static_cast<double>(P);
  }
  return loss;
}

}  // namespace

StatusOr<OptimizerReport> OptimizeAlignmentCeres(const AlignProblem& problem, const AlignOptions& options,
                                                 AlignmentState* state, std::vector<PairWeights>* weights) {
  std::vector<Side> sides;        // 2e: view i's map of edge e, 2e + 1: view j's
  std::vector<double> pair_norm;  // z_e of Eq. 12
  MakeSides(problem, options, &sides, &pair_norm);
  const int n_views = problem.num_views, n_edges = static_cast<int>(pair_norm.size());
  const int H = problem.height, W = problem.width;
  const size_t P = static_cast<size_t>(H) * W;

  // The problem is built once: its residuals read beta through a pointer, so
  // a new weighting is a new problem without rebuilding it.
  CeresParameters params;
  params.From(*state);
  params.focal_fixed = !options.known_focals.empty();
  ceres::Problem::Options problem_options;
  problem_options.enable_fast_removal = false;
  ceres::Problem ceres_problem(problem_options);
  for (int e = 0; e < n_edges; ++e)
    for (int side = 0; side < 2; ++side) {
      const Side& sd = sides[2 * e + side];
      for (size_t k = 0; k < P; ++k) {
        if (sd.base[k] == 0.0f) continue;
        auto* cost = new ceres::AutoDiffCostFunction<PixelResidual, 3, 7, 6, 1, 1>(new PixelResidual{
            sd.pts + 3 * k, static_cast<double>(k % W) - 0.5 * W, static_cast<double>(k / W) - 0.5 * H,
            &sd.beta[k], &params.pair_rotation[e], &params.view_rotation[sd.view]});
        ceres_problem.AddResidualBlock(cost, nullptr, params.pair[e].data(), params.view[sd.view].data(),
                                       &params.log_focal[sd.view], &state->depth[sd.view][k]);
      }
    }
  double gauge_weight = 0;  // sqrt(lambda), set before each solve
  {
    std::vector<double*> blocks;
    for (int e = 0; e < n_edges; ++e)
      if (ceres_problem.HasParameterBlock(params.pair[e].data())) blocks.push_back(params.pair[e].data());
    ceres_problem.AddResidualBlock(new ScaleGaugePrior(static_cast<int>(blocks.size()), &gauge_weight), nullptr,
                                   blocks);
  }
  if (!options.known_focals.empty())
    for (int v = 0; v < n_views; ++v)
      if (ceres_problem.HasParameterBlock(&params.log_focal[v]))
        ceres_problem.SetParameterBlockConstant(&params.log_focal[v]);
  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::DENSE_SCHUR;
  // The depths first: eliminated by the Schur complement, as the Eigen solver
  // eliminates them per view (Ceres would find them as the largest independent
  // set too; said here so that nothing else is).
  auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
  auto order = [&](double* block, int group) {
    if (ceres_problem.HasParameterBlock(block)) ordering->AddElementToGroup(block, group);
  };
  for (int v = 0; v < n_views; ++v) {
    for (double& d : state->depth[v]) order(&d, 0);
    order(params.view[v].data(), 1);
    order(&params.log_focal[v], 1);
  }
  for (int e = 0; e < n_edges; ++e) order(params.pair[e].data(), 1);
  solver_options.linear_solver_ordering = ordering;
  solver_options.max_num_iterations = kStepsPerOuterIteration;
  solver_options.num_threads = options.threads;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;

  auto residual_passes = [&](bool reweight) {
    double loss = 0.0;
    for (int e = 0; e < n_edges; ++e)
      loss += ResidualPass(*state, e, pair_norm[e], options, H, W, reweight, &sides[2 * e]);
    return loss / n_edges;
  };

  OptimizerReport report;
  SolveSchedule schedule(options);
  int it = 0;
  for (; it < options.max_iterations; ++it) {
    const double loss = residual_passes(schedule.Reweight());
    if (!std::isfinite(loss))
      return FailedPrecondition("global alignment (ceres) diverged (non-finite loss at iteration " +
                                std::to_string(it) + ")");
    // lambda: a 1 % change of the scale product costs 5e3 times the loss.
    gauge_weight = std::sqrt(1e8 * std::max(loss, 1e-300));
    ceres::Solver::Summary summary;
    ceres::Solve(solver_options, &ceres_problem, &summary);
    if (summary.termination_type == ceres::FAILURE)
      return FailedPrecondition("global alignment (ceres): " + summary.message);
    params.To(state);
    // Gauge: product of pair scales = 1, as the Eigen solver.
    double mean_log = 0.0;
    for (const auto& p : params.pair) mean_log += p[6];
    mean_log /= n_edges;
    const double g = std::exp(mean_log);
    for (auto& p : params.pair) {
      p[6] -= mean_log;
      for (int q = 3; q < 6; ++q) p[q] /= g;
    }
    for (int v = 0; v < n_views; ++v) {
      for (int q = 3; q < 6; ++q) params.view[v][q] /= g;
      double mean_depth = 0.0;
      for (double& d : state->depth[v]) mean_depth += (d /= g);
      const double min_depth = 1e-4 * mean_depth / static_cast<double>(P);
      for (double& d : state->depth[v]) d = std::max(d, min_depth);
    }
    params.To(state);
    if (schedule.Finish(it, loss, &report)) {
      ++it;
      break;
    }
  }
  report.iterations = it;
  report.final_loss = residual_passes(options.robust);
  RETURN_IF_ERROR(FinishSolve(*state, report.final_loss, "global alignment (ceres)", &sides, weights));
  return report;
}

}  // namespace fleetcal::align
