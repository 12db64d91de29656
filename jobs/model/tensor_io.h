// torch::Tensor <-> safetensors, on top of common/safetensors.h.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include <torch/torch.h>

#include "common/safetensors.h"
#include "common/status.h"

namespace fleetcal::model {

// A CPU tensor holding a copy of `name` (F64, F32, F16, BF16, I64, I32, I16, I8,
// U8, BOOL keep their dtype).
StatusOr<torch::Tensor> ReadTensor(const SafetensorsFile& file, const std::string& name);

// Adds `t` (any device; made contiguous on the CPU) under `name`, keeping its
// dtype (float, double, half, bfloat16, int64, int32, uint8, bool).
Status AddTensor(SafetensorsWriter& writer, const std::string& name, const torch::Tensor& t);

// Writes tensors in the given order, durably.
Status WriteTensors(const std::string& path,
                    const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                    const std::map<std::string, std::string>& metadata = {});

}  // namespace fleetcal::model
