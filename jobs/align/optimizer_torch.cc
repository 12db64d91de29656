// The block IRLS solver of optimizer.cc expressed as batched libtorch tensor
// operations, so that it runs on the GPU when the job's device is CUDA (the
// pair predictions then never leave the device). Same algorithm, same
// conventions, float64; optimizer_test checks it against the Eigen solver.
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include "jobs/align/optimizer.h"

namespace fleetcal::align {
namespace {

namespace F = torch::indexing;

// [..., 3] -> [..., 3, 3] skew-symmetric matrices.
torch::Tensor SkewBatch(const torch::Tensor& v) {
  auto x = v.select(-1, 0), y = v.select(-1, 1), z = v.select(-1, 2);
  auto o = torch::zeros_like(x);
  return torch::stack({torch::stack({o, -z, y}, -1), torch::stack({z, o, -x}, -1),
                       torch::stack({-y, x, o}, -1)},
                      -2);
}

// Rodrigues for [N, 3] axis-angle vectors.
torch::Tensor ExpSO3Batch(const torch::Tensor& w) {
  auto theta = w.pow(2).sum(-1, true).sqrt().clamp_min(1e-12);  // [N, 1]
  auto K = SkewBatch(w / theta);
  auto th = theta.unsqueeze(-1);  // [N, 1, 1]
  auto I = torch::eye(3, w.options()).expand_as(K);
  return I + torch::sin(th) * K + (1 - torch::cos(th)) * K.matmul(K);
}

torch::Tensor ToTensor(const Eigen::Matrix3d& m, const torch::TensorOptions& o) {
  auto t = torch::empty({3, 3}, torch::kFloat64);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) t[r][c] = m(r, c);
  return t.to(o.device());
}

}  // namespace

bool TorchCudaAvailable() { return torch::cuda::is_available(); }

