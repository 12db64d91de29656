#include "jobs/model/layers.h"

#include <cmath>

namespace fleetcal::model {
namespace {

namespace F = torch::nn::functional;

thread_local bool skip_init = false;

// True when parameters are not to be initialised: shape-only or about to be loaded.
bool IsMeta(const torch::TensorOptions& o) {
  return o.device().type() == torch::kMeta || skip_init;
}

// PyTorch's default init of convolutions (and of nn.Linear outside CroCo's
// _init_weights): kaiming-uniform with a = sqrt(5), bias U(-1/sqrt(fan_in), ..).
void DefaultInit(torch::Tensor& weight, torch::Tensor& bias) {
  torch::NoGradGuard no_grad;
  torch::nn::init::kaiming_uniform_(weight, std::sqrt(5.0));
  if (bias.defined()) {
    auto fans = torch::nn::init::_calculate_fan_in_and_fan_out(weight);
    double bound = 1.0 / std::sqrt(static_cast<double>(std::get<0>(fans)));
    bias.uniform_(-bound, bound);
  }
}

torch::Tensor Upsample2x(const torch::Tensor& x) {
  // F.interpolate(scale_factor=2, mode="bilinear", align_corners=True): with
  // align_corners the output size alone defines the sampling grid.
  return F::interpolate(x, F::InterpolateFuncOptions()
                               .size(std::vector<int64_t>{x.size(2) * 2, x.size(3) * 2})
                               .mode(torch::kBilinear)
                               .align_corners(true));
}

}  // namespace

SkipInitGuard::SkipInitGuard() : previous_(skip_init) { skip_init = true; }
SkipInitGuard::~SkipInitGuard() { skip_init = previous_; }
bool SkipInitGuard::active() { return skip_init; }

// ---- Linear with LoRA ----------------------------------------------------------

LinearImpl::LinearImpl(int64_t in, int64_t out, bool with_bias, const torch::TensorOptions& o)
    : in_features(in), out_features(out) {
  weight = register_parameter("weight", torch::empty({out, in}, o));  // [out, in]
  if (with_bias) bias = register_parameter("bias", torch::empty({out}, o));
  if (!IsMeta(o)) {
    // CroCo's _init_weights: xavier-uniform weights, zero biases.
    torch::NoGradGuard no_grad;
    torch::nn::init::xavier_uniform_(weight);
    if (bias.defined()) bias.zero_();
  }
}

torch::Tensor LinearImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = torch::linear(x, weight, bias);
  if (lora_a.defined() && !lora_merged) {
    y = y + torch::linear(torch::linear(x, lora_a), lora_b) * lora_scale;
  }
  return y;
}

void LinearImpl::AddLora(int64_t rank, double alpha, const torch::Tensor& a_init) {
  auto o = weight.options().requires_grad(false);
  lora_a = register_buffer("lora_A", torch::empty({rank, in_features}, o));   // [r, in]
  lora_b = register_buffer("lora_B", torch::zeros({out_features, rank}, o));  // [out, r]
  if (weight.device().type() != torch::kMeta) {
    torch::NoGradGuard no_grad;
    lora_a.copy_(a_init);
  }
  lora_scale = alpha / static_cast<double>(rank);
  lora_merged = false;
}

void LinearImpl::MergeLora() {
  if (!lora_a.defined() || lora_merged) return;
  torch::NoGradGuard no_grad;
  weight.add_(torch::matmul(lora_b, lora_a) * lora_scale);
  lora_merged = true;
}

void LinearImpl::UnmergeLora() {
  if (!lora_a.defined() || !lora_merged) return;
  torch::NoGradGuard no_grad;
  weight.sub_(torch::matmul(lora_b, lora_a) * lora_scale);
  lora_merged = false;
}

// ---- LayerNorm, convolutions --------------------------------------------------

LayerNormImpl::LayerNormImpl(int64_t d, double e, const torch::TensorOptions& o) : dim(d), eps(e) {
  weight = register_parameter("weight", torch::empty({d}, o));
  bias = register_parameter("bias", torch::empty({d}, o));
  if (!IsMeta(o)) {
    torch::NoGradGuard no_grad;
    weight.fill_(1.0);
    bias.zero_();
  }
}

torch::Tensor LayerNormImpl::forward(const torch::Tensor& x) {
  return torch::layer_norm(x, {dim}, weight, bias, eps);
}

