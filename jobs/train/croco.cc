#include "jobs/train/croco.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace fleetcal::train {

CompletionHeadImpl::CompletionHeadImpl(int dec_embed_dim, int patch_size) {
  proj_ = register_module("proj", torch::nn::Linear(dec_embed_dim, patch_size * patch_size * 3));
}

torch::Tensor CompletionHeadImpl::forward(const torch::Tensor& tokens) { return proj_->forward(tokens); }

torch::Tensor Patchify(const torch::Tensor& images, int patch_size) {
  const int64_t b = images.size(0), c = images.size(1);
  const int64_t h = images.size(2) / patch_size, w = images.size(3) / patch_size;
  return images.reshape({b, c, h, patch_size, w, patch_size})
      .permute({0, 2, 4, 3, 5, 1})
      .reshape({b, h * w, patch_size * patch_size * c});
}

torch::Tensor SampleVisiblePatches(int64_t batch, int64_t patches, double mask_ratio, std::mt19937_64& rng) {
  const int64_t visible =
      std::clamp<int64_t>(static_cast<int64_t>(std::lround(static_cast<double>(patches) * (1 - mask_ratio))), 1,
                          patches);
  std::vector<int64_t> all(static_cast<size_t>(patches)), chosen;
  chosen.reserve(static_cast<size_t>(batch * visible));
  for (int64_t s = 0; s < batch; ++s) {
    std::iota(all.begin(), all.end(), 0);
    // A partial Fisher-Yates shuffle from raw engine output: the same masks on
    // every platform for the same seed.
    for (int64_t k = 0; k < visible; ++k) {
      const int64_t pick = k + static_cast<int64_t>(rng() % static_cast<uint64_t>(patches - k));
      std::swap(all[static_cast<size_t>(k)], all[static_cast<size_t>(pick)]);
    }
    std::sort(all.begin(), all.begin() + visible);
    chosen.insert(chosen.end(), all.begin(), all.begin() + visible);
  }
  return torch::tensor(chosen, torch::kLong).view({batch, visible});
}

torch::Tensor CompletionLoss(model::Dust3rImpl& net, CompletionHeadImpl& head, const torch::Tensor& img1,
                             const torch::Tensor& img2, const torch::Tensor& visible1) {
  const int patch = net.config().patch_size;
  auto index = visible1.to(img1.device());
  auto predicted = head.forward(net.CompleteView1(img1, img2, index));  // [B, N, p*p*3]
  auto target = Patchify(img1, patch);
  auto mean = target.mean(-1, /*keepdim=*/true);
  auto var = target.var(-1, /*unbiased=*/true, /*keepdim=*/true);
  target = (target - mean) / (var + 1e-6).sqrt();
  auto masked = torch::ones({target.size(0), target.size(1)}, target.options());
  masked.scatter_(1, index, 0.0);
  auto per_patch = (predicted - target).pow(2).mean(-1);  // [B, N]
  return (per_patch * masked).sum() / masked.sum().clamp_min(1.0);
}

StatusOr<double> CompletionStep(model::Dust3rImpl& net, CompletionHeadImpl& head, torch::optim::Optimizer& optimizer,
                                const torch::Tensor& img1, const torch::Tensor& img2, const torch::Tensor& visible1,
                                const std::vector<torch::Tensor>& params, double grad_clip) {
  return GuardTorchStep<double>("completion step", [&]() -> StatusOr<double> {
    net.train();
    head.train();
    optimizer.zero_grad();
    return BackwardAndStep(optimizer, CompletionLoss(net, head, img1, img2, visible1), params, grad_clip,
                           "completion training");
  });
}

StatusOr<JointLoss> JointStep(model::Dust3rImpl& net, CompletionHeadImpl& head, torch::optim::Optimizer& optimizer,
                              const torch::Tensor& img1, const torch::Tensor& img2, const PairTargets& target,
                              const torch::Tensor& visible1, const JointOptions& options,
                              const std::vector<torch::Tensor>& params) {
  return GuardTorchStep<JointLoss>("3d+croco step", [&]() -> StatusOr<JointLoss> {
    net.train();
    head.train();
    optimizer.zero_grad();
    LossValue regression = ConfidenceAwareLoss(net.forward(img1, img2), target, options.loss);
    torch::Tensor completion = CompletionLoss(net, head, img1, img2, visible1);
    JointLoss value;
    value.regression = regression.total.item<double>();  // 0 without a labelled pixel
    value.completion = completion.item<double>();
    ASSIGN_OR_RETURN(value.total,
                     BackwardAndStep(optimizer, regression.total + options.completion_weight * completion, params,
                                     options.grad_clip, "3d+croco training"));
    return value;
  });
}

}  // namespace fleetcal::train
