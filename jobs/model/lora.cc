#include "jobs/model/lora.h"

#include <cmath>
#include <map>
#include <set>

#include <ATen/CPUGeneratorImpl.h>
#include <nlohmann/json.hpp>

#include "common/fs.h"
#include "common/safetensors.h"
#include "jobs/model/tensor_io.h"

namespace fleetcal::model {
namespace {

const char kPrefix[] = "base_model.model.";

bool MatchesTarget(const std::string& module, const std::string& target) {
  if (module == target) return true;
  return module.size() > target.size() &&
         module.compare(module.size() - target.size(), target.size(), target) == 0 &&
         module[module.size() - target.size() - 1] == '.';
}

std::vector<std::pair<std::string, std::shared_ptr<LinearImpl>>> AdaptedLinears(
    Dust3rImpl& model) {
  std::vector<std::pair<std::string, std::shared_ptr<LinearImpl>>> out;
  for (auto& [name, lin] : model.NamedLinears()) {
    if (lin->has_lora()) out.emplace_back(name, lin);
  }
  return out;
}

}  // namespace

Status LoraOptions::Check() const {
  if (rank <= 0) return InvalidArgument("lora: rank must be > 0");
  if (!(alpha > 0)) return InvalidArgument("lora: alpha must be > 0");
  if (targets.empty()) return InvalidArgument("lora: targets must not be empty");
  return Status::Ok();
}

StatusOr<int> ApplyLora(Dust3rImpl& model, const LoraOptions& options) {
  RETURN_IF_ERROR(options.Check());
  if (model.lora_state.rank != 0) {
    return FailedPrecondition("lora: the model already has adapters");
  }
  auto gen = at::detail::createCPUGenerator(options.seed);
  int count = 0;
  try {
    torch::NoGradGuard no_grad;
    for (auto& [name, lin] : model.NamedLinears()) {
      bool hit = false;
      for (const auto& t : options.targets) hit = hit || MatchesTarget(name, t);
      if (!hit) continue;
      torch::Tensor a_init;
      if (lin->weight.device().type() != torch::kMeta) {
        // kaiming_uniform_(a=sqrt(5)) of PEFT: bound = 1 / sqrt(fan_in).
        const double bound = 1.0 / std::sqrt(static_cast<double>(lin->in_features));
        a_init = torch::empty({options.rank, lin->in_features}).uniform_(-bound, bound, gen);
      }
      lin->AddLora(options.rank, options.alpha, a_init);
      ++count;
    }
    for (auto& p : model.parameters()) p.requires_grad_(false);
  } catch (const c10::Error& e) {
    return Internal(std::string("lora: ") + e.what_without_backtrace());
  }
  if (count == 0) return InvalidArgument("lora: no linear layer matches the targets");
  model.lora_state.rank = options.rank;
  model.lora_state.alpha = options.alpha;
  model.lora_state.targets = options.targets;
  return count;
}

std::vector<std::pair<std::string, torch::Tensor>> LoraParameters(Dust3rImpl& model) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (auto& [name, lin] : AdaptedLinears(model)) {
    out.emplace_back(kPrefix + name + ".lora_A.weight", lin->lora_a);
    out.emplace_back(kPrefix + name + ".lora_B.weight", lin->lora_b);
  }
  return out;
}

int64_t CountLoraParameters(Dust3rImpl& model) {
  int64_t n = 0;
  for (auto& kv : LoraParameters(model)) n += kv.second.numel();
  return n;
}

void MergeLora(Dust3rImpl& model) {
  for (auto& [name, lin] : AdaptedLinears(model)) lin->MergeLora();
}

void UnmergeLora(Dust3rImpl& model) {
  for (auto& [name, lin] : AdaptedLinears(model)) lin->UnmergeLora();
}

StatusOr<std::string> SerializeAdapter(Dust3rImpl& model, const AdapterInfo& info) {
  if (model.lora_state.rank == 0) return FailedPrecondition("lora: the model has no adapters");
  SafetensorsWriter writer;
  try {
    const auto dtype = info.fp16 ? torch::kHalf : torch::kFloat;
    for (auto& [name, t] : LoraParameters(model)) {
      // A shape-only (meta) model serialises zeros: the file size without the weights.
      auto data = t.is_meta() ? torch::zeros(t.sizes(), dtype) : t.detach().to(dtype);
      RETURN_IF_ERROR(AddTensor(writer, name, data));
    }
  } catch (const c10::Error& e) {
    return Internal(std::string("lora: ") + e.what_without_backtrace());
  }
  writer.SetMetadata("format", "pt");
  writer.SetMetadata("fleetcal_lora", "1");
  writer.SetMetadata("rank", std::to_string(model.lora_state.rank));
  writer.SetMetadata("alpha", nlohmann::json(model.lora_state.alpha).dump());
  writer.SetMetadata("targets", nlohmann::json(model.lora_state.targets).dump());
  writer.SetMetadata("base_model_sha256", info.base_sha256);
  writer.SetMetadata("scenes", nlohmann::json(info.scenes).dump());
  writer.SetMetadata("dtype", info.fp16 ? "float16" : "float32");
  return writer.Serialize();
}

