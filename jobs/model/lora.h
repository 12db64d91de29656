// LoRA adapters on DUSt3R's linear layers (paper Sec. 3.4, Hu et al. 2021):
// W x + b  ->  W x + b + (alpha / r) B A x, A [r, in] kaiming-uniform, B [out, r]
// zero-initialised, so a fresh adapter leaves every output unchanged.
//
// The adapter file is safetensors with PEFT's names,
//   base_model.model.<module>.lora_A.weight   [r, in]
//   base_model.model.<module>.lora_B.weight   [out, r]
// and metadata: format "pt", fleetcal_lora "1", rank, alpha, targets (JSON list),
// base_model_sha256 (of the base weights file), scenes (JSON list).
//
//   LoraOptions lora;                       // rank 16 on every attention linear
//   ASSIGN_OR_RETURN(int n, ApplyLora(*model, lora));
//   ... fine-tune LoraParameters(*model) ...
//   RETURN_IF_ERROR(SaveAdapter(*model, "a.safetensors", {sha, {"scene7"}}));
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"

namespace fleetcal::model {

struct LoraOptions {
  int rank = 16;
  // The paper gives no alpha; alpha = rank makes the update scale 1.
  double alpha = 16.0;
  // Module-path suffixes (matched at a '.' boundary, as PEFT's target_modules):
  // the default is every attention linear of the encoder and both decoders.
  std::vector<std::string> targets = {"attn.qkv",         "attn.proj",
                                      "cross_attn.projq", "cross_attn.projk",
                                      "cross_attn.projv", "cross_attn.proj"};
  uint64_t seed = 0;  // for A's initialisation
  Status Check() const;
};

// Adds an adapter to every targeted Linear (on the weight's device, meta
// included) and freezes every base parameter. Returns the number of wrapped
// layers; zero matches or a layer that already has one is an error.
StatusOr<int> ApplyLora(Dust3rImpl& model, const LoraOptions& options);

// The adapter tensors under their PEFT names, in module order.
std::vector<std::pair<std::string, torch::Tensor>> LoraParameters(Dust3rImpl& model);
int64_t CountLoraParameters(Dust3rImpl& model);

// Folds every adapter into its base weight (for fast inference) / takes it out.
void MergeLora(Dust3rImpl& model);
void UnmergeLora(Dust3rImpl& model);

struct AdapterInfo {
  std::string base_sha256;          // SHA-256 of the base weights file
  std::vector<std::string> scenes;  // the scenes the adapter was trained on
  bool fp16 = true;                 // storage precision; fp32 when false
};

Status SaveAdapter(Dust3rImpl& model, const std::string& path, const AdapterInfo& info);
// Adapter file bytes as SaveAdapter would write them (for transfer without a
// file). On a meta-device model the tensors are written as zeros, which gives
// the file size without allocating the base model.
StatusOr<std::string> SerializeAdapter(Dust3rImpl& model, const AdapterInfo& info);

struct LoadedAdapter {
  int rank = 0;
  double alpha = 0;
  std::vector<std::string> targets;
  std::vector<std::string> scenes;
  std::string base_sha256;
};

// Adds adapters as the file describes (ApplyLora with its rank, alpha and
// targets unless the model already has adapters of that shape) and fills them.
// Refuses a file whose base_model_sha256 differs from `expected_base_sha256`
// (pass the SHA-256 of the base weights file the model was loaded from).
StatusOr<LoadedAdapter> LoadAdapter(Dust3rImpl& model, const std::string& path,
                                    const std::string& expected_base_sha256);

}  // namespace fleetcal::model
