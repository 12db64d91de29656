// The reference data's bit-reproducible weight generator (B_weights_spec.json):
//   seed_k = FNV-1a-64(key); h = splitmix64(seed_k + e) for flat index e;
//   q = int(h >> 52) - 2048; value = base + q * 2^-shift (exact in float32).
// Lets tests rebuild config B's 40 M parameters instead of shipping 186 MB.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "common/status.h"

namespace fleetcal::model {

uint64_t Fnv1a64(const std::string& bytes);
uint64_t SplitMix64(uint64_t x);

struct HashGenTensor {
  std::string name;
  uint64_t seed = 0;
  double base = 0;
  int shift = 0;
  std::vector<int64_t> shape;
  std::string generated_from;
  double check_sum = 0;               // sum of all values, in float64
  std::vector<double> check_first4;   // the first values
};

// Fills `out` (numel of the shape) with the tensor's values.
void GenerateHashTensor(const HashGenTensor& spec, std::vector<float>* out);

// Reads the "tensors" of a spec file, in file order.
StatusOr<std::vector<HashGenTensor>> ReadHashGenSpec(const std::string& path);

}  // namespace fleetcal::model