Conv2dImpl::Conv2dImpl(int64_t in, int64_t out, int64_t k, int64_t s, int64_t p, bool with_bias,
                       const torch::TensorOptions& o)
    : stride(s), padding(p) {
  weight = register_parameter("weight", torch::empty({out, in, k, k}, o));
  if (with_bias) bias = register_parameter("bias", torch::empty({out}, o));
  if (!IsMeta(o)) DefaultInit(weight, bias);
}

torch::Tensor Conv2dImpl::forward(const torch::Tensor& x) {
  return torch::conv2d(x, weight, bias, {stride, stride}, {padding, padding});
}

ConvTranspose2dImpl::ConvTranspose2dImpl(int64_t in, int64_t out, int64_t k, int64_t s,
                                         const torch::TensorOptions& o)
    : stride(s) {
  weight = register_parameter("weight", torch::empty({in, out, k, k}, o));
  bias = register_parameter("bias", torch::empty({out}, o));
  if (!IsMeta(o)) DefaultInit(weight, bias);
}

torch::Tensor ConvTranspose2dImpl::forward(const torch::Tensor& x) {
  return torch::conv_transpose2d(x, weight, bias, {stride, stride});
}

// ---- RoPE2D --------------------------------------------------------------------

namespace {

torch::Tensor RotateHalf(const torch::Tensor& x) {
  auto halves = x.chunk(2, -1);
  return torch::cat({-halves[1], halves[0]}, -1);
}

torch::Tensor ApplyRope1d(const torch::Tensor& tokens, const torch::Tensor& pos1d,
                          const torch::Tensor& cos, const torch::Tensor& sin) {
  auto c = torch::embedding(cos, pos1d).unsqueeze(1);  // [B, 1, N, D]
  auto s = torch::embedding(sin, pos1d).unsqueeze(1);
  return tokens * c + RotateHalf(tokens) * s;
}

}  // namespace

torch::Tensor ApplyRope2d(const torch::Tensor& tokens, const torch::Tensor& positions,
                          double freq) {
  const int64_t d = tokens.size(3) / 2;
  const int64_t seq_len = positions.max().item<int64_t>() + 1;
  auto fopts = torch::TensorOptions().dtype(torch::kFloat).device(tokens.device());
  // inv_freq = 1 / base^(2i/D), angles t * inv_freq for t < seq_len, as RoPE2D.get_cos_sin.
  auto inv_freq = 1.0 / torch::pow(freq, torch::arange(0, d, 2, fopts) / static_cast<double>(d));
  auto t = torch::arange(seq_len, fopts);
  auto freqs = torch::outer(t, inv_freq).to(tokens.scalar_type());
  freqs = torch::cat({freqs, freqs}, -1);  // [seq_len, D]
  auto cos = freqs.cos();
  auto sin = freqs.sin();
  auto yx = tokens.chunk(2, -1);
  auto y = ApplyRope1d(yx[0], positions.select(2, 0), cos, sin);
  auto x = ApplyRope1d(yx[1], positions.select(2, 1), cos, sin);
  return torch::cat({y, x}, -1);
}

// ---- Transformer blocks ----------------------------------------------------------

MlpImpl::MlpImpl(int64_t dim, int64_t hidden, const torch::TensorOptions& o) {
  fc1 = register_module("fc1", std::make_shared<LinearImpl>(dim, hidden, true, o));
  fc2 = register_module("fc2", std::make_shared<LinearImpl>(hidden, dim, true, o));
}

torch::Tensor MlpImpl::forward(const torch::Tensor& x) {
  return fc2->forward(torch::gelu(fc1->forward(x)));  // nn.GELU: the exact erf form
}

AttentionImpl::AttentionImpl(int64_t dim, int64_t heads, double freq,
                             const torch::TensorOptions& o)
    : num_heads(heads), rope_freq(freq) {
  qkv = register_module("qkv", std::make_shared<LinearImpl>(dim, dim * 3, true, o));
  proj = register_module("proj", std::make_shared<LinearImpl>(dim, dim, true, o));
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& pos) {
  const int64_t b = x.size(0), n = x.size(1), c = x.size(2);
  const int64_t hd = c / num_heads;
  // [B, N, 3, heads, hd] -> [B, heads, 3, N, hd]
  auto qkv_t = qkv->forward(x).reshape({b, n, 3, num_heads, hd}).transpose(1, 3);
  auto q = ApplyRope2d(qkv_t.select(2, 0), pos, rope_freq);
  auto k = ApplyRope2d(qkv_t.select(2, 1), pos, rope_freq);
  auto v = qkv_t.select(2, 2);
  auto attn = (torch::matmul(q, k.transpose(-2, -1)) * std::pow(static_cast<double>(hd), -0.5))
                  .softmax(-1);
  auto out = torch::matmul(attn, v).transpose(1, 2).reshape({b, n, c});
  return proj->forward(out);
}

