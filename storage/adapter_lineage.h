// What an adapter file says about where it came from: the SHA-256 of the base
// weights it was trained on and of the run config, from its safetensors
// metadata (base_model_sha256, run_config_sha256; jobs/model/lora.h). The
// store keys an adapter's aliases by its base model, so that a fleet running
// one base model is never handed an adapter of another.
#pragma once

#include <string>

namespace fleetcal::storage {

struct AdapterLineage {
  std::string base_sha256;    // '' when the file does not say
  std::string config_sha256;  // likewise
};

// Reads the metadata of the safetensors file at `path` (mapped, not read
// whole). A file that is not safetensors, or lacks the keys, has an empty
// lineage rather than an error: the store keeps whatever bytes a worker sent.
AdapterLineage ReadAdapterLineage(const std::string& path);

}  // namespace fleetcal::storage