Status SaveAdapter(Dust3rImpl& model, const std::string& path, const AdapterInfo& info) {
  ASSIGN_OR_RETURN(std::string bytes, SerializeAdapter(model, info));
  return WriteFileAtomic(path, bytes);
}

StatusOr<LoadedAdapter> LoadAdapter(Dust3rImpl& model, const std::string& path,
                                    const std::string& expected_base_sha256) {
  ASSIGN_OR_RETURN(auto file, SafetensorsFile::Open(path));
  const auto& meta = file->metadata();
  auto get = [&](const char* key) -> StatusOr<std::string> {
    auto it = meta.find(key);
    if (it == meta.end()) {
      return InvalidArgument("adapter " + path + ": metadata lacks '" + key + "'");
    }
    return it->second;
  };
  LoadedAdapter info;
  try {
    ASSIGN_OR_RETURN(std::string rank, get("rank"));
    ASSIGN_OR_RETURN(std::string alpha, get("alpha"));
    ASSIGN_OR_RETURN(std::string targets, get("targets"));
    ASSIGN_OR_RETURN(info.base_sha256, get("base_model_sha256"));
    info.rank = std::stoi(rank);
    info.alpha = nlohmann::json::parse(alpha).get<double>();
    info.targets = nlohmann::json::parse(targets).get<std::vector<std::string>>();
    if (auto it = meta.find("scenes"); it != meta.end()) {
      info.scenes = nlohmann::json::parse(it->second).get<std::vector<std::string>>();
    }
  } catch (const std::exception& e) {
    return InvalidArgument("adapter " + path + ": bad metadata: " + e.what());
  }
  if (!expected_base_sha256.empty() && info.base_sha256 != expected_base_sha256) {
    return FailedPrecondition("adapter " + path + " was trained on base model " +
                              info.base_sha256 + ", not on the loaded base model " +
                              expected_base_sha256 + ": refusing to apply it");
  }
  if (model.lora_state.rank == 0) {
    LoraOptions o;
    o.rank = info.rank;
    o.alpha = info.alpha;
    o.targets = info.targets;
    auto applied = ApplyLora(model, o);
    if (!applied.ok()) return applied.status().WithContext("adapter " + path);
  } else if (model.lora_state.rank != info.rank || model.lora_state.alpha != info.alpha) {
    return FailedPrecondition("adapter " + path + ": the model already has adapters of another "
                              "rank or alpha");
  }
  for (auto& [name, lin] : AdaptedLinears(model)) {
    if (lin->lora_merged) {
      return FailedPrecondition("adapter " + path + ": unmerge the model's adapters first");
    }
  }
  auto params = LoraParameters(model);
  std::set<std::string> want;
  std::vector<std::string> missing, extra;
  for (auto& kv : params) {
    want.insert(kv.first);
    if (!file->Has(kv.first)) missing.push_back(kv.first);
  }
  for (const auto& n : file->names()) {
    if (!want.count(n)) extra.push_back(n);
  }
  if (!missing.empty() || !extra.empty()) {
    std::string msg = "adapter " + path + " does not fit the model";
    if (!missing.empty()) msg += "; missing: " + missing.front() + " (" +
                                 std::to_string(missing.size()) + " in all)";
    if (!extra.empty()) msg += "; unexpected: " + extra.front() + " (" +
                               std::to_string(extra.size()) + " in all)";
    return InvalidArgument(msg);
  }
  try {
    torch::NoGradGuard no_grad;
    for (auto& [name, t] : params) {
      ASSIGN_OR_RETURN(torch::Tensor src, ReadTensor(*file, name));
      if (src.sizes() != t.sizes() || !src.is_floating_point()) {
        return InvalidArgument("adapter " + path + ": tensor " + name +
                               " has the wrong shape or dtype");
      }
      t.copy_(src);
    }
  } catch (const c10::Error& e) {
    return Internal("adapter " + path + ": " + e.what_without_backtrace());
  }
  return info;
}

}  // namespace fleetcal::model
