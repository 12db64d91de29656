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
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"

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

}  // namespace fleetcal::train
