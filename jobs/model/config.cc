#include "jobs/model/config.h"

#include <cmath>
#include <cstdlib>
#include <set>

#include <nlohmann/json.hpp>

#include "common/fs.h"

namespace fleetcal::model {
namespace {

using nlohmann::json;

constexpr double kInf = std::numeric_limits<double>::infinity();

// Python's json.dump writes float('inf') as a bare Infinity, which is not JSON.
// Replace the bare tokens outside strings by strings our readers understand.
std::string QuoteInfinities(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  bool in_string = false;
  for (size_t i = 0; i < text.size(); ++i) {
    char c = text[i];
    if (in_string) {
      out += c;
      if (c == '\\' && i + 1 < text.size()) {
        out += text[++i];
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    if (c == '"') {
      in_string = true;
      out += c;
    } else if (text.compare(i, 9, "-Infinity") == 0) {
      out += "\"-inf\"";
      i += 8;
    } else if (text.compare(i, 8, "Infinity") == 0) {
      out += "\"inf\"";
      i += 7;
    } else if (text.compare(i, 3, "NaN") == 0) {
      out += "\"nan\"";
      i += 2;
    } else {
      out += c;
    }
  }
  return out;
}

StatusOr<double> ReadNumber(const json& v, const std::string& field) {
  if (v.is_number()) return v.get<double>();
  if (v.is_string()) {
    std::string s = v.get<std::string>();
    if (s == "inf" || s == "Infinity" || s == "+inf") return kInf;
    if (s == "-inf" || s == "-Infinity") return -kInf;
  }
  return InvalidArgument("config field '" + field + "': expected a number, got " + v.dump());
}

StatusOr<OutputMode> ReadMode(const json& v, const std::string& field) {
  if (!v.is_array() || v.size() != 3 || !v[0].is_string()) {
    return InvalidArgument("config field '" + field +
                           "': expected [mode, vmin, vmax], got " + v.dump());
  }
  OutputMode m;
  m.mode = v[0].get<std::string>();
  ASSIGN_OR_RETURN(m.vmin, ReadNumber(v[1], field + "[1]"));
  ASSIGN_OR_RETURN(m.vmax, ReadNumber(v[2], field + "[2]"));
  return m;
}

json ModeToJson(const OutputMode& m) {
  auto num = [](double x) -> json {
    if (std::isinf(x)) return x > 0 ? json("inf") : json("-inf");
    return json(x);
  };
  return json::array({m.mode, num(m.vmin), num(m.vmax)});
}

template <typename T>
Status ReadField(const json& args, const char* name, T* out) {
  auto it = args.find(name);
  if (it == args.end()) return Status::Ok();
  try {
    *out = it->get<T>();
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("config field '") + name + "': " + e.what());
  }
  return Status::Ok();
}

}  // namespace

Dust3rConfig Dust3rConfig::ViTLarge512Dpt() {
  Dust3rConfig c;
  c.img_size_h = 512;
  c.img_size_w = 512;
  c.enc_embed_dim = 1024;
  c.enc_depth = 24;
  c.enc_num_heads = 16;
  c.dec_embed_dim = 768;
  c.dec_depth = 12;
  c.dec_num_heads = 12;
  c.head_type = HeadType::kDpt;
  return c;
}

StatusOr<Dust3rConfig> Dust3rConfig::FromJson(const std::string& json_text) {
  json doc;
  try {
    doc = json::parse(QuoteInfinities(json_text));
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("model config is not valid JSON: ") + e.what());
  }
  if (!doc.is_object()) return InvalidArgument("model config: expected a JSON object");
  const json& args = doc.contains("constructor_args") ? doc["constructor_args"] : doc;
  if (!args.is_object()) return InvalidArgument("model config: constructor_args is not an object");

  static const std::set<std::string> kKnown = {
      "img_size", "patch_size", "enc_embed_dim", "enc_depth", "enc_num_heads",
      "dec_embed_dim", "dec_depth", "dec_num_heads", "mlp_ratio", "norm_im2_in_dec",
      "pos_embed", "patch_embed_cls", "head_type", "output_mode", "depth_mode",
      "conf_mode", "landscape_only", "freeze", "mask_ratio", "norm_layer"};
  for (auto it = args.begin(); it != args.end(); ++it) {
    if (!kKnown.count(it.key())) {
      return InvalidArgument("model config: unknown field '" + it.key() + "'");
    }
  }

