#include "jobs/align/optimizer.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <string>
#include <thread>

#include "jobs/align/solver_sides.h"

namespace fleetcal::align {
namespace {

// Runs f(0..n-1) on up to `threads` threads; each index is one independent
// block (a pair or a view), so results do not depend on the thread count.
template <typename F>
void ParallelFor(int n, int threads, F&& f) {
  if (threads <= 1 || n <= 1) {
    for (int k = 0; k < n; ++k) f(k);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  const int t = std::min(threads, n);
  for (int w = 0; w < t; ++w)
    pool.emplace_back([&] {
      for (int k = next++; k < n; k = next++) f(k);
    });
  for (auto& th : pool) th.join();
}

using Vec7 = Eigen::Matrix<double, 7, 1>;
using Mat7 = Eigen::Matrix<double, 7, 7>;

// One view's pose, focal and depths given per-pixel targets (weighted mean of
// all pairs' aligned predictions) and their total weights: Gauss-Newton on
// (rotation, centre, log focal) with the depths eliminated (Schur), then the
// depths in closed form (the point on the ray nearest the target). A known
// focal (`focal_fixed`) drops out of the step: its Jacobian column is zero, so
// the pose is solved on its own and the focal stays exactly as given.
void SolveView(const std::vector<double>& target, const std::vector<double>& wsum, int H, int W,
               int gn_iterations, bool focal_fixed, Rigid3d* T, double* focal, std::vector<double>* depth) {
  const size_t P = static_cast<size_t>(H) * W;
  for (int it = 0; it < gn_iterations; ++it) {
    Mat7 A = Mat7::Zero();
    Vec7 b = Vec7::Zero();
    const Eigen::Matrix3d& R = T->rotation;
    const double f = *focal;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const size_t k = static_cast<size_t>(y) * W + x;
        const double wk = wsum[k];
        if (!(wk > 0.0)) continue;
        const Eigen::Vector3d a((x - 0.5 * W) / f, (y - 0.5 * H) / f, 1.0);
        const Eigen::Vector3d c = R * a;
        const double d = (*depth)[k];
        const Eigen::Vector3d r = d * c + T->translation -
                                  Eigen::Vector3d(target[3 * k], target[3 * k + 1], target[3 * k + 2]);
        Eigen::Matrix<double, 3, 7> J;
        J.leftCols<3>() = -Skew(d * c);  // left rotation increment about the centre
        J.middleCols<3>(3).setIdentity();
        J.col(6) = focal_fixed ? Eigen::Vector3d::Zero()
                               : Eigen::Vector3d(d * (R * Eigen::Vector3d(-a.x(), -a.y(), 0.0)));  // f <- f exp(dphi)
        const double hdd = wk * c.squaredNorm();
        const Eigen::Matrix<double, 1, 7> hdc = wk * c.transpose() * J;
        const double gd = wk * c.dot(r);
        A.noalias() += wk * J.transpose() * J - hdc.transpose() * hdc / hdd;
        b.noalias() += wk * J.transpose() * r - hdc.transpose() * (gd / hdd);
      }
    // Light Levenberg damping keeps the step bounded if a view sees little.
    for (int q = 0; q < 7; ++q) A(q, q) = A(q, q) * (1.0 + 1e-6) + 1e-12;
    const Vec7 delta = -A.ldlt().solve(b);
    if (!delta.allFinite()) break;
    T->rotation = ExpSO3(delta.head<3>()) * T->rotation;
    T->translation += delta.segment<3>(3);
    if (!focal_fixed) *focal *= std::exp(std::clamp(delta(6), -0.5, 0.5));
    // Depths in closed form for the new pose and focal.
    double mean_depth = 0.0;
    for (double d : *depth) mean_depth += d;
    const double min_depth = 1e-4 * mean_depth / static_cast<double>(P);
    const Eigen::Matrix3d Rt = T->rotation.transpose();
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const size_t k = static_cast<size_t>(y) * W + x;
        if (!(wsum[k] > 0.0)) continue;
        const Eigen::Vector3d a((x - 0.5 * W) / *focal, (y - 0.5 * H) / *focal, 1.0);
        const Eigen::Vector3d q =
            Rt * (Eigen::Vector3d(target[3 * k], target[3 * k + 1], target[3 * k + 2]) - T->translation);
        (*depth)[k] = std::max(a.dot(q) / a.squaredNorm(), min_depth);
      }
  }
}

// The Eigen solver's working state over one problem: each view's world
// points, each edge's loss and Umeyama moments, the sides' weights. Each
// method is one stage of an outer iteration; OptimizeAlignment runs them.
class EigenSolve {
 public:
  EigenSolve(const AlignProblem& problem, const AlignOptions& options, AlignmentState* state)
      : options_(options),
        state_(state),
        n_views_(problem.num_views),
        n_edges_(static_cast<int>(problem.edges.size())),
        H_(problem.height),
        W_(problem.width),
        P_(static_cast<size_t>(H_) * W_),
        view_sides_(n_views_),
        chi_(n_views_, std::vector<double>(3 * P_)),
        edge_loss_(n_edges_),
        moments_(n_edges_) {
    MakeSides(problem, options, &sides_, &pair_norm_);
    for (int si = 0; si < 2 * n_edges_; ++si) view_sides_[sides_[si].view].push_back(si);
  }