CrossAttentionImpl::CrossAttentionImpl(int64_t dim, int64_t heads, double freq,
                                       const torch::TensorOptions& o)
    : num_heads(heads), rope_freq(freq) {
  projq = register_module("projq", std::make_shared<LinearImpl>(dim, dim, true, o));
  projk = register_module("projk", std::make_shared<LinearImpl>(dim, dim, true, o));
  projv = register_module("projv", std::make_shared<LinearImpl>(dim, dim, true, o));
  proj = register_module("proj", std::make_shared<LinearImpl>(dim, dim, true, o));
}

torch::Tensor CrossAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& key,
                                          const torch::Tensor& value, const torch::Tensor& qpos,
                                          const torch::Tensor& kpos) {
  const int64_t b = query.size(0), nq = query.size(1), c = query.size(2);
  const int64_t hd = c / num_heads;
  auto split = [&](const torch::Tensor& t) {  // [B, N, C] -> [B, heads, N, hd]
    return t.reshape({b, t.size(1), num_heads, hd}).permute({0, 2, 1, 3});
  };
  auto q = ApplyRope2d(split(projq->forward(query)), qpos, rope_freq);
  auto k = ApplyRope2d(split(projk->forward(key)), kpos, rope_freq);
  auto v = split(projv->forward(value));
  auto attn = (torch::matmul(q, k.transpose(-2, -1)) * std::pow(static_cast<double>(hd), -0.5))
                  .softmax(-1);
  auto out = torch::matmul(attn, v).transpose(1, 2).reshape({b, nq, c});
  return proj->forward(out);
}

BlockImpl::BlockImpl(const Dust3rConfig& c, const torch::TensorOptions& o) {
  const int64_t d = c.enc_embed_dim;
  norm1 = register_module("norm1", std::make_shared<LayerNormImpl>(d, c.layer_norm_eps, o));
  attn = register_module("attn",
                         std::make_shared<AttentionImpl>(d, c.enc_num_heads, c.rope_freq(), o));
  norm2 = register_module("norm2", std::make_shared<LayerNormImpl>(d, c.layer_norm_eps, o));
  mlp = register_module("mlp", std::make_shared<MlpImpl>(d, c.mlp_hidden(d), o));
}

torch::Tensor BlockImpl::forward(const torch::Tensor& x, const torch::Tensor& pos) {
  auto h = x + attn->forward(norm1->forward(x), pos);
  return h + mlp->forward(norm2->forward(h));
}

DecoderBlockImpl::DecoderBlockImpl(const Dust3rConfig& c, const torch::TensorOptions& o) {
  const int64_t d = c.dec_embed_dim;
  const double eps = c.layer_norm_eps;
  norm1 = register_module("norm1", std::make_shared<LayerNormImpl>(d, eps, o));
  attn = register_module("attn",
                         std::make_shared<AttentionImpl>(d, c.dec_num_heads, c.rope_freq(), o));
  cross_attn = register_module(
      "cross_attn", std::make_shared<CrossAttentionImpl>(d, c.dec_num_heads, c.rope_freq(), o));
  norm2 = register_module("norm2", std::make_shared<LayerNormImpl>(d, eps, o));
  norm3 = register_module("norm3", std::make_shared<LayerNormImpl>(d, eps, o));
  mlp = register_module("mlp", std::make_shared<MlpImpl>(d, c.mlp_hidden(d), o));
  if (c.norm_im2_in_dec) {
    norm_y = register_module("norm_y", std::make_shared<LayerNormImpl>(d, eps, o));
  }
}

torch::Tensor DecoderBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& y,
                                        const torch::Tensor& xpos, const torch::Tensor& ypos) {
  auto h = x + attn->forward(norm1->forward(x), xpos);
  auto y_ = norm_y ? norm_y->forward(y) : y;
  h = h + cross_attn->forward(norm2->forward(h), y_, y_, xpos, ypos);
  return h + mlp->forward(norm3->forward(h));
}

// ---- Heads ---------------------------------------------------------------------

