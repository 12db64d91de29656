// The building blocks of DUSt3R (croco/models/blocks.py, dpt_block.py,
// dust3r/heads/*), written against raw tensors so that every parameter has its
// official name and the whole model can be built shape-only on the meta device.
//
// Every module takes the TensorOptions its parameters are created with: on
// torch::kMeta nothing is allocated or initialised (used to list the released
// model's 1009 keys without 2.3 GB); otherwise parameters are initialised like
// CroCo (xavier-uniform linears, zero biases, LayerNorm 1/0, PyTorch's default
// for convolutions).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "jobs/model/config.h"

namespace fleetcal::model {

// While alive, modules built on this thread skip their random initialisation
// (parameters are left uninitialised): for models whose weights are loaded
// right after, where initialising 571 M parameters would only cost time.
class SkipInitGuard {
 public:
  SkipInitGuard();
  ~SkipInitGuard();
  SkipInitGuard(const SkipInitGuard&) = delete;
  SkipInitGuard& operator=(const SkipInitGuard&) = delete;
  static bool active();

 private:
  bool previous_;
};

// nn.Linear with an optional LoRA adapter: y = x W^T + b + (alpha/r) (x A^T) B^T.
// lora_A [r, in] and lora_B [out, r] are registered as buffers, not parameters,
// so named_parameters() stays exactly the official state_dict and a checkpoint
// never sees them; they still move with Module::to().
class LinearImpl : public torch::nn::Module {
 public:
  LinearImpl(int64_t in_features, int64_t out_features, bool bias,
             const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x);

  bool has_lora() const { return lora_a.defined(); }
  // Adds an adapter of rank `rank`: A = `a_init` [r, in] (PEFT draws it
  // kaiming-uniform, i.e. U(-1/sqrt(in), 1/sqrt(in))), B = 0.
  void AddLora(int64_t rank, double alpha, const torch::Tensor& a_init);
  // W += scale * B A (merged: the forward no longer adds the adapter path).
  void MergeLora();
  void UnmergeLora();

  int64_t in_features, out_features;
  torch::Tensor weight;  // [out, in]
  torch::Tensor bias;    // [out] or undefined
  torch::Tensor lora_a;  // [r, in] or undefined
  torch::Tensor lora_b;  // [out, r] or undefined
  double lora_scale = 0.0;
  bool lora_merged = false;
};

class LayerNormImpl : public torch::nn::Module {
 public:
  LayerNormImpl(int64_t dim, double eps, const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  int64_t dim;
  double eps;
  torch::Tensor weight, bias;
};

class Conv2dImpl : public torch::nn::Module {
 public:
  Conv2dImpl(int64_t in, int64_t out, int64_t kernel, int64_t stride, int64_t padding, bool bias,
             const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  int64_t stride, padding;
  torch::Tensor weight, bias;
};

class ConvTranspose2dImpl : public torch::nn::Module {
 public:
  ConvTranspose2dImpl(int64_t in, int64_t out, int64_t kernel, int64_t stride,
                      const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  int64_t stride;
  torch::Tensor weight, bias;  // weight [in, out, k, k]
};

// 2D rotary position embedding (croco RoPE2D, pure-PyTorch version): the first
// half of each head's channels rotates with the token's row, the second half
// with its column. tokens [B, heads, N, D], positions [B, N, 2] (y, x) int64.
torch::Tensor ApplyRope2d(const torch::Tensor& tokens, const torch::Tensor& positions,
                          double freq);

class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int64_t dim, int64_t hidden, const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  std::shared_ptr<LinearImpl> fc1, fc2;
};

class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int64_t dim, int64_t num_heads, double rope_freq,
                const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& pos);
  int64_t num_heads;
  double rope_freq;
  std::shared_ptr<LinearImpl> qkv, proj;
};

class CrossAttentionImpl : public torch::nn::Module {
 public:
  CrossAttentionImpl(int64_t dim, int64_t num_heads, double rope_freq,
                     const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& key,
                        const torch::Tensor& value, const torch::Tensor& qpos,
                        const torch::Tensor& kpos);
  int64_t num_heads;
  double rope_freq;
  std::shared_ptr<LinearImpl> projq, projk, projv, proj;
};

// Encoder block: x + attn(norm1(x)), then x + mlp(norm2(x)).
class BlockImpl : public torch::nn::Module {
 public:
  BlockImpl(const Dust3rConfig& c, const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& pos);
  std::shared_ptr<LayerNormImpl> norm1, norm2;
  std::shared_ptr<AttentionImpl> attn;
  std::shared_ptr<MlpImpl> mlp;
};

// Decoder block: self-attention, cross-attention to the other view's tokens
// (normalised by norm_y), MLP. Returns the updated x only (y passes through).
class DecoderBlockImpl : public torch::nn::Module {
 public:
  DecoderBlockImpl(const Dust3rConfig& c, const torch::TensorOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& y, const torch::Tensor& xpos,
                        const torch::Tensor& ypos);
  std::shared_ptr<LayerNormImpl> norm1, norm2, norm3, norm_y;  // norm_y null if !norm_im2_in_dec
  std::shared_ptr<AttentionImpl> attn;
  std::shared_ptr<CrossAttentionImpl> cross_attn;
  std::shared_ptr<MlpImpl> mlp;
};

// A prediction head: decoder outputs (index 0 = encoder output, i = after
// decoder block i, last one normalised) -> raw map [B, 3 + conf, H, W].
class HeadImpl : public torch::nn::Module {
 public:
  virtual torch::Tensor forward(const std::vector<torch::Tensor>& decout, int64_t h,
                                int64_t w) = 0;
};

// LinearPts3d: one linear layer, pixel_shuffle to full resolution.
class LinearHeadImpl : public HeadImpl {
 public:
  LinearHeadImpl(const Dust3rConfig& c, const torch::TensorOptions& options);
  torch::Tensor forward(const std::vector<torch::Tensor>& decout, int64_t h, int64_t w) override;
  int64_t patch_size;
  std::shared_ptr<LinearImpl> proj;
};

// PixelwiseTaskWithDPT with DPTOutputAdapter_fix: the whole head lives under
// "dpt." to keep the official key names.
class DptHeadImpl : public HeadImpl {
 public:
  DptHeadImpl(const Dust3rConfig& c, const torch::TensorOptions& options);
  torch::Tensor forward(const std::vector<torch::Tensor>& decout, int64_t h, int64_t w) override;

 private:
  std::shared_ptr<torch::nn::Module> dpt_;  // a DptAdapter (layers.cc), registered as "dpt"
};

// dust3r/heads/postprocess.py: raw [B, C, H, W] -> pts3d [B, H, W, 3] and
// conf [B, H, W] (undefined without a confidence channel).
void Postprocess(const torch::Tensor& raw, const Dust3rConfig& c, torch::Tensor* pts3d,
                 torch::Tensor* conf);

}  // namespace fleetcal::model
