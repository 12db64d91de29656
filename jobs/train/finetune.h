// The fine-tuning loop of LoRA3D (paper Sec. 3.4 and App. A.3): AdamW, batch
// size 2, 10 epochs, cosine learning rate 1e-3 -> 1e-5 without warm-up, seeded.
// The same step serves full fine-tuning (the tiny model's pretraining): the set
// of trained parameters is an option.
//
//   FinetuneOptions opt;                 // the paper's defaults
//   ASSIGN_OR_RETURN(int n, model::ApplyLora(*net, model::LoraOptions{}));
//   ASSIGN_OR_RETURN(FinetuneResult r, Finetune(*net, samples, opt, progress, cancel));
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"
#include "jobs/train/loss.h"

namespace fleetcal::train {

// One training pair: images and labels, all labels in view 1's frame.
struct PairSample {
  torch::Tensor img1;   // [3, H, W] in [-1, 1]
  torch::Tensor img2;   // [3, H, W]
  torch::Tensor pts1;   // [H, W, 3] view 1's points in view 1's frame
  torch::Tensor pts2;   // [H, W, 3] view 2's points in view 1's frame
  torch::Tensor mask1;  // [H, W] bool
  torch::Tensor mask2;  // [H, W] bool
};

enum class Trainable {
  kLora,  // only the adapters (ApplyLora first); base weights stay bit-identical
  kAll,   // every base parameter (full fine-tuning / pretraining)
};

struct FinetuneOptions {
  int epochs = 10;
  int batch_size = 2;
  double lr = 1e-3;         // base learning rate, cosine-decayed to lr_min
  double lr_min = 1e-5;
  double weight_decay = 0.05;  // DUSt3R's training recipe
  double beta1 = 0.9, beta2 = 0.95;
  double grad_clip = 0;        // max gradient norm; 0 = none
  ConfLossOptions loss;
  Trainable trainable = Trainable::kLora;
  uint64_t seed = 0;           // data order
  bool shuffle = true;
  std::string device = "cpu";  // the model must already be there
  int threads = 0;             // torch intra-op threads; 0 leaves the setting alone
  Status Check() const;
};

// Learning rate at step `step` of `total` (cosine, no warm-up; lr at step 0,
// lr_min at the last step).
double CosineLr(const FinetuneOptions& o, int64_t step, int64_t total);

struct FinetuneResult {
  std::vector<double> epoch_loss;  // mean loss of each epoch
  double first_loss = 0;           // loss of the first batch, before any update
  int64_t steps = 0;
};

// progress(stage, fraction in [0, 1]); cancel() returning true stops the loop
// with a kCancelled Status between steps.
using ProgressFn = std::function<void(const std::string& stage, double fraction)>;
using CancelFn = std::function<bool()>;

// The parameters a Trainable selects (each tensor once).
std::vector<torch::Tensor> TrainableParameters(model::Dust3rImpl& model, Trainable which);

// Stacks samples [first, first + count) of `samples` into a batch on `device`.
void MakeBatch(const std::vector<PairSample>& samples, const std::vector<size_t>& indices,
               const torch::Device& device, torch::Tensor* img1, torch::Tensor* img2,
               PairTargets* target);

// One optimisation step on one batch: forward, loss, backward, (clip), step.
// Returns the loss before the update. Reused by the pretraining command.
StatusOr<double> TrainStep(model::Dust3rImpl& model, torch::optim::Optimizer& optimizer,
                           const torch::Tensor& img1, const torch::Tensor& img2,
                           const PairTargets& target, const FinetuneOptions& options,
                           const std::vector<torch::Tensor>& params);

// The end of every training step (TrainStep, CompletionStep, JointStep):
// refuses a non-finite loss as divergence (`what` names the objective), else
// backward from `loss`, gradients clipped to `grad_clip` when positive, one
// optimizer step. Returns the loss before the update.
StatusOr<double> BackwardAndStep(torch::optim::Optimizer& optimizer, const torch::Tensor& loss,
                                 const std::vector<torch::Tensor>& params, double grad_clip,
                                 const std::string& what);

// Runs a training step's body, a torch error as a Status naming `what`
// (out of memory as ResourceExhausted: retryable on another worker).
template <typename T, typename Body>
StatusOr<T> GuardTorchStep(const std::string& what, Body&& body) {
  try {
    return body();
  } catch (const c10::Error& e) {
    std::string message = what + ": " + e.what_without_backtrace();
    if (message.find("out of memory") != std::string::npos) return ResourceExhausted(message);
    return Internal(message);
  }
}

// AdamW over `params` with the options' betas and weight decay.
std::unique_ptr<torch::optim::AdamW> MakeOptimizer(const std::vector<torch::Tensor>& params,
                                                   const FinetuneOptions& options);

// The whole loop. Samples in one batch must share their image shape.
StatusOr<FinetuneResult> Finetune(model::Dust3rImpl& model, const std::vector<PairSample>& samples,
                                  const FinetuneOptions& options, const ProgressFn& progress = {},
                                  const CancelFn& cancel = {});

}  // namespace fleetcal::train