LinearHeadImpl::LinearHeadImpl(const Dust3rConfig& c, const torch::TensorOptions& o)
    : patch_size(c.patch_size) {
  const int64_t out = (3 + (c.has_conf ? 1 : 0)) * c.patch_size * c.patch_size;
  proj = register_module("proj", std::make_shared<LinearImpl>(c.dec_embed_dim, out, true, o));
  // The head is built after CroCo's initialize_weights: PyTorch's default init.
  if (!IsMeta(o)) DefaultInit(proj->weight, proj->bias);
}

torch::Tensor LinearHeadImpl::forward(const std::vector<torch::Tensor>& decout, int64_t h,
                                      int64_t w) {
  const auto& tokens = decout.back();
  const int64_t b = tokens.size(0);
  auto feat = proj->forward(tokens);  // [B, S, C*p*p]
  feat = feat.transpose(-1, -2).reshape({b, -1, h / patch_size, w / patch_size});
  return torch::pixel_shuffle(feat, patch_size);  // [B, C, H, W]
}

namespace {

class ResidualConvUnit : public torch::nn::Module {
 public:
  ResidualConvUnit(int64_t f, const torch::TensorOptions& o) {
    conv1 = register_module("conv1", std::make_shared<Conv2dImpl>(f, f, 3, 1, 1, true, o));
    conv2 = register_module("conv2", std::make_shared<Conv2dImpl>(f, f, 3, 1, 1, true, o));
  }
  torch::Tensor forward(const torch::Tensor& x) {
    auto out = conv1->forward(torch::relu(x));
    out = conv2->forward(torch::relu(out));
    return out + x;
  }
  std::shared_ptr<Conv2dImpl> conv1, conv2;
};

// FeatureFusionBlock_custom with width_ratio 1, no batch norm.
class FusionBlock : public torch::nn::Module {
 public:
  FusionBlock(int64_t f, const torch::TensorOptions& o) {
    out_conv = register_module("out_conv", std::make_shared<Conv2dImpl>(f, f, 1, 1, 0, true, o));
    res1 = register_module("resConfUnit1", std::make_shared<ResidualConvUnit>(f, o));
    res2 = register_module("resConfUnit2", std::make_shared<ResidualConvUnit>(f, o));
  }
  torch::Tensor forward(const torch::Tensor& x0, const torch::Tensor& x1 = {}) {
    auto out = x0;
    if (x1.defined()) out = out + res1->forward(x1);
    out = res2->forward(out);
    return out_conv->forward(Upsample2x(out));
  }
  std::shared_ptr<Conv2dImpl> out_conv;
  std::shared_ptr<ResidualConvUnit> res1, res2;
};

// DPTOutputAdapter_fix as dust3r builds it (create_dpt_head): layer_dims
// [96, 192, 384, 768], feature_dim 256, last_dim 128, regression head.
class DptAdapter : public torch::nn::Module {
 public:
  DptAdapter(const Dust3rConfig& c, const torch::TensorOptions& o)
      : hooks(c.dpt_hooks()), patch_size(c.patch_size) {
    const int64_t ed = c.enc_embed_dim, dd = c.dec_embed_dim;
    const std::vector<int64_t> dims = {ed, dd, dd, dd};
    const std::vector<int64_t> layer_dims = {96, 192, 384, 768};
    const int64_t feat = 256, last = feat / 2;
    const int64_t nchan = 3 + (c.has_conf ? 1 : 0);

    // scratch.layer{i}_rn and scratch.layer_rn.{i-1} are the same modules: the
    // official state_dict lists each tensor under both names.
    auto scratch = register_module("scratch", std::make_shared<torch::nn::Module>());
    auto layer_rn = scratch->register_module("layer_rn", torch::nn::ModuleList());
    for (int i = 0; i < 4; ++i) {
      auto conv = std::make_shared<Conv2dImpl>(layer_dims[i], feat, 3, 1, 1, false, o);
      scratch->register_module("layer" + std::to_string(i + 1) + "_rn", conv);
      layer_rn->push_back(conv);
      rn.push_back(conv);
    }
    for (int i = 0; i < 4; ++i) {
      refine.push_back(scratch->register_module("refinenet" + std::to_string(i + 1),
                                                std::make_shared<FusionBlock>(feat, o)));
    }
    auto head = register_module("head", std::make_shared<torch::nn::Module>());
    head0 = head->register_module("0", std::make_shared<Conv2dImpl>(feat, feat / 2, 3, 1, 1, true, o));
    head2 = head->register_module("2", std::make_shared<Conv2dImpl>(feat / 2, last, 3, 1, 1, true, o));
    head4 = head->register_module("4", std::make_shared<Conv2dImpl>(last, nchan, 1, 1, 0, true, o));

    auto act = register_module("act_postprocess", std::make_shared<torch::nn::Module>());
    for (int i = 0; i < 4; ++i) {
      auto seq = act->register_module(std::to_string(i), std::make_shared<torch::nn::Module>());
      auto proj = std::make_shared<Conv2dImpl>(dims[i], layer_dims[i], 1, 1, 0, true, o);
      seq->register_module("0", proj);
      act_proj.push_back(proj);
      if (i == 0 || i == 1) {  // upsample 4x / 2x with a transposed convolution
        const int64_t k = i == 0 ? 4 : 2;
        auto up = std::make_shared<ConvTranspose2dImpl>(layer_dims[i], layer_dims[i], k, k, o);
        seq->register_module("1", up);
        act_up.push_back(up);
      } else {
        act_up.push_back(nullptr);
      }
      if (i == 3) {  // downsample 2x
        act_down =
            seq->register_module("1", std::make_shared<Conv2dImpl>(layer_dims[3], layer_dims[3],
                                                                   3, 2, 1, true, o));
      }
    }
  }

