// The DUSt3R network (dust3r.model.AsymmetricCroCo3DStereo) in libtorch.
//
// Parameter names and shapes are the official ones, so named_parameters() is the
// official state_dict key for key (the DPT's scratch.layer{i}_rn and
// scratch.layer_rn.{i-1} alias one tensor, listed twice as in PyTorch). Use
// UniqueParameters() for an optimizer.
//
//   auto config = Dust3rConfig::FromJsonFile("model.json");
//   auto model = std::make_shared<Dust3rImpl>(*config);
//   RETURN_IF_ERROR(LoadCheckpoint(*model, "model.safetensors"));
//   model->to(torch::Device("cuda:0"));
//   Dust3rOutput out = model->forward(img1, img2);  // [B,3,H,W] each, in [-1, 1]
#pragma once

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/config.h"
#include "jobs/model/layers.h"

namespace fleetcal::model {

// The official inference outputs of one batch of pairs (view1, view2).
struct Dust3rOutput {
  torch::Tensor pts3d1;  // [B, H, W, 3] view 1 in view 1's frame (pred1['pts3d'])
  torch::Tensor conf1;   // [B, H, W] (pred1['conf'])
  torch::Tensor pts3d2;  // [B, H, W, 3] view 2 in view 1's frame (pred2['pts3d_in_other_view'])
  torch::Tensor conf2;   // [B, H, W] (pred2['conf'])
};

class Dust3rImpl : public torch::nn::Module {
 public:
  // Builds the network with parameters created with `options`: pass
  // torch::TensorOptions().device(torch::kMeta) to get names and shapes only.
  // REQUIRES: config.Check().ok()
  explicit Dust3rImpl(const Dust3rConfig& config,
                      const torch::TensorOptions& options = torch::TensorOptions());

  // img1 [B,3,H1,W1], img2 [B,3,H2,W2], normalised to [-1, 1], H and W multiples
  // of the patch size. The encoder runs both views in one batch when their
  // shapes agree, as the official _encode_image_pairs. When `trace` is given it
  // receives the intermediates under the reference files' dbg_* names.
  Dust3rOutput forward(const torch::Tensor& img1, const torch::Tensor& img2,
                       std::map<std::string, torch::Tensor>* trace = nullptr);
  // The same for a symmetrized batch, where entry 2k + 1 is entry 2k's pair
  // swapped (img1[2k+1] = img2[2k], img2[2k+1] = img1[2k]): as the official
  // _encode_symmetrized, each image is encoded once, halving the encoder cost.
  // REQUIRES: an even batch laid out as above (InferPairs checks it).
  Dust3rOutput ForwardSymmetrized(const torch::Tensor& img1, const torch::Tensor& img2);

  // Cross-view completion, the pretext task of CroCo (the weights DUSt3R
  // starts from): view 1 is encoded from its visible patches alone
  // (`visible1` [B, V] long, row-major patch indices), its other patches enter
  // the decoder as the mask token, and view 2 is whole. Returns view 1's
  // decoder tokens after dec_norm for every patch [B, N, dec_embed_dim]: what
  // a masked patch holds there can only come from view 2.
  torch::Tensor CompleteView1(const torch::Tensor& img1, const torch::Tensor& img2,
                              const torch::Tensor& visible1);

  const Dust3rConfig& config() const { return config_; }
  // The input size the model is run and saved at. RoPE has no grid size, so
  // the same weights take any multiple of the patch size (more tokens per
  // image at a larger one); refused otherwise.
  Status SetInputSize(int height, int width);
  // Every Linear of the model with its module path ("enc_blocks.0.attn.qkv").
  std::vector<std::pair<std::string, std::shared_ptr<LinearImpl>>> NamedLinears();
  // Parameters without the DPT aliases (each tensor once), for optimizers.
  std::vector<torch::Tensor> UniqueParameters();

  // What ApplyLora (lora.h) added; rank 0 when the model has no adapters.
  struct LoraState {
    int rank = 0;
    double alpha = 0;
    std::vector<std::string> targets;
  } lora_state;

 private:
  std::pair<torch::Tensor, torch::Tensor> Encode(const torch::Tensor& img);  // tokens, pos
  Dust3rOutput DecodeAndHead(const torch::Tensor& f1, const torch::Tensor& pos1,
                             const torch::Tensor& f2, const torch::Tensor& pos2, int64_t h1,
                             int64_t w1, int64_t h2, int64_t w2,
                             std::map<std::string, torch::Tensor>* trace);

  Dust3rConfig config_;
  torch::Tensor mask_token_;
  std::shared_ptr<torch::nn::Module> patch_embed_;
  std::shared_ptr<Conv2dImpl> patch_proj_;
  torch::nn::ModuleList enc_blocks_, dec_blocks_, dec_blocks2_;
  std::shared_ptr<LayerNormImpl> enc_norm_, dec_norm_;
  std::shared_ptr<LinearImpl> decoder_embed_;
  std::shared_ptr<HeadImpl> head1_, head2_;
};

// Fills every parameter of `model` from a safetensors state_dict (F32, F16, BF16
// or F64). Fails, naming the keys, when the file lacks a key, has a key the model
// does not, or a shape differs; a corrupt or truncated file is an error. As the
// official load_state_dict, a checkpoint without dec_blocks2.* takes them from
// dec_blocks.* (CroCo checkpoints).
Status LoadCheckpoint(Dust3rImpl& model, const std::string& path);

// Writes the model's state_dict (all keys, float32) as safetensors.
Status SaveCheckpoint(Dust3rImpl& model, const std::string& path,
                      const std::map<std::string, std::string>& metadata = {});

// The config beside a weights file: `--config` when given, else the
// "dust3r_config" metadata entry of the safetensors header, else
// <weights without .safetensors>.json.
StatusOr<Dust3rConfig> ResolveConfig(const std::string& weights_path,
                                     const std::string& config_path);

// Builds and loads a model on `device` ("cpu", "cuda:0") in eval mode.
StatusOr<std::shared_ptr<Dust3rImpl>> LoadModel(const std::string& weights_path,
                                                const std::string& config_path,
                                                const std::string& device);

// Parses "cpu" / "cuda" / "cuda:N"; a CUDA device in a build or on a host
// without CUDA is an error.
StatusOr<torch::Device> ParseDevice(const std::string& device);

}  // namespace fleetcal::model