  // Every view's world points (chi) from its pose, focal and depths.
  void ComputeWorldPoints() { ParallelFor(n_views_, options_.threads, [&](int v) { ComputeWorldPoints(v); }); }

  // Each edge's residual pass and, with `solve_pairs`, its pair pose from
  // the pass's moments (Umeyama).
  void PassEdges(bool reweight, bool solve_pairs) {
    ParallelFor(n_edges_, options_.threads, [&](int e) {
      ResidualPass(e, reweight);
      if (!solve_pairs) return;
      auto sim = SolveSim3FromMoments(moments_[e]);
      if (sim.ok()) state_->world_from_pair[e] = *sim;  // else: no weight left, keep
    });
  }

  // Eq. 6's loss of the last residual pass, per edge on average.
  double Loss() const {
    double loss = 0.0;
    for (double l : edge_loss_) loss += l;
    return loss / n_edges_;
  }

  // Gauge: product of pair scales = 1.
  void FixGauge() {
    double mean_log = 0.0;
    for (const auto& S : state_->world_from_pair) mean_log += std::log(S.scale);
    const double g = std::exp(mean_log / n_edges_);
    for (auto& S : state_->world_from_pair) {
      S.scale /= g;
      S.translation /= g;
    }
    for (int v = 0; v < n_views_; ++v) {
      state_->world_from_cam[v].translation /= g;
      for (double& d : state_->depth[v]) d /= g;
    }
  }

  // Every view's pose, focal and depths toward its pairs' aligned points.
  void SolveViews() {
    ParallelFor(n_views_, options_.threads, [&](int v) {
      std::vector<double> target, wsum;
      ViewTargets(v, &target, &wsum);
      SolveView(target, wsum, H_, W_, /*gn_iterations=*/1, !options_.known_focals.empty(),
                &state_->world_from_cam[v], &state_->focal[v], &state_->depth[v]);
    });
  }

  std::vector<Side>* sides() { return &sides_; }

 private:
  void ComputeWorldPoints(int v) {
    const Rigid3d& T = state_->world_from_cam[v];
    for (int y = 0; y < H_; ++y)
      for (int x = 0; x < W_; ++x) {
        const size_t k = static_cast<size_t>(y) * W_ + x;
        const Eigen::Vector3d p = T * BackProject(x, y, state_->depth[v][k], state_->focal[v], W_, H_);
        chi_[v][3 * k] = p.x();
        chi_[v][3 * k + 1] = p.y();
        chi_[v][3 * k + 2] = p.z();
      }
  }

