// CroCo's cross-view completion as a pretraining objective for the base model
// (Weinzaepfel et al., 2022; the official DUSt3R starts from CroCo weights):
// most patches of view 1 are masked and rebuilt from view 2 through the
// decoder's cross-attention, which makes the decoder find a patch's match in
// the other view before any 3D loss. A model trained on the 3D loss alone can
// predict depth from one image and never learn to match; pseudo-labels from a
// consensus of its pairs are then as wrong as its predictions (docs/STUDY.md).
//
//   CompletionHead head(net->config().dec_embed_dim, net->config().patch_size);
//   torch::Tensor visible = SampleVisiblePatches(batch, patches, 0.9, rng);
//   torch::Tensor loss = CompletionLoss(*net, *head, img1, img2, visible);
//
// JointStep trains both objectives at once (`fleetcal pretrain --objective
// 3d+croco`): the 3D loss alone lets the decoder forget the partner that
// completion taught it to use (training/c3d1), so completion stays beside it.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"
#include "jobs/train/finetune.h"
#include "jobs/train/loss.h"

namespace fleetcal::train {

// Decoder tokens to the pixels of their patch (patch * patch * 3 values), as
// CroCo's prediction head. Not part of DUSt3R's state dict: the pretraining
// run keeps it beside the model's checkpoint.
class CompletionHeadImpl : public torch::nn::Module {
 public:
  CompletionHeadImpl(int dec_embed_dim, int patch_size);
  torch::Tensor forward(const torch::Tensor& tokens);  // [B, N, D] -> [B, N, p * p * 3]

 private:
  torch::nn::Linear proj_{nullptr};
};
TORCH_MODULE(CompletionHead);

// The patches of images [B, 3, H, W] as rows [B, N, p * p * 3], in the
// encoder's row-major order.
torch::Tensor Patchify(const torch::Tensor& images, int patch_size);

// For each of `batch` samples, the indices of the patches left visible, sorted
// [B, V] (long), V = round(patches * (1 - mask_ratio)), at least 1.
// REQUIRES: 0 <= mask_ratio < 1
torch::Tensor SampleVisiblePatches(int64_t batch, int64_t patches, double mask_ratio, std::mt19937_64& rng);

// Mean squared error of the rebuilt pixels over view 1's masked patches, each
// target patch normalized to zero mean and unit variance (CroCo's
// norm_pix_loss, so flat sky or road cannot dominate).
torch::Tensor CompletionLoss(model::Dust3rImpl& net, CompletionHeadImpl& head, const torch::Tensor& img1,
                             const torch::Tensor& img2, const torch::Tensor& visible1);

// One optimizer step on CompletionLoss over `params` (the model's and the
// head's), gradients clipped to `grad_clip` when positive; returns the loss.
StatusOr<double> CompletionStep(model::Dust3rImpl& net, CompletionHeadImpl& head, torch::optim::Optimizer& optimizer,
                                const torch::Tensor& img1, const torch::Tensor& img2, const torch::Tensor& visible1,
                                const std::vector<torch::Tensor>& params, double grad_clip);

// One optimizer step on DUSt3R's confidence-aware 3D loss of the whole pair
// (ConfidenceAwareLoss, as TrainStep) plus `completion_weight` times the
// completion loss of the same pair with view 1 masked to `visible1`
// (CompletionLoss, as CompletionStep), over `params` (the model's and the
// head's), gradients clipped to `grad_clip` when positive.
struct JointOptions {
  ConfLossOptions loss;
  double completion_weight = 1.0;
  double grad_clip = 0;
};
struct JointLoss {
  double total = 0;       // regression + completion_weight * completion, before the update
  double regression = 0;  // the 3D loss (0 when the batch has no labelled pixel)
  double completion = 0;
};
StatusOr<JointLoss> JointStep(model::Dust3rImpl& net, CompletionHeadImpl& head, torch::optim::Optimizer& optimizer,
                              const torch::Tensor& img1, const torch::Tensor& img2, const PairTargets& target,
                              const torch::Tensor& visible1, const JointOptions& options,
                              const std::vector<torch::Tensor>& params);

}  // namespace fleetcal::train
