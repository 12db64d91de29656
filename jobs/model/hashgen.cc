#include "jobs/model/hashgen.h"

#include <cmath>
#include <cstdlib>

#include <nlohmann/json.hpp>

#include "common/fs.h"

namespace fleetcal::model {

uint64_t Fnv1a64(const std::string& bytes) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}

uint64_t SplitMix64(uint64_t x) {
  uint64_t z = x + 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

void GenerateHashTensor(const HashGenTensor& spec, std::vector<float>* out) {
  int64_t n = 1;
  for (int64_t d : spec.shape) n *= d;
  out->resize(static_cast<size_t>(n));
  const double step = std::ldexp(1.0, -spec.shift);
  for (int64_t e = 0; e < n; ++e) {
    const uint64_t h = SplitMix64(spec.seed + static_cast<uint64_t>(e));
    const int64_t q = static_cast<int64_t>(h >> 52) - 2048;
    (*out)[static_cast<size_t>(e)] = static_cast<float>(spec.base + static_cast<double>(q) * step);
  }
}

StatusOr<std::vector<HashGenTensor>> ReadHashGenSpec(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  std::vector<HashGenTensor> out;
  try {
    // ordered_json keeps the file's key order.
    auto doc = nlohmann::ordered_json::parse(text);
    for (const auto& [name, t] : doc.at("tensors").items()) {
      HashGenTensor s;
      s.name = name;
      s.seed = std::strtoull(t.at("seed").get<std::string>().c_str(), nullptr, 16);
      s.base = t.at("base").get<double>();
      s.shift = t.at("shift").get<int>();
      s.shape = t.at("shape").get<std::vector<int64_t>>();
      s.generated_from = t.value("generated_from", name);
      s.check_sum = t.value("check_sum_f64", 0.0);
      if (t.contains("check_first4")) s.check_first4 = t["check_first4"].get<std::vector<double>>();
      out.push_back(std::move(s));
    }
  } catch (const nlohmann::json::exception& e) {
    return InvalidArgument("weight spec " + path + ": " + e.what());
  }
  return out;
}

}  // namespace fleetcal::model