  // Residual pass over one edge: loss with the current weights, optional Eq. 9
  // update, IRLS weights, and the moments of the pair's Umeyama problem.
  void ResidualPass(int e, bool reweight) {
    const Sim3d& S = state_->world_from_pair[e];
    const double zeta = S.scale * pair_norm_[e];  // the pair's size in world units
    const double eps = 1e-2 * zeta;
    const double inv_mu = 1.0 / (options_.mu * zeta);
    const Eigen::Matrix3d M = S.scale * S.rotation;
    const double m00 = M(0, 0), m01 = M(0, 1), m02 = M(0, 2), m10 = M(1, 0), m11 = M(1, 1),
                 m12 = M(1, 2), m20 = M(2, 0), m21 = M(2, 1), m22 = M(2, 2);
    const double t0 = S.translation.x(), t1 = S.translation.y(), t2 = S.translation.z();
    const size_t P = P_;
    // Moments of the pair's Umeyama problem, in registers (hot loop).
    double sw = 0, sx0 = 0, sx1 = 0, sx2 = 0, sd0 = 0, sd1 = 0, sd2 = 0, sxx = 0;
    double c00 = 0, c01 = 0, c02 = 0, c10 = 0, c11 = 0, c12 = 0, c20 = 0, c21 = 0, c22 = 0;
    double loss = 0.0;
    for (int s = 0; s < 2; ++s) {
      Side& sd = sides_[2 * e + s];
      const double* c = chi_[sd.view].data();
      const float* X = sd.pts;
      float* w = sd.w.data();
      float* beta_out = sd.beta.data();
      const float* base = sd.base.data();
      double side_loss = 0.0;
      // Branch-free so that it vectorizes: an excluded pixel has w = 0, hence
      // beta = 0, and adds nothing to the loss or the moments.
      if (reweight) {
#pragma omp simd
        for (size_t k = 0; k < P; ++k) {
          const double x0 = X[3 * k], x1 = X[3 * k + 1], x2 = X[3 * k + 2];
          const double r0 = c[3 * k] - (m00 * x0 + m01 * x1 + m02 * x2 + t0);
          const double r1 = c[3 * k + 1] - (m10 * x0 + m11 * x1 + m12 * x2 + t1);
          const double r2 = c[3 * k + 2] - (m20 * x0 + m21 * x1 + m22 * x2 + t2);
          // Eq. 9: w = C / (1 + |e| / mu)^2, residual relative to the pair scale.
          const double q = 1.0 + std::sqrt(r0 * r0 + r1 * r1 + r2 * r2) * inv_mu;
          w[k] = static_cast<float>(base[k] / (q * q));
        }
      }
#pragma omp simd reduction(+ : side_loss, sw, sx0, sx1, sx2, sd0, sd1, sd2, sxx, c00, c01, c02, c10, c11, c12, c20, c21, c22)
      for (size_t k = 0; k < P; ++k) {
        const double x0 = X[3 * k], x1 = X[3 * k + 1], x2 = X[3 * k + 2];
        const double d0 = c[3 * k], d1 = c[3 * k + 1], d2 = c[3 * k + 2];
        const double r0 = d0 - (m00 * x0 + m01 * x1 + m02 * x2 + t0);
        const double r1 = d1 - (m10 * x0 + m11 * x1 + m12 * x2 + t1);
        const double r2 = d2 - (m20 * x0 + m21 * x1 + m22 * x2 + t2);
        const double n = std::sqrt(r0 * r0 + r1 * r1 + r2 * r2);
        const double wk = w[k];
        side_loss += wk * n;
        const double b = wk / std::max(n, eps);  // IRLS for the L1 distance
        beta_out[k] = static_cast<float>(b);
        sw += b;
        sx0 += b * x0;
        sx1 += b * x1;
        sx2 += b * x2;
        sd0 += b * d0;
        sd1 += b * d1;
        sd2 += b * d2;
        sxx += b * (x0 * x0 + x1 * x1 + x2 * x2);
        const double bd0 = b * d0, bd1 = b * d1, bd2 = b * d2;
        c00 += bd0 * x0;
        c01 += bd0 * x1;
        c02 += bd0 * x2;
        c10 += bd1 * x0;
        c11 += bd1 * x1;
        c12 += bd1 * x2;
        c20 += bd2 * x0;
        c21 += bd2 * x1;
        c22 += bd2 * x2;
      }
      loss += side_loss / static_cast<double>(P);
    }
    CorrespondenceMoments& m = moments_[e];
    m = CorrespondenceMoments();
    m.sum_w = sw;
    m.sum_src = Eigen::Vector3d(sx0, sx1, sx2);
    m.sum_dst = Eigen::Vector3d(sd0, sd1, sd2);
    m.sum_dst_src << c00, c01, c02, c10, c11, c12, c20, c21, c22;
    m.sum_src_sq = sxx;
    edge_loss_[e] = loss;
  }

