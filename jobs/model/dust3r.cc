#include "jobs/model/dust3r.h"

#include <cstring>
#include <set>
#include <unordered_set>

#include "common/fs.h"
#include "common/safetensors.h"
#include "jobs/model/tensor_io.h"

namespace fleetcal::model {
namespace {

bool StartsWith(const std::string& s, const std::string& prefix) {
  return s.compare(0, prefix.size(), prefix) == 0;
}

std::string ShapeString(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

std::string JoinSome(const std::vector<std::string>& names, size_t limit = 8) {
  std::string s;
  for (size_t i = 0; i < names.size() && i < limit; ++i) s += (i ? ", " : "") + names[i];
  if (names.size() > limit) s += ", ... (" + std::to_string(names.size()) + " in all)";
  return s;
}

}  // namespace

Status Dust3rImpl::SetInputSize(int height, int width) {
  Dust3rConfig c = config_;
  c.img_size_h = height;
  c.img_size_w = width;
  RETURN_IF_ERROR(c.Check());
  config_ = c;
  return Status::Ok();
}

Dust3rImpl::Dust3rImpl(const Dust3rConfig& c, const torch::TensorOptions& o) : config_(c) {
  const bool meta = o.device().type() == torch::kMeta || SkipInitGuard::active();
  mask_token_ = register_parameter("mask_token", torch::zeros({1, 1, c.dec_embed_dim}, o));
  patch_embed_ = register_module("patch_embed", std::make_shared<torch::nn::Module>());
  patch_proj_ = patch_embed_->register_module(
      "proj", std::make_shared<Conv2dImpl>(3, c.enc_embed_dim, c.patch_size, c.patch_size, 0,
                                           true, o));
  enc_blocks_ = register_module("enc_blocks", torch::nn::ModuleList());
  for (int i = 0; i < c.enc_depth; ++i) enc_blocks_->push_back(std::make_shared<BlockImpl>(c, o));
  enc_norm_ = register_module("enc_norm",
                              std::make_shared<LayerNormImpl>(c.enc_embed_dim, c.layer_norm_eps, o));
  decoder_embed_ = register_module(
      "decoder_embed", std::make_shared<LinearImpl>(c.enc_embed_dim, c.dec_embed_dim, true, o));
  dec_blocks_ = register_module("dec_blocks", torch::nn::ModuleList());
  dec_blocks2_ = register_module("dec_blocks2", torch::nn::ModuleList());
  for (int i = 0; i < c.dec_depth; ++i) {
    dec_blocks_->push_back(std::make_shared<DecoderBlockImpl>(c, o));
    dec_blocks2_->push_back(std::make_shared<DecoderBlockImpl>(c, o));
  }
  dec_norm_ = register_module("dec_norm",
                              std::make_shared<LayerNormImpl>(c.dec_embed_dim, c.layer_norm_eps, o));
  if (c.head_type == HeadType::kDpt) {
    head1_ = register_module("downstream_head1", std::make_shared<DptHeadImpl>(c, o));
    head2_ = register_module("downstream_head2", std::make_shared<DptHeadImpl>(c, o));
  } else {
    head1_ = register_module("downstream_head1", std::make_shared<LinearHeadImpl>(c, o));
    head2_ = register_module("downstream_head2", std::make_shared<LinearHeadImpl>(c, o));
  }
  if (!meta) {
    torch::NoGradGuard no_grad;
    // CroCo: patch embedding xavier-uniform on the flattened kernel, mask token N(0, 0.02).
    auto w = patch_proj_->weight;
    auto flat = w.view({w.size(0), -1});
    torch::nn::init::xavier_uniform_(flat);
    patch_proj_->bias.zero_();
    mask_token_.normal_(0.0, 0.02);
    // dec_blocks2 = deepcopy(dec_blocks): the second decoder starts as the first.
    auto p1 = dec_blocks_->named_parameters();
    auto p2 = dec_blocks2_->named_parameters();
    for (const auto& kv : p1) p2[kv.key()].copy_(kv.value());
  }
}

namespace {

using Trace = std::map<std::string, torch::Tensor>;

// The patch embedding of images [B, 3, H, W]: tokens [B, N, C] and their
// (y, x) positions [B, N, 2].
std::pair<torch::Tensor, torch::Tensor> EmbedPatches(Conv2dImpl& proj, const torch::Tensor& img) {
  auto x = proj.forward(img);  // [B, C, h, w]
  const int64_t b = x.size(0), h = x.size(2), w = x.size(3);
  auto iopts = torch::TensorOptions().dtype(torch::kLong).device(img.device());
  // PositionGetter: (y, x) of each patch, row-major.
  auto pos = torch::cartesian_prod({torch::arange(h, iopts), torch::arange(w, iopts)})
                 .view({1, h * w, 2})
                 .expand({b, h * w, 2})
                 .contiguous();  // [B, N, 2]
  x = x.flatten(2).transpose(1, 2);  // [B, N, C]
  return {x, pos};
}

// The encoder's blocks and norm over tokens at `pos`; with `trace`, the input
// and each block's output under the reference files' debug names.
torch::Tensor RunEncoder(torch::nn::ModuleListImpl& blocks, LayerNormImpl& norm, torch::Tensor x,
                         const torch::Tensor& pos, Trace* trace) {
  if (trace) trace->emplace("dbg_patch_embed", x);
  for (size_t i = 0; i < blocks.size(); ++i) {
    x = blocks[i]->as<BlockImpl>()->forward(x, pos);
    if (trace) trace->emplace("dbg_enc_block" + std::to_string(i), x);
  }
  x = norm.forward(x);
  if (trace) trace->emplace("dbg_enc_out", x);
  return x;
}

// Two views' images embedded and encoded: as one batch when their shapes
// agree (as the official _encode_image_pairs; only then traced, with the
// positions), else one after the other.
struct EncodedPair {
  torch::Tensor f_a, f_b, pos_a, pos_b;
};
EncodedPair EncodePair(Conv2dImpl& proj, torch::nn::ModuleListImpl& blocks, LayerNormImpl& norm,
                       const torch::Tensor& img_a, const torch::Tensor& img_b, Trace* trace) {
  EncodedPair e;
  if (img_a.sizes() == img_b.sizes()) {
    auto [x, pos] = EmbedPatches(proj, torch::cat({img_a, img_b}, 0));
    if (trace) trace->emplace("dbg_pos", pos);
    auto xs = RunEncoder(blocks, norm, x, pos, trace).chunk(2, 0);
    auto ps = pos.chunk(2, 0);
    e.f_a = xs[0], e.f_b = xs[1], e.pos_a = ps[0], e.pos_b = ps[1];
  } else {
    auto [xa, pa] = EmbedPatches(proj, img_a);
    auto [xb, pb] = EmbedPatches(proj, img_b);
    e.f_a = RunEncoder(blocks, norm, xa, pa, nullptr);
    e.f_b = RunEncoder(blocks, norm, xb, pb, nullptr);
    e.pos_a = pa, e.pos_b = pb;
  }
  return e;
}

// The two decoders' blocks, each view's layer attending to the other view's
// previous one; each layer's tokens appended to dec1 and dec2 when given.
// Returns the last layer's tokens of both views (before dec_norm).
std::pair<torch::Tensor, torch::Tensor> RunDecoder(torch::nn::ModuleListImpl& blocks1,
                                                   torch::nn::ModuleListImpl& blocks2, torch::Tensor cur1,
                                                   torch::Tensor cur2, const torch::Tensor& pos1,
                                                   const torch::Tensor& pos2, std::vector<torch::Tensor>* dec1,
                                                   std::vector<torch::Tensor>* dec2, Trace* trace) {
  for (size_t i = 0; i < blocks1.size(); ++i) {
    auto n1 = blocks1[i]->as<DecoderBlockImpl>()->forward(cur1, cur2, pos1, pos2);
    auto n2 = blocks2[i]->as<DecoderBlockImpl>()->forward(cur2, cur1, pos2, pos1);
    cur1 = n1, cur2 = n2;
    if (dec1) dec1->push_back(cur1);
    if (dec2) dec2->push_back(cur2);
    if (trace) {
      trace->emplace("dbg_dec1_block" + std::to_string(i), cur1);
      trace->emplace("dbg_dec2_block" + std::to_string(i), cur2);
    }
  }
  return {cur1, cur2};
}

}  // namespace

std::pair<torch::Tensor, torch::Tensor> Dust3rImpl::Encode(const torch::Tensor& img) {
  return EmbedPatches(*patch_proj_, img);
}

Dust3rOutput Dust3rImpl::forward(const torch::Tensor& img1, const torch::Tensor& img2, Trace* trace) {
  EncodedPair e = EncodePair(*patch_proj_, *enc_blocks_, *enc_norm_, img1, img2, trace);
  return DecodeAndHead(e.f_a, e.pos_a, e.f_b, e.pos_b, img1.size(2), img1.size(3), img2.size(2), img2.size(3),
                       trace);
}

torch::Tensor Dust3rImpl::CompleteView1(const torch::Tensor& img1, const torch::Tensor& img2,
                                        const torch::Tensor& visible1) {
  auto [x1, pos1] = Encode(img1);
  auto [x2, pos2] = Encode(img2);
  const int64_t b = x1.size(0), n = x1.size(1);
  auto index = visible1.to(torch::kLong).unsqueeze(-1);  // [B, V, 1]
  auto f1 = RunEncoder(*enc_blocks_, *enc_norm_, x1.gather(1, index.expand({-1, -1, x1.size(2)})),
                       pos1.gather(1, index.expand({-1, -1, 2})), nullptr);
  auto f2 = RunEncoder(*enc_blocks_, *enc_norm_, x2, pos2, nullptr);
  auto visible_tokens = decoder_embed_->forward(f1);
  auto cur1 = mask_token_.to(visible_tokens.dtype())
                  .expand({b, n, visible_tokens.size(2)})
                  .scatter(1, index.expand({-1, -1, visible_tokens.size(2)}), visible_tokens);
  auto cur2 = decoder_embed_->forward(f2);
  auto last = RunDecoder(*dec_blocks_, *dec_blocks2_, cur1, cur2, pos1, pos2, nullptr, nullptr, nullptr);
  return dec_norm_->forward(last.first);
}

Dust3rOutput Dust3rImpl::ForwardSymmetrized(const torch::Tensor& img1, const torch::Tensor& img2) {
  using torch::indexing::Slice;
  auto a = img1.index({Slice(0, torch::indexing::None, 2)});
  auto b = img2.index({Slice(0, torch::indexing::None, 2)});
  EncodedPair e = EncodePair(*patch_proj_, *enc_blocks_, *enc_norm_, a, b, nullptr);
  const torch::Tensor &fa = e.f_a, &fb = e.f_b, &pa = e.pos_a, &pb = e.pos_b;
  // interleave(): entry 2k is (a_k, b_k), entry 2k + 1 is (b_k, a_k).
  auto f1 = torch::stack({fa, fb}, 1).flatten(0, 1);
  auto f2 = torch::stack({fb, fa}, 1).flatten(0, 1);
  auto p1 = torch::stack({pa, pb}, 1).flatten(0, 1);
  auto p2 = torch::stack({pb, pa}, 1).flatten(0, 1);
  return DecodeAndHead(f1, p1, f2, p2, img1.size(2), img1.size(3), img2.size(2), img2.size(3), nullptr);
}

Dust3rOutput Dust3rImpl::DecodeAndHead(const torch::Tensor& f1, const torch::Tensor& pos1,
                                       const torch::Tensor& f2, const torch::Tensor& pos2,
                                       int64_t h1, int64_t w1, int64_t h2, int64_t w2,
                                       std::map<std::string, torch::Tensor>* trace) {
  // Decoder: each view attends to the other's previous-layer tokens; the
  // heads read the encoder's output and every decoder layer's.
  std::vector<torch::Tensor> dec1 = {f1}, dec2 = {f2};
  auto cur1 = decoder_embed_->forward(f1);
  auto cur2 = decoder_embed_->forward(f2);
  if (trace) {
    trace->emplace("dbg_decoder_embed1", cur1);
    trace->emplace("dbg_decoder_embed2", cur2);
  }
  RunDecoder(*dec_blocks_, *dec_blocks2_, cur1, cur2, pos1, pos2, &dec1, &dec2, trace);
  dec1.back() = dec_norm_->forward(dec1.back());
  dec2.back() = dec_norm_->forward(dec2.back());
  if (trace) {
    trace->emplace("dbg_dec1_norm", dec1.back());
    trace->emplace("dbg_dec2_norm", dec2.back());
  }

  auto raw1 = head1_->forward(dec1, h1, w1);  // [B, 4, H, W]
  auto raw2 = head2_->forward(dec2, h2, w2);
  if (trace) {
    trace->emplace("head1_raw", raw1);
    trace->emplace("head2_raw", raw2);
  }
  Dust3rOutput out;
  Postprocess(raw1, config_, &out.pts3d1, &out.conf1);
  Postprocess(raw2, config_, &out.pts3d2, &out.conf2);
  return out;
}

std::vector<std::pair<std::string, std::shared_ptr<LinearImpl>>> Dust3rImpl::NamedLinears() {
  std::vector<std::pair<std::string, std::shared_ptr<LinearImpl>>> out;
  for (const auto& kv : named_modules("", /*include_self=*/false)) {
    if (auto lin = std::dynamic_pointer_cast<LinearImpl>(kv.value())) {
      out.emplace_back(kv.key(), lin);
    }
  }
  return out;
}

std::vector<torch::Tensor> Dust3rImpl::UniqueParameters() {
  std::vector<torch::Tensor> out;
  std::unordered_set<const void*> seen;
  for (const auto& p : parameters()) {
    if (seen.insert(p.unsafeGetTensorImpl()).second) out.push_back(p);
  }
  return out;
}

Status LoadCheckpoint(Dust3rImpl& model, const std::string& path) {
  auto file_or = SafetensorsFile::Open(path);
  if (!file_or.ok()) return file_or.status();
  const SafetensorsFile& file = **file_or;
  bool has_dec2 = false;
  for (const auto& n : file.names()) has_dec2 = has_dec2 || StartsWith(n, "dec_blocks2.");

  auto params = model.named_parameters(/*recurse=*/true);
  std::vector<std::string> missing, wrong_shape, extra;
  std::set<std::string> used;
  std::vector<std::pair<torch::Tensor, std::string>> plan;  // parameter, source key
  for (const auto& kv : params) {
    std::string src = kv.key();
    if (!has_dec2 && StartsWith(src, "dec_blocks2.")) src = "dec_blocks." + src.substr(12);
    if (!file.Has(src)) {
      missing.push_back(kv.key());
      continue;
    }
    used.insert(src);
    auto view = file.Get(src);
    if (!view.ok()) return view.status().WithContext(path);
    std::vector<int64_t> want(kv.value().sizes().begin(), kv.value().sizes().end());
    if (view->shape != want) {
      wrong_shape.push_back(kv.key() + " " + ShapeString(view->shape) + " (model " +
                            ShapeString(want) + ")");
      continue;
    }
    plan.emplace_back(kv.value(), src);
  }
  for (const auto& n : file.names()) {
    if (!used.count(n) && !params.contains(n)) extra.push_back(n);
  }
  if (!missing.empty() || !wrong_shape.empty() || !extra.empty()) {
    std::string msg = "checkpoint " + path + " does not match the model configuration";
    if (!missing.empty()) msg += "; missing keys: " + JoinSome(missing);
    if (!extra.empty()) msg += "; unexpected keys: " + JoinSome(extra);
    if (!wrong_shape.empty()) msg += "; wrong shapes: " + JoinSome(wrong_shape);
    return InvalidArgument(msg + " (check --config)");
  }
  try {
    torch::NoGradGuard no_grad;
    for (auto& [param, src] : plan) {
      ASSIGN_OR_RETURN(torch::Tensor t, ReadTensor(file, src));
      if (!t.is_floating_point()) {
        return InvalidArgument("checkpoint " + path + ": tensor " + src + " is not floating point");
      }
      if (!torch::isfinite(t).all().item<bool>()) {
        return DataLoss("checkpoint " + path + ": tensor " + src + " holds NaN or Inf");
      }
      param.copy_(t);
    }
  } catch (const c10::Error& e) {
    return Internal("loading checkpoint " + path + ": " + e.what_without_backtrace());
  }
  return Status::Ok();
}

Status SaveCheckpoint(Dust3rImpl& model, const std::string& path,
                      const std::map<std::string, std::string>& metadata) {
  SafetensorsWriter writer;
  try {
    for (const auto& kv : model.named_parameters(true)) {
      auto t = kv.value().detach().to(torch::kCPU, torch::kFloat).contiguous();
      std::vector<int64_t> shape(t.sizes().begin(), t.sizes().end());
      writer.AddF32(kv.key(), shape, t.data_ptr<float>());
    }
  } catch (const c10::Error& e) {
    return Internal("saving checkpoint " + path + ": " + e.what_without_backtrace());
  }
  writer.SetMetadata("format", "pt");
  writer.SetMetadata("dust3r_config", model.config().ToJson());
  for (const auto& [k, v] : metadata) writer.SetMetadata(k, v);
  return writer.WriteFile(path);
}

StatusOr<Dust3rConfig> ResolveConfig(const std::string& weights_path,
                                     const std::string& config_path) {
  if (!config_path.empty()) return Dust3rConfig::FromJsonFile(config_path);
  auto file = SafetensorsFile::Open(weights_path);
  if (!file.ok()) return file.status();
  auto it = (*file)->metadata().find("dust3r_config");
  if (it != (*file)->metadata().end()) {
    auto c = Dust3rConfig::FromJson(it->second);
    if (!c.ok()) return c.status().WithContext(weights_path + " metadata dust3r_config");
    return c;
  }
  std::string sibling = weights_path;
  const std::string ext = ".safetensors";
  if (sibling.size() > ext.size() && sibling.compare(sibling.size() - ext.size(), ext.size(), ext) == 0) {
    sibling.resize(sibling.size() - ext.size());
  }
  sibling += ".json";
  if (FileExists(sibling)) return Dust3rConfig::FromJsonFile(sibling);
  return InvalidArgument("no model config for " + weights_path +
                         ": pass --config CONFIG.json (tools/convert_checkpoint.py writes one)");
}

StatusOr<torch::Device> ParseDevice(const std::string& device) {
  try {
    torch::Device d(device);
    if (d.is_cuda() && !torch::cuda::is_available()) {
      return FailedPrecondition("device " + device + " requested but CUDA is not available");
    }
    if (!d.is_cpu() && !d.is_cuda()) return InvalidArgument("unsupported device " + device);
    return d;
  } catch (const c10::Error&) {
    return InvalidArgument("bad device '" + device + "' (use cpu, cuda or cuda:N)");
  }
}

StatusOr<std::shared_ptr<Dust3rImpl>> LoadModel(const std::string& weights_path,
                                                const std::string& config_path,
                                                const std::string& device) {
  ASSIGN_OR_RETURN(torch::Device dev, ParseDevice(device));
  ASSIGN_OR_RETURN(Dust3rConfig config, ResolveConfig(weights_path, config_path));
  try {
    std::shared_ptr<Dust3rImpl> model;
    {
      SkipInitGuard no_init;  // every parameter is loaded next
      model = std::make_shared<Dust3rImpl>(config);
    }
    RETURN_IF_ERROR(LoadCheckpoint(*model, weights_path));
    model->to(dev);
    model->eval();
    return model;
  } catch (const c10::Error& e) {
    return ResourceExhausted("building the model: " + std::string(e.what_without_backtrace()));
  }
}

// ---- tensor_io.h ------------------------------------------------------------------

StatusOr<torch::Tensor> ReadTensor(const SafetensorsFile& file, const std::string& name) {
  ASSIGN_OR_RETURN(TensorView view, file.Get(name));
  torch::ScalarType st;
  switch (view.dtype) {
    case DType::kF64: st = torch::kDouble; break;
    case DType::kF32: st = torch::kFloat; break;
    case DType::kF16: st = torch::kHalf; break;
    case DType::kBF16: st = torch::kBFloat16; break;
    case DType::kI64: st = torch::kLong; break;
    case DType::kI32: st = torch::kInt; break;
    case DType::kI16: st = torch::kShort; break;
    case DType::kI8: st = torch::kChar; break;
    case DType::kU8: st = torch::kByte; break;
    case DType::kBool: st = torch::kBool; break;
    default: return InvalidArgument("tensor " + name + ": unsupported dtype");
  }
  auto t = torch::empty(view.shape, torch::TensorOptions().dtype(st));
  if (static_cast<size_t>(t.nbytes()) != view.bytes) {
    return DataLoss("tensor " + name + ": byte size does not match its shape");
  }
  if (view.bytes) std::memcpy(t.data_ptr(), view.data, view.bytes);
  return t;
}

Status AddTensor(SafetensorsWriter& writer, const std::string& name, const torch::Tensor& t) {
  DType dt;
  switch (t.scalar_type()) {
    case torch::kDouble: dt = DType::kF64; break;
    case torch::kFloat: dt = DType::kF32; break;
    case torch::kHalf: dt = DType::kF16; break;
    case torch::kBFloat16: dt = DType::kBF16; break;
    case torch::kLong: dt = DType::kI64; break;
    case torch::kInt: dt = DType::kI32; break;
    case torch::kByte: dt = DType::kU8; break;
    case torch::kBool: dt = DType::kBool; break;
    default: return InvalidArgument("tensor " + name + ": unsupported dtype for safetensors");
  }
  auto c = t.detach().to(torch::kCPU).contiguous();
  std::vector<int64_t> shape(c.sizes().begin(), c.sizes().end());
  writer.Add(name, dt, shape, c.data_ptr(), c.nbytes());
  return Status::Ok();
}

Status WriteTensors(const std::string& path,
                    const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                    const std::map<std::string, std::string>& metadata) {
  SafetensorsWriter writer;
  for (const auto& [name, t] : tensors) RETURN_IF_ERROR(AddTensor(writer, name, t));
  for (const auto& [k, v] : metadata) writer.SetMetadata(k, v);
  return writer.WriteFile(path);
}

}  // namespace fleetcal::model