  Dust3rConfig c;
  if (auto it = args.find("img_size"); it != args.end()) {
    if (it->is_number_integer()) {
      c.img_size_h = c.img_size_w = it->get<int>();
    } else if (it->is_array() && it->size() == 2 && (*it)[0].is_number_integer() &&
               (*it)[1].is_number_integer()) {
      c.img_size_h = (*it)[0].get<int>();
      c.img_size_w = (*it)[1].get<int>();
    } else {
      return InvalidArgument("model config field 'img_size': expected an int or [H, W]");
    }
  }
  RETURN_IF_ERROR(ReadField(args, "patch_size", &c.patch_size));
  RETURN_IF_ERROR(ReadField(args, "enc_embed_dim", &c.enc_embed_dim));
  RETURN_IF_ERROR(ReadField(args, "enc_depth", &c.enc_depth));
  RETURN_IF_ERROR(ReadField(args, "enc_num_heads", &c.enc_num_heads));
  RETURN_IF_ERROR(ReadField(args, "dec_embed_dim", &c.dec_embed_dim));
  RETURN_IF_ERROR(ReadField(args, "dec_depth", &c.dec_depth));
  RETURN_IF_ERROR(ReadField(args, "dec_num_heads", &c.dec_num_heads));
  RETURN_IF_ERROR(ReadField(args, "mlp_ratio", &c.mlp_ratio));
  RETURN_IF_ERROR(ReadField(args, "norm_im2_in_dec", &c.norm_im2_in_dec));
  RETURN_IF_ERROR(ReadField(args, "pos_embed", &c.pos_embed));
  RETURN_IF_ERROR(ReadField(args, "patch_embed_cls", &c.patch_embed_cls));
  RETURN_IF_ERROR(ReadField(args, "output_mode", &c.output_mode));
  RETURN_IF_ERROR(ReadField(args, "landscape_only", &c.landscape_only));
  RETURN_IF_ERROR(ReadField(args, "freeze", &c.freeze));
  if (auto it = args.find("head_type"); it != args.end()) {
    std::string h = it->is_string() ? it->get<std::string>() : "";
    if (h == "linear") {
      c.head_type = HeadType::kLinear;
    } else if (h == "dpt") {
      c.head_type = HeadType::kDpt;
    } else {
      return InvalidArgument("model config field 'head_type': expected 'linear' or 'dpt', got " +
                             it->dump());
    }
  }
  if (auto it = args.find("depth_mode"); it != args.end()) {
    ASSIGN_OR_RETURN(c.depth_mode, ReadMode(*it, "depth_mode"));
  }
  if (auto it = args.find("conf_mode"); it != args.end()) {
    if (it->is_null()) {
      c.has_conf = false;
    } else {
      ASSIGN_OR_RETURN(c.conf_mode, ReadMode(*it, "conf_mode"));
    }
  }
  RETURN_IF_ERROR(c.Check());
  return c;
}

StatusOr<Dust3rConfig> Dust3rConfig::FromJsonFile(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  auto c = FromJson(text);
  if (!c.ok()) return c.status().WithContext(path);
  return c;
}

std::string Dust3rConfig::ToJson() const {
  json args = {
      {"pos_embed", pos_embed},
      {"patch_embed_cls", patch_embed_cls},
      {"img_size", json::array({img_size_h, img_size_w})},
      {"patch_size", patch_size},
      {"head_type", head_type == HeadType::kDpt ? "dpt" : "linear"},
      {"output_mode", output_mode},
      {"depth_mode", ModeToJson(depth_mode)},
      {"conf_mode", has_conf ? ModeToJson(conf_mode) : json(nullptr)},
      {"enc_embed_dim", enc_embed_dim},
      {"enc_depth", enc_depth},
      {"enc_num_heads", enc_num_heads},
      {"dec_embed_dim", dec_embed_dim},
      {"dec_depth", dec_depth},
      {"dec_num_heads", dec_num_heads},
      {"mlp_ratio", mlp_ratio},
      {"norm_im2_in_dec", norm_im2_in_dec},
      {"landscape_only", landscape_only},
      {"freeze", freeze},
  };
  return json{{"constructor_args", args}}.dump(1);
}

double Dust3rConfig::rope_freq() const {
  return std::strtod(pos_embed.c_str() + 4, nullptr);
}

Status Dust3rConfig::Check() const {
  auto positive = [](int v, const char* name) -> Status {
    if (v <= 0) return InvalidArgument(std::string("model config: ") + name + " must be > 0");
    return Status::Ok();
  };
  RETURN_IF_ERROR(positive(patch_size, "patch_size"));
  RETURN_IF_ERROR(positive(enc_embed_dim, "enc_embed_dim"));
  RETURN_IF_ERROR(positive(enc_depth, "enc_depth"));
  RETURN_IF_ERROR(positive(enc_num_heads, "enc_num_heads"));
  RETURN_IF_ERROR(positive(dec_embed_dim, "dec_embed_dim"));
  RETURN_IF_ERROR(positive(dec_depth, "dec_depth"));
  RETURN_IF_ERROR(positive(dec_num_heads, "dec_num_heads"));
  if (img_size_h % patch_size != 0 || img_size_w % patch_size != 0) {
    return InvalidArgument("model config: img_size must be a multiple of patch_size");
  }
  // RoPE2D splits each head in (y, x) halves, and each half in (cos, sin) pairs.
  if (enc_embed_dim % enc_num_heads != 0 || (enc_embed_dim / enc_num_heads) % 4 != 0) {
    return InvalidArgument("model config: enc_embed_dim / enc_num_heads must be a multiple of 4");
  }
  if (dec_embed_dim % dec_num_heads != 0 || (dec_embed_dim / dec_num_heads) % 4 != 0) {
    return InvalidArgument("model config: dec_embed_dim / dec_num_heads must be a multiple of 4");
  }
  if (mlp_ratio <= 0) return InvalidArgument("model config: mlp_ratio must be > 0");
  if (pos_embed.rfind("RoPE", 0) != 0 || !(rope_freq() > 0)) {
    return InvalidArgument("model config: pos_embed '" + pos_embed +
                           "' is not supported (only RoPE<freq>, e.g. RoPE100)");
  }
  if (patch_embed_cls != "PatchEmbedDust3R" && patch_embed_cls != "ManyAR_PatchEmbed") {
    return InvalidArgument("model config: unknown patch_embed_cls '" + patch_embed_cls + "'");
  }
  if (output_mode != "pts3d") {
    return InvalidArgument("model config: output_mode '" + output_mode + "' is not supported");
  }
  if (depth_mode.mode != "exp" && depth_mode.mode != "linear" && depth_mode.mode != "square") {
    return InvalidArgument("model config: depth_mode '" + depth_mode.mode + "' is not supported");
  }
  // The official reg_dense_depth asserts unbounded depth.
  if (!(std::isinf(depth_mode.vmin) && depth_mode.vmin < 0 && std::isinf(depth_mode.vmax) &&
        depth_mode.vmax > 0)) {
    return InvalidArgument("model config: depth_mode bounds must be (-inf, inf)");
  }
  if (has_conf && conf_mode.mode != "exp" && conf_mode.mode != "sigmoid") {
    return InvalidArgument("model config: conf_mode '" + conf_mode.mode + "' is not supported");
  }
  if (has_conf && !(conf_mode.vmax > conf_mode.vmin)) {
    return InvalidArgument("model config: conf_mode needs vmin < vmax");
  }
  if (head_type == HeadType::kDpt && dec_depth <= 9) {
    return InvalidArgument("model config: the DPT head needs dec_depth > 9 (create_dpt_head)");
  }
  if (freeze != "none" && freeze != "mask" && freeze != "encoder") {
    return InvalidArgument("model config: freeze must be none, mask or encoder");
  }
  return Status::Ok();
}

}  // namespace fleetcal::model