  // View v's per-pixel targets: the IRLS-weighted mean of its sides' points
  // in the world, and their total weights.
  void ViewTargets(int v, std::vector<double>* target_out, std::vector<double>* wsum_out) const {
    const size_t P = P_;
    std::vector<double>& target = *target_out;
    std::vector<double>& wsum = *wsum_out;
    target.assign(3 * P, 0.0);
    wsum.assign(P, 0.0);
    for (int si : view_sides_[v]) {
      const Side& sd = sides_[si];
      const Sim3d& S = state_->world_from_pair[sd.edge];
      const Eigen::Matrix3d M = S.scale * S.rotation;
      const double m00 = M(0, 0), m01 = M(0, 1), m02 = M(0, 2), m10 = M(1, 0), m11 = M(1, 1),
                   m12 = M(1, 2), m20 = M(2, 0), m21 = M(2, 1), m22 = M(2, 2);
      const double t0 = S.translation.x(), t1 = S.translation.y(), t2 = S.translation.z();
      const float* X = sd.pts;
      const float* beta = sd.beta.data();
      double* tg = target.data();
      double* ws = wsum.data();
#pragma omp simd
      for (size_t k = 0; k < P; ++k) {
        const double b = beta[k];
        const double x0 = X[3 * k], x1 = X[3 * k + 1], x2 = X[3 * k + 2];
        tg[3 * k] += b * (m00 * x0 + m01 * x1 + m02 * x2 + t0);
        tg[3 * k + 1] += b * (m10 * x0 + m11 * x1 + m12 * x2 + t1);
        tg[3 * k + 2] += b * (m20 * x0 + m21 * x1 + m22 * x2 + t2);
        ws[k] += b;
      }
    }
    for (size_t k = 0; k < P; ++k)
      if (wsum[k] > 0.0)
        for (int q = 0; q < 3; ++q) target[3 * k + q] /= wsum[k];
  }

  const AlignOptions& options_;
  AlignmentState* state_;
  const int n_views_, n_edges_, H_, W_;
  const size_t P_;
  std::vector<Side> sides_;
  std::vector<double> pair_norm_;  // z_e of Eq. 12, pair frame
  std::vector<std::vector<int>> view_sides_;
  std::vector<std::vector<double>> chi_;  // per view [P, 3] world points
  std::vector<double> edge_loss_;
  std::vector<CorrespondenceMoments> moments_;
};

}  // namespace

StatusOr<OptimizerReport> OptimizeAlignment(const AlignProblem& problem, const AlignOptions& options,
                                            AlignmentState* state, std::vector<PairWeights>* weights) {
  EigenSolve solve(problem, options, state);
  OptimizerReport report;
  SolveSchedule schedule(options);
  int it = 0;
  for (; it < options.max_iterations; ++it) {
    solve.ComputeWorldPoints();
    solve.PassEdges(schedule.Reweight(), /*solve_pairs=*/true);
    const double loss = solve.Loss();
    if (!std::isfinite(loss))
      return FailedPrecondition("global alignment diverged (non-finite loss at iteration " +
                                std::to_string(it) + ")");
    solve.FixGauge();
    solve.SolveViews();
    if (schedule.Finish(it, loss, &report)) {
      ++it;
      break;
    }
  }
  report.iterations = it;

  // Final weights from the final residuals, and the loss they give.
  solve.ComputeWorldPoints();
  solve.PassEdges(options.robust, /*solve_pairs=*/false);
  report.final_loss = solve.Loss();
  RETURN_IF_ERROR(FinishSolve(*state, report.final_loss, "global alignment", solve.sides(), weights));
  return report;
}

}  // namespace fleetcal::align