StatusOr<OptimizerReport> OptimizeAlignmentTorch(const AlignProblem& problem, const AlignOptions& options,
                                                 AlignmentState* state, std::vector<PairWeights>* weights) {
  try {
    torch::NoGradGuard no_grad;
    torch::set_num_threads(options.threads);
    const torch::Device device(options.device);
    if (device.is_cuda() && !torch::cuda::is_available())
      return FailedPrecondition("global alignment: device " + options.device +
                                " requested but this build or host has no CUDA; use --device cpu");
    const auto f64 = torch::TensorOptions().dtype(torch::kFloat64).device(device);
    const int64_t N = problem.num_views, E = static_cast<int64_t>(problem.edges.size());
    const int64_t H = problem.height, W = problem.width, P = H * W;

    // Problem tensors, built on the host then moved once.
    auto X_h = torch::empty({E, 2, P, 3}, torch::kFloat32);
    auto base_h = torch::empty({E, 2, P}, torch::kFloat32);
    auto view_h = torch::empty({E, 2}, torch::kInt64);
    for (int64_t e = 0; e < E; ++e) {
      const auto& ed = problem.edges[e];
      std::memcpy(X_h[e][0].data_ptr<float>(), ed.pts_i.data(), sizeof(float) * 3 * P);
      std::memcpy(X_h[e][1].data_ptr<float>(), ed.pts_j.data(), sizeof(float) * 3 * P);
      float* b0 = base_h[e][0].data_ptr<float>();
      float* b1 = base_h[e][1].data_ptr<float>();
      for (int64_t k = 0; k < P; ++k) {
        b0[k] = BaseWeight(ed.conf_i[k], options);
        b1[k] = BaseWeight(ed.conf_j[k], options);
      }
      view_h[e][0] = ed.i;
      view_h[e][1] = ed.j;
    }
    const auto X = X_h.to(f64);                       // [E, 2, P, 3] pair frame
    const auto base = base_h.to(f64);                 // [E, 2, P] C of Eq. 9
    const auto view_of = view_h.to(device);           // [E, 2]
    const auto view_flat = view_of.reshape({-1});     // [2E]
    const auto pair_norm = X.pow(2).sum(-1).sqrt().mean({1, 2});  // [E] z_e of Eq. 12
    auto grid_v = torch::arange(H, f64).unsqueeze(1).expand({H, W}).reshape({P}) - 0.5 * H;
    auto grid_u = torch::arange(W, f64).unsqueeze(0).expand({H, W}).reshape({P}) - 0.5 * W;

    // State tensors.
    auto R = torch::empty({N, 3, 3}, f64), t = torch::empty({N, 3}, torch::kFloat64);
    const bool focal_fixed = !options.known_focals.empty();
    auto focal = torch::empty({N}, torch::kFloat64), D_h = torch::empty({N, P}, torch::kFloat64);
    for (int64_t v = 0; v < N; ++v) {
      R[v] = ToTensor(state->world_from_cam[v].rotation, f64);
      for (int q = 0; q < 3; ++q) t[v][q] = state->world_from_cam[v].translation(q);
      focal[v] = state->focal[v];
      std::memcpy(D_h[v].data_ptr<double>(), state->depth[v].data(), sizeof(double) * P);
    }
    t = t.to(device);
    focal = focal.to(device);
    auto D = D_h.to(device);
    auto Re = torch::empty({E, 3, 3}, f64), te = torch::empty({E, 3}, torch::kFloat64),
         se = torch::empty({E}, torch::kFloat64);
    for (int64_t e = 0; e < E; ++e) {
      Re[e] = ToTensor(state->world_from_pair[e].rotation, f64);
      for (int q = 0; q < 3; ++q) te[e][q] = state->world_from_pair[e].translation(q);
      se[e] = state->world_from_pair[e].scale;
    }
    te = te.to(device);
    se = se.to(device);
    auto w = base.clone();
    auto beta = torch::zeros_like(base);

    auto rays = [&](const torch::Tensor& f) {  // [N, P, 3] for focal f [N]
      auto fi = f.unsqueeze(1);
      return torch::stack({grid_u.unsqueeze(0) / fi, grid_v.unsqueeze(0) / fi,
                           torch::ones({N, P}, f64)},
                          -1);
    };
    auto aligned = [&]() {  // sigma T X for every prediction: [E, 2, P, 3]
      return se.reshape({E, 1, 1, 1}) * torch::einsum("eij,espj->espi", {Re, X}) + te.reshape({E, 1, 1, 3});
    };
    // Residual pass: loss, optional Eq. 9, IRLS weights, pair Umeyama.
    auto residual_pass = [&](bool reweight, bool solve_pairs) {
      auto chi = D.unsqueeze(-1) * torch::einsum("nij,npj->npi", {R, rays(focal)}) + t.unsqueeze(1);
      auto chi_s = chi.index({view_flat}).reshape({E, 2, P, 3});
      auto n = (chi_s - aligned()).pow(2).sum(-1).sqrt();  // [E, 2, P]
      auto zeta = (se * pair_norm).reshape({E, 1, 1});
      if (reweight) {
        auto q = 1.0 + n / (options.mu * zeta);
        w = base / (q * q);  // Eq. 9
      }
      auto loss = ((w * n).sum({1, 2}) / static_cast<double>(P)).mean().item<double>();
      beta = w / torch::maximum(n, 1e-2 * zeta);  // IRLS for the L1 distance
      if (solve_pairs) {
        auto sw = beta.sum({1, 2});  // [E]
        auto swc = sw.clamp_min(1e-300).reshape({E, 1});
        auto mean_x = torch::einsum("esp,espk->ek", {beta, X}) / swc;
        auto mean_d = torch::einsum("esp,espk->ek", {beta, chi_s}) / swc;
        auto cov = torch::einsum("esp,espi,espj->eij", {beta, chi_s, X}) / swc.reshape({E, 1, 1}) -
                   mean_d.unsqueeze(2) * mean_x.unsqueeze(1);
        auto var = (beta * X.pow(2).sum(-1)).sum({1, 2}) / swc.reshape({E}) - mean_x.pow(2).sum(-1);
        auto svd = torch::linalg::svd(cov, /*full_matrices=*/true, /*driver=*/c10::nullopt);
        auto U = std::get<0>(svd), S = std::get<1>(svd), Vh = std::get<2>(svd);
        auto sign = torch::sign(torch::linalg::det(U) * torch::linalg::det(Vh));
        auto dvec = torch::stack({torch::ones_like(sign), torch::ones_like(sign), sign}, -1);  // [E, 3]
        auto Rn = U.matmul(torch::diag_embed(dvec)).matmul(Vh);
        auto sn = (S * dvec).sum(-1) / var.clamp_min(1e-300);
        auto tn = mean_d - sn.unsqueeze(1) * torch::einsum("eij,ej->ei", {Rn, mean_x});
        auto ok = (sw > 0) & (var > 0) & (sn > 0) & torch::isfinite(sn);
        Re = torch::where(ok.reshape({E, 1, 1}), Rn, Re);
        se = torch::where(ok, sn, se);
        te = torch::where(ok.reshape({E, 1}), tn, te);
      }
      return loss;
    };

    OptimizerReport report;
    SolveSchedule schedule(options);
    int it = 0;
    const auto eye3 = torch::eye(3, f64);
    for (; it < options.max_iterations; ++it) {
      const bool reweight = schedule.Reweight();
      const double loss = residual_pass(reweight, /*solve_pairs=*/true);
      if (!std::isfinite(loss))
        return FailedPrecondition("global alignment diverged (non-finite loss at iteration " +
                                  std::to_string(it) + ")");
      // Gauge: product of pair scales = 1.
      auto g = torch::exp(torch::log(se).mean());
      se = se / g;
      te = te / g;
      t = t / g;
      D = D / g;
      // Views: weighted mean targets, then one Schur-reduced Gauss-Newton step.
      auto y = aligned();
      auto tsum = torch::zeros({N, P, 3}, f64).index_add_(0, view_flat, (beta.unsqueeze(-1) * y).reshape({2 * E, P, 3}));
      auto wsum = torch::zeros({N, P}, f64).index_add_(0, view_flat, beta.reshape({2 * E, P}));
      auto has = wsum > 0;
      auto target = tsum / wsum.clamp_min(1e-300).unsqueeze(-1);
      auto a = rays(focal);
      auto c = torch::einsum("nij,npj->npi", {R, a});
      auto dc = D.unsqueeze(-1) * c;
      auto r = dc + t.unsqueeze(1) - target;
      auto a_f = torch::stack({-a.select(-1, 0), -a.select(-1, 1), torch::zeros({N, P}, f64)}, -1);
      // A known focal: its Jacobian column is zero and it is never updated.
      auto j_f = focal_fixed ? torch::zeros({N, P, 3}, f64)
                             : D.unsqueeze(-1) * torch::einsum("nij,npj->npi", {R, a_f});
      auto J = torch::cat({-SkewBatch(dc), eye3.expand({N, P, 3, 3}), j_f.unsqueeze(-1)}, -1);  // [N,P,3,7]
      auto Wp = torch::where(has, wsum, torch::zeros_like(wsum));
      auto hdd = (Wp * c.pow(2).sum(-1)).clamp_min(1e-300);
      auto hdc = Wp.unsqueeze(-1) * torch::einsum("npk,npkj->npj", {c, J});
      auto gd = Wp * (c * r).sum(-1);
      auto A = torch::einsum("np,npki,npkj->nij", {Wp, J, J}) -
               torch::einsum("np,npi,npj->nij", {1.0 / hdd, hdc, hdc});
      auto b = torch::einsum("np,npki,npk->ni", {Wp, J, r}) - torch::einsum("np,npi->ni", {gd / hdd, hdc});
      A = A + torch::diag_embed(A.diagonal(0, -2, -1) * 1e-6 + 1e-12);
      auto delta = -torch::linalg::solve(A, b.unsqueeze(-1), /*left=*/true).squeeze(-1);  // [N, 7]
      delta = torch::nan_to_num(delta, 0.0, 0.0, 0.0);
      R = ExpSO3Batch(delta.index({F::Slice(), F::Slice(0, 3)})).matmul(R);
      t = t + delta.index({F::Slice(), F::Slice(3, 6)});
      if (!focal_fixed) focal = focal * torch::exp(delta.index({F::Slice(), 6}).clamp(-0.5, 0.5));
      auto a2 = rays(focal);
      auto q = torch::einsum("nji,npj->npi", {R, target - t.unsqueeze(1)});  // R^T (target - t)
      auto min_depth = (1e-4 * D.mean(1, true)).expand({N, P});
      auto Dn = torch::maximum((a2 * q).sum(-1) / a2.pow(2).sum(-1), min_depth);
      D = torch::where(has, Dn, D);

      if (schedule.Finish(it, loss, &report)) {
        ++it;
        break;
      }
    }
    report.iterations = it;
    report.final_loss = residual_pass(options.robust, /*solve_pairs=*/false);

    // Back to the host state.
    auto Rc = R.cpu(), tc = t.cpu(), fc = focal.cpu(), Dc = D.cpu().contiguous();
    auto Rec = Re.cpu(), tec = te.cpu(), sec = se.cpu();
    auto wc = w.to(torch::kFloat32).cpu().contiguous();
    for (int64_t v = 0; v < N; ++v) {
      for (int r0 = 0; r0 < 3; ++r0) {
        for (int c0 = 0; c0 < 3; ++c0) state->world_from_cam[v].rotation(r0, c0) = Rc[v][r0][c0].item<double>();
        state->world_from_cam[v].translation(r0) = tc[v][r0].item<double>();
      }
      state->focal[v] = fc[v].item<double>();
      std::memcpy(state->depth[v].data(), Dc[v].data_ptr<double>(), sizeof(double) * P);
      bool ok = std::isfinite(state->focal[v]) && state->world_from_cam[v].ToMatrix().allFinite();
      for (double d : state->depth[v]) ok = ok && std::isfinite(d);
      if (!ok) return FailedPrecondition("global alignment produced non-finite values for view " + std::to_string(v));
    }
    weights->assign(E, PairWeights());
    for (int64_t e = 0; e < E; ++e) {
      for (int r0 = 0; r0 < 3; ++r0) {
        for (int c0 = 0; c0 < 3; ++c0) state->world_from_pair[e].rotation(r0, c0) = Rec[e][r0][c0].item<double>();
        state->world_from_pair[e].translation(r0) = tec[e][r0].item<double>();
      }
      state->world_from_pair[e].scale = sec[e].item<double>();
      const float* w0 = wc[e][0].data_ptr<float>();
      const float* w1 = wc[e][1].data_ptr<float>();
      (*weights)[e].weight_i.assign(w0, w0 + P);
      (*weights)[e].weight_j.assign(w1, w1 + P);
    }
    if (!std::isfinite(report.final_loss)) return FailedPrecondition("global alignment: non-finite final loss");
    return report;
  } catch (const c10::Error& e) {
    std::string what = e.what_without_backtrace();
    what = what.substr(0, what.find('\n'));  // the first line names the problem
    return Internal("global alignment on " + options.device + " failed: " + what);
  } catch (const std::exception& e) {
    return Internal(std::string("global alignment on ") + options.device + " failed: " + e.what());
  }
}

}  // namespace fleetcal::align