  torch::Tensor forward(const std::vector<torch::Tensor>& decout, int64_t h, int64_t w) {
    const int64_t nh = h / patch_size, nw = w / patch_size;
    std::vector<torch::Tensor> layers;
    for (int i = 0; i < 4; ++i) {
      const auto& tok = decout.at(hooks[i]);  // [B, N, C] -> [B, C, nh, nw]
      auto l = tok.transpose(1, 2).reshape({tok.size(0), tok.size(2), nh, nw});
      l = act_proj[i]->forward(l);
      if (act_up[i]) l = act_up[i]->forward(l);
      if (i == 3) l = act_down->forward(l);
      layers.push_back(rn[i]->forward(l));
    }
    using torch::indexing::Slice;
    auto path4 = refine[3]->forward(layers[3]).index(
        {Slice(), Slice(), Slice(0, layers[2].size(2)), Slice(0, layers[2].size(3))});
    auto path3 = refine[2]->forward(path4, layers[2]);
    auto path2 = refine[1]->forward(path3, layers[1]);
    auto path1 = refine[0]->forward(path2, layers[0]);
    auto out = Upsample2x(head0->forward(path1));
    out = torch::relu(head2->forward(out));
    return head4->forward(out);
  }

  std::vector<int> hooks;
  int64_t patch_size;
  std::vector<std::shared_ptr<Conv2dImpl>> rn, act_proj;
  std::vector<std::shared_ptr<ConvTranspose2dImpl>> act_up;
  std::shared_ptr<Conv2dImpl> act_down, head0, head2, head4;
  std::vector<std::shared_ptr<FusionBlock>> refine;
};

}  // namespace

DptHeadImpl::DptHeadImpl(const Dust3rConfig& c, const torch::TensorOptions& o) {
  dpt_ = register_module("dpt", std::make_shared<DptAdapter>(c, o));
}

torch::Tensor DptHeadImpl::forward(const std::vector<torch::Tensor>& decout, int64_t h,
                                   int64_t w) {
  return static_cast<DptAdapter&>(*dpt_).forward(decout, h, w);
}

void Postprocess(const torch::Tensor& raw, const Dust3rConfig& c, torch::Tensor* pts3d,
                 torch::Tensor* conf) {
  using torch::indexing::Slice;
  auto fmap = raw.permute({0, 2, 3, 1});  // [B, H, W, C]
  auto xyz = fmap.index({"...", Slice(0, 3)});
  const std::string& mode = c.depth_mode.mode;
  if (mode == "linear") {
    *pts3d = xyz;
  } else {
    auto d = xyz.norm(2, -1, true);
    auto dir = xyz / d.clamp_min(1e-8);
    *pts3d = mode == "square" ? dir * d.square() : dir * torch::expm1(d);
  }
  if (!c.has_conf) {
    *conf = torch::Tensor();
    return;
  }
  auto x = fmap.index({"...", 3});
  const double vmin = c.conf_mode.vmin, vmax = c.conf_mode.vmax;
  if (c.conf_mode.mode == "sigmoid") {
    *conf = (vmax - vmin) * torch::sigmoid(x) + vmin;
  } else if (std::isinf(vmax)) {
    *conf = vmin + x.exp();  // clip(max=inf) is the identity
  } else {
    *conf = vmin + x.exp().clamp_max(vmax - vmin);
  }
}

}  // namespace fleetcal::model
