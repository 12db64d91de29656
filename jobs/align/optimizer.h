// Global optimization of Eq. 6 (plain) and of the joint objective Eq. 7 with
// the closed-form weight update Eq. 9 (robust), on the CPU.
//
// Why not Adam: the paper and the official code run 300 Adam steps on all
// parameters at once (11 s on one CPU thread for 10 views at 64x48). The
// objective has structure a second-order method uses instead:
//  - Eq. 6 is a weighted L1 (not squared) distance; iteratively re-weighted
//    least squares turns it into weighted least squares with weights
//    beta = w / max(|e|, 0.01 sigma_e z_e) (the same majorize-minimize step
//    that Eq. 9 is for w; the floor keeps noise-free pixels from pinning a block).
//  - Given the global point maps, every pair similarity sigma T is an
//    independent weighted Umeyama problem: solved exactly, in closed form.
//  - Given the pair similarities, the targets of view v's pixel p from all
//    edges collapse to their weighted mean (a least-squares identity), and the
//    view's pose, focal and depths are a 7-parameter Gauss-Newton problem with
//    the per-pixel depths eliminated by the Schur complement (each depth is a
//    1x1 block, as points in bundle adjustment).
// One outer iteration = IRLS weights + all pair similarities + all views; the
// objective decreases monotonically and converges in tens of iterations.
// Robust schedule: plain iterations until converged (or robust_warmup
// iterations), then Eq. 9 every reweight_period iterations until converged,
// then a last Eq. 9 update from the final residuals: those are the calibrated
// weights. Re-weighting around the converged plain solution rather than the
// initialization keeps the initial misalignment from being taken for outliers.
//
// Scale conventions (made explicit because the input can be metric):
//  - gauge: the product of pair scales is 1 (Sec. 2.3), enforced after every
//    pair step by dividing the whole world by their geometric mean.
//  - Eq. 9 residuals are relative: |e| / (sigma_e z_e) with z_e the mean
//    distance of the pair's predicted points to its origin (Eq. 12), i.e. the
//    residual as DUSt3R's normalized outputs would see it; mu = 0.04 means 4 %
//    (align.h explains the default).
//  - C in Eq. 9 is the aligner's transformed confidence (log C_raw by default,
//    official conf_trf), the same C the plain aligner weights by, so the
//    exclusion threshold 0.5 and the cutoff 1.5 apply on the log scale.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "jobs/align/align.h"
#include "jobs/align/init.h"

namespace fleetcal::align {

struct OptimizerReport {
  int iterations = 0;
  bool converged = false;
  double final_loss = 0.0;  // official normalization, final weights
  int robust_start_iteration = -1;
};

// The outer-iteration schedule both solvers share: plain iterations until the
// loss settles (or robust_warmup_iterations pass), then, when robust, Eq. 9
// re-weighting every reweight_period-th iteration until it settles again.
class SolveSchedule {
 public:
  explicit SolveSchedule(const AlignOptions& options) : options_(options) {}
  // Whether this iteration replaces the weights by Eq. 9.
  bool Reweight() const { return robust_phase_ && phase_iterations_ % options_.reweight_period == 0; }
  // Records iteration `it`'s loss; true once the solve has converged.
  bool Finish(int it, double loss, OptimizerReport* report) {
    ++phase_iterations_;
    const bool small_change = prev_loss_ > 0.0 && std::abs(prev_loss_ - loss) <= options_.tolerance * loss;
    prev_loss_ = loss;
    const bool phase_done = (small_change && phase_iterations_ >= 2) ||
                            (options_.robust && !robust_phase_ &&
                             phase_iterations_ >= options_.robust_warmup_iterations);
    if (!phase_done) return false;
    if (options_.robust && !robust_phase_) {
      robust_phase_ = true;
      report->robust_start_iteration = it + 1;
      phase_iterations_ = 0;
      prev_loss_ = -1.0;
      return false;
    }
    if (small_change) report->converged = true;
    return small_change;
  }

 private:
  const AlignOptions& options_;
  bool robust_phase_ = false;
  int phase_iterations_ = 0;
  double prev_loss_ = -1.0;
};

// Per edge, the final weights w of both views ([H, W] each).
struct PairWeights {
  std::vector<float> weight_i;
  std::vector<float> weight_j;
};

// C of Eq. 9: the scaled confidence, 0 where below the exclusion threshold.
inline float BaseWeight(float raw, const AlignOptions& options) {
  const double c = ScaleConfidence(raw, options.conf_transform);
  return c < options.exclusion_threshold ? 0.0f : static_cast<float>(c);
}

// Refines `state` in place. REQUIRES: problem validated, options checked.
StatusOr<OptimizerReport> OptimizeAlignment(const AlignProblem& problem, const AlignOptions& options,
                                            AlignmentState* state, std::vector<PairWeights>* weights);
// The same algorithm as batched libtorch operations on options.device
// (optimizer_torch.cc): what a CUDA job runs. float64 throughout.
StatusOr<OptimizerReport> OptimizeAlignmentTorch(const AlignProblem& problem, const AlignOptions& options,
                                                 AlignmentState* state, std::vector<PairWeights>* weights);
// Whether this build's libtorch sees a CUDA device.
bool TorchCudaAvailable();

}  // namespace fleetcal::align
