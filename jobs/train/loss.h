// DUSt3R's confidence-aware regression loss (paper App. A.1, Eq. 11-13; the
// official ConfLoss(Regr3D(L21, norm_mode='avg_dis'))), over validity masks so
// that sparse pseudo-labels train only where they exist.
#pragma once

#include <torch/torch.h>

#include "jobs/model/dust3r.h"

namespace fleetcal::train {

// Targets of one batch of pairs, all in view 1's camera frame.
struct PairTargets {
  torch::Tensor pts1;   // [B, H, W, 3] view 1's points
  torch::Tensor pts2;   // [B, H, W, 3] view 2's points in view 1's frame
  torch::Tensor mask1;  // [B, H, W] bool: pixels with a label
  torch::Tensor mask2;  // [B, H, W] bool
};

struct ConfLossOptions {
  double alpha = 0.2;  // Eq. 13's regulariser weight (DUSt3R's default)
};

struct LossValue {
  torch::Tensor total;  // scalar, differentiable
  double view1 = 0;     // the mean confidence-weighted term of each view
  double view2 = 0;
  int64_t valid1 = 0;   // labelled pixels
  int64_t valid2 = 0;
};

// Eq. 11-12: each point map is divided by its average distance to the origin
// over the valid pixels of both views (per pair, prediction and target each by
// their own); l_regr = || X / z - X_gt / z_gt ||. Eq. 13: the mean over valid
// pixels of C * l_regr - alpha * log C, for each view, summed. A view without
// valid pixels contributes 0.
LossValue ConfidenceAwareLoss(const model::Dust3rOutput& pred, const PairTargets& target,
                              const ConfLossOptions& options = {});

// Eq. 11 alone: the mean per-pixel normalised regression error (no confidence),
// for evaluation.
double RegressionError(const model::Dust3rOutput& pred, const PairTargets& target);

// Eq. 11 after Eq. 12 for each pair and view of point maps given directly
// ([B, H, W, 3] each, view 2's in view 1's frame): [B, 2], the mean over each
// view's valid pixels (0 where a view has none). A probe scores a model's
// prediction and a reference prediction (e.g. one without motion) alike.
torch::Tensor PairRegressionErrors(const torch::Tensor& pts1, const torch::Tensor& pts2,
                                   const PairTargets& target);

}  // namespace fleetcal::train
