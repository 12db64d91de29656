// Loss (loss.h) and fine-tuning loop (finetune.h): one translation unit to keep
// the torch compile count low.
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <unordered_set>

#include "jobs/model/lora.h"
#include "jobs/train/finetune.h"
#include "jobs/train/loss.h"

namespace fleetcal::train {
namespace {

// Eq. 11-12, normalize_pointcloud(norm_mode='avg_dis'): divides both views by
// the mean distance to the origin of their valid points (one factor per pair).
void NormalizeByAverageDistance(const torch::Tensor& pts1, const torch::Tensor& pts2,
                                const torch::Tensor& mask1, const torch::Tensor& mask2,
                                torch::Tensor* out1, torch::Tensor* out2) {
  const int64_t b = pts1.size(0);
  auto zero = torch::zeros({}, pts1.options());
  auto d1 = torch::where(mask1, pts1.norm(2, -1), zero).reshape({b, -1}).sum(1);
  auto d2 = torch::where(mask2, pts2.norm(2, -1), zero).reshape({b, -1}).sum(1);
  auto n = mask1.reshape({b, -1}).sum(1) + mask2.reshape({b, -1}).sum(1);
  auto factor = ((d1 + d2) / (n.to(pts1.scalar_type()) + 1e-8)).clamp_min(1e-8);
  *out1 = pts1 / factor.view({b, 1, 1, 1});
  *out2 = pts2 / factor.view({b, 1, 1, 1});
}

void RegressionMaps(const torch::Tensor& pts1, const torch::Tensor& pts2, const PairTargets& t,
                    torch::Tensor* l1, torch::Tensor* l2) {
  torch::Tensor p1, p2, g1, g2;
  NormalizeByAverageDistance(pts1, pts2, t.mask1, t.mask2, &p1, &p2);
  NormalizeByAverageDistance(t.pts1, t.pts2, t.mask1, t.mask2, &g1, &g2);
  *l1 = (p1 - g1).norm(2, -1);  // [B, H, W], Eq. 11
  *l2 = (p2 - g2).norm(2, -1);
}

bool SameShape(const torch::Tensor& a, const torch::Tensor& b) { return a.sizes() == b.sizes(); }

}  // namespace

LossValue ConfidenceAwareLoss(const model::Dust3rOutput& pred, const PairTargets& target,
                              const ConfLossOptions& options) {
  torch::Tensor l1, l2;
  RegressionMaps(pred.pts3d1, pred.pts3d2, target, &l1, &l2);
  LossValue v;
  auto term = [&](const torch::Tensor& l, const torch::Tensor& conf, const torch::Tensor& mask,
                  double* mean, int64_t* count) -> torch::Tensor {
    auto lv = l.masked_select(mask);
    *count = lv.numel();
    if (*count == 0) return torch::zeros({}, l.options());
    auto c = conf.masked_select(mask);
    auto t = (lv * c - options.alpha * torch::log(c)).mean();  // Eq. 13
    *mean = t.item<double>();
    return t;
  };
  auto t1 = term(l1, pred.conf1, target.mask1, &v.view1, &v.valid1);
  auto t2 = term(l2, pred.conf2, target.mask2, &v.view2, &v.valid2);
  v.total = t1 + t2;
  return v;
}

double RegressionError(const model::Dust3rOutput& pred, const PairTargets& target) {
  torch::NoGradGuard no_grad;
  torch::Tensor l1, l2;
  RegressionMaps(pred.pts3d1, pred.pts3d2, target, &l1, &l2);
  auto all = torch::cat({l1.masked_select(target.mask1), l2.masked_select(target.mask2)});
  return all.numel() ? all.mean().item<double>() : 0.0;
}

torch::Tensor PairRegressionErrors(const torch::Tensor& pts1, const torch::Tensor& pts2,
                                   const PairTargets& target) {
  torch::NoGradGuard no_grad;
  torch::Tensor l1, l2;
  RegressionMaps(pts1, pts2, target, &l1, &l2);
  const int64_t b = l1.size(0);
  auto mean = [&](const torch::Tensor& l, const torch::Tensor& mask) {
    auto m = mask.reshape({b, -1}).to(l.scalar_type());
    return (l.reshape({b, -1}) * m).sum(1) / m.sum(1).clamp_min(1);
  };
  return torch::stack({mean(l1, target.mask1), mean(l2, target.mask2)}, 1);
}

Status FinetuneOptions::Check() const {
  if (epochs <= 0) return InvalidArgument("finetune: epochs must be > 0");
  if (batch_size <= 0) return InvalidArgument("finetune: batch_size must be > 0");
  if (!(lr > 0) || lr_min < 0 || lr_min > lr) {
    return InvalidArgument("finetune: need 0 <= lr_min <= lr, lr > 0");
  }
  if (weight_decay < 0) return InvalidArgument("finetune: weight_decay must be >= 0");
  if (!(beta1 >= 0 && beta1 < 1 && beta2 >= 0 && beta2 < 1)) {
    return InvalidArgument("finetune: betas must be in [0, 1)");
  }
  if (!(loss.alpha > 0)) return InvalidArgument("finetune: loss alpha must be > 0");
  if (threads < 0) return InvalidArgument("finetune: threads must be >= 0");
  return model::ParseDevice(device).status();
}

double CosineLr(const FinetuneOptions& o, int64_t step, int64_t total) {
  if (total <= 1) return o.lr;
  const double f = static_cast<double>(step) / static_cast<double>(total - 1);
  return o.lr_min + 0.5 * (o.lr - o.lr_min) * (1.0 + std::cos(M_PI * std::min(1.0, f)));
}

std::vector<torch::Tensor> TrainableParameters(model::Dust3rImpl& model, Trainable which) {
  std::vector<torch::Tensor> out;
  if (which == Trainable::kAll) {
    out = model.UniqueParameters();
    for (auto& p : out) p.requires_grad_(true);
    return out;
  }
  for (auto& p : model.parameters()) p.requires_grad_(false);
  for (auto& kv : model::LoraParameters(model)) {
    kv.second.requires_grad_(true);
    out.push_back(kv.second);
  }
  return out;
}

std::unique_ptr<torch::optim::AdamW> MakeOptimizer(const std::vector<torch::Tensor>& params,
                                                   const FinetuneOptions& o) {
  // Weight decay on matrices only: biases and LayerNorm scales (the 1-D
  // tensors) are exempt, as in the official training (timm's
  // param_groups_weight_decay); decaying a norm's scale toward 0 fights it.
  std::vector<torch::Tensor> decayed, exempt;
  for (const auto& p : params) (p.dim() <= 1 ? exempt : decayed).push_back(p);
  auto options = [&](double wd) {
    auto ao = std::make_unique<torch::optim::AdamWOptions>(o.lr);
    ao->betas({o.beta1, o.beta2}).weight_decay(wd);
    return ao;
  };
  std::vector<torch::optim::OptimizerParamGroup> groups;
  if (!decayed.empty()) groups.emplace_back(decayed, options(o.weight_decay));
  if (!exempt.empty()) groups.emplace_back(exempt, options(0.0));
  torch::optim::AdamWOptions defaults(o.lr);
  defaults.betas({o.beta1, o.beta2}).weight_decay(o.weight_decay);
  return std::make_unique<torch::optim::AdamW>(groups, defaults);
}

void MakeBatch(const std::vector<PairSample>& samples, const std::vector<size_t>& indices,
               const torch::Device& device, torch::Tensor* img1, torch::Tensor* img2,
               PairTargets* target) {
  std::vector<torch::Tensor> i1, i2, p1, p2, m1, m2;
  for (size_t k : indices) {
    const auto& s = samples[k];
    i1.push_back(s.img1);
    i2.push_back(s.img2);
    p1.push_back(s.pts1);
    p2.push_back(s.pts2);
    m1.push_back(s.mask1);
    m2.push_back(s.mask2);
  }
  *img1 = torch::stack(i1).to(device, torch::kFloat);  // [B, 3, H, W]
  *img2 = torch::stack(i2).to(device, torch::kFloat);
  target->pts1 = torch::stack(p1).to(device, torch::kFloat);  // [B, H, W, 3]
  target->pts2 = torch::stack(p2).to(device, torch::kFloat);
  target->mask1 = torch::stack(m1).to(device, torch::kBool);  // [B, H, W]
  target->mask2 = torch::stack(m2).to(device, torch::kBool);
}

StatusOr<double> BackwardAndStep(torch::optim::Optimizer& optimizer, const torch::Tensor& loss,
                                 const std::vector<torch::Tensor>& params, double grad_clip,
                                 const std::string& what) {
  const double value = loss.item<double>();
  if (!std::isfinite(value)) {
    return Internal(what + " diverged: the loss is " + std::to_string(value) + " (lower the learning rate)");
  }
  loss.backward();
  if (grad_clip > 0) torch::nn::utils::clip_grad_norm_(params, grad_clip);
  optimizer.step();
  return value;
}

StatusOr<double> TrainStep(model::Dust3rImpl& model, torch::optim::Optimizer& optimizer,
                           const torch::Tensor& img1, const torch::Tensor& img2,
                           const PairTargets& target, const FinetuneOptions& options,
                           const std::vector<torch::Tensor>& params) {
  return GuardTorchStep<double>("training step", [&]() -> StatusOr<double> {
    model.train();
    optimizer.zero_grad();
    LossValue loss = ConfidenceAwareLoss(model.forward(img1, img2), target, options.loss);
    if (!loss.total.requires_grad()) return 0.0;  // no labelled pixel in this batch
    return BackwardAndStep(optimizer, loss.total, params, options.grad_clip, "training");
  });
}

StatusOr<FinetuneResult> Finetune(model::Dust3rImpl& model, const std::vector<PairSample>& samples,
                                  const FinetuneOptions& o, const ProgressFn& progress,
                                  const CancelFn& cancel) {
  RETURN_IF_ERROR(o.Check());
  ASSIGN_OR_RETURN(torch::Device device, model::ParseDevice(o.device));
  if (samples.empty()) return InvalidArgument("finetune: no training pairs");
  const int p = model.config().patch_size;
  for (size_t k = 0; k < samples.size(); ++k) {
    const auto& s = samples[k];
    const std::string what = "finetune: sample " + std::to_string(k);
    if (!s.img1.defined() || s.img1.dim() != 3 || s.img1.size(0) != 3 || s.img1.size(1) % p ||
        s.img1.size(2) % p || !SameShape(s.img1, s.img2)) {
      return InvalidArgument(what + ": images must be [3, H, W], H and W multiples of " +
                             std::to_string(p) + ", both views alike");
    }
    const int64_t h = s.img1.size(1), w = s.img1.size(2);
    auto pts_ok = [&](const torch::Tensor& t) {
      return t.defined() && t.dim() == 3 && t.size(0) == h && t.size(1) == w && t.size(2) == 3;
    };
    auto mask_ok = [&](const torch::Tensor& t) {
      return t.defined() && t.dim() == 2 && t.size(0) == h && t.size(1) == w;
    };
    if (!pts_ok(s.pts1) || !pts_ok(s.pts2) || !mask_ok(s.mask1) || !mask_ok(s.mask2)) {
      return InvalidArgument(what + ": labels must be [H, W, 3] points and [H, W] masks");
    }
  }
  if (o.threads > 0) torch::set_num_threads(o.threads);
  std::vector<torch::Tensor> params = TrainableParameters(model, o.trainable);
  if (params.empty()) {
    return FailedPrecondition("finetune: nothing to train (apply LoRA first, or train all)");
  }
  auto optimizer = MakeOptimizer(params, o);

  // The batches of every epoch, up front, so that the schedule knows its length.
  std::mt19937_64 rng(o.seed);
  std::vector<std::vector<std::vector<size_t>>> epochs;
  int64_t total = 0;
  for (int e = 0; e < o.epochs; ++e) {
    std::vector<size_t> order(samples.size());
    std::iota(order.begin(), order.end(), 0);
    if (o.shuffle) std::shuffle(order.begin(), order.end(), rng);
    std::vector<std::vector<size_t>> batches;
    for (size_t k : order) {
      if (batches.empty() || batches.back().size() >= static_cast<size_t>(o.batch_size) ||
          !SameShape(samples[batches.back().front()].img1, samples[k].img1)) {
        batches.emplace_back();
      }
      batches.back().push_back(k);
    }
    total += static_cast<int64_t>(batches.size());
    epochs.push_back(std::move(batches));
  }

  FinetuneResult result;
  for (int e = 0; e < o.epochs; ++e) {
    double sum = 0;
    for (const auto& batch : epochs[e]) {
      if (cancel && cancel()) return Cancelled("finetune cancelled");
      const double lr = CosineLr(o, result.steps, total);
      for (auto& group : optimizer->param_groups()) {
        static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);
      }
      torch::Tensor img1, img2;
      PairTargets target;
      MakeBatch(samples, batch, device, &img1, &img2, &target);
      ASSIGN_OR_RETURN(double loss, TrainStep(model, *optimizer, img1, img2, target, o, params));
      if (result.steps == 0) result.first_loss = loss;
      sum += loss;
      ++result.steps;
      if (progress) progress("finetune", static_cast<double>(result.steps) / total);
    }
    result.epoch_loss.push_back(sum / static_cast<double>(epochs[e].size()));
  }
  model.eval();
  for (auto& t : params) t.requires_grad_(false);
  return result;
}

}  // namespace fleetcal::train
