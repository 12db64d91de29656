// Dust3rConfig: the constructor arguments of the official
// dust3r.model.AsymmetricCroCo3DStereo, read from JSON, validated once.
//
// The JSON is either the constructor arguments themselves or an object holding
// them under "constructor_args" (the layout of the reference *_config.json files
// and of tools/convert_checkpoint.py's output). Python's json module writes
// infinities as bare `Infinity` / `-Infinity`; those are accepted, as are the
// strings "inf" / "-inf".
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "common/status.h"

namespace fleetcal::model {

enum class HeadType { kLinear, kDpt };

// reg_dense_depth / reg_dense_conf modes of dust3r/heads/postprocess.py.
struct OutputMode {
  std::string mode;  // depth: "exp", "linear", "square"; conf: "exp", "sigmoid"
  double vmin = 0;
  double vmax = 0;
};

struct Dust3rConfig {
  // Fields with the official names and defaults (CroCoNet + AsymmetricCroCo3DStereo).
  int img_size_h = 224;  // only checked (multiple of patch_size): RoPE has no grid size
  int img_size_w = 224;
  int patch_size = 16;
  int enc_embed_dim = 768;
  int enc_depth = 12;
  int enc_num_heads = 12;
  int dec_embed_dim = 512;
  int dec_depth = 8;
  int dec_num_heads = 16;
  double mlp_ratio = 4.0;
  bool norm_im2_in_dec = true;
  std::string pos_embed = "RoPE100";  // only RoPE<freq> is supported
  std::string patch_embed_cls = "PatchEmbedDust3R";
  HeadType head_type = HeadType::kLinear;
  std::string output_mode = "pts3d";
  OutputMode depth_mode{"exp", -std::numeric_limits<double>::infinity(),
                        std::numeric_limits<double>::infinity()};
  OutputMode conf_mode{"exp", 1.0, std::numeric_limits<double>::infinity()};
  bool has_conf = true;  // bool(conf_mode) in the official code
  bool landscape_only = false;
  std::string freeze = "none";
  double layer_norm_eps = 1e-6;

  // The released DUSt3R_ViTLarge_BaseDecoder_512_dpt configuration.
  static Dust3rConfig ViTLarge512Dpt();
  // Parses a JSON document (see the file comment). Unknown fields are an error
  // so that a typo does not silently build another model.
  static StatusOr<Dust3rConfig> FromJson(const std::string& json_text);
  static StatusOr<Dust3rConfig> FromJsonFile(const std::string& path);
  std::string ToJson() const;  // {"constructor_args": {...}} in the official names

  // Validates the configuration; errors name the field.
  Status Check() const;

  double rope_freq() const;  // 100 for "RoPE100"
  int mlp_hidden(int dim) const { return static_cast<int>(dim * mlp_ratio); }
  // DPT hooks into the decoder outputs [0, L/2, 3L/4, L] (create_dpt_head).
  std::vector<int> dpt_hooks() const {
    return {0, dec_depth * 2 / 4, dec_depth * 3 / 4, dec_depth};
  }
};

}  // namespace fleetcal::model
