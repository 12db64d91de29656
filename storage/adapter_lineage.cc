#include "storage/adapter_lineage.h"

#include "common/safetensors.h"

namespace fleetcal::storage {

AdapterLineage ReadAdapterLineage(const std::string& path) {
  AdapterLineage lineage;
  auto file = SafetensorsFile::Open(path);
  if (!file.ok()) return lineage;
  const auto& meta = (*file)->metadata();
  if (auto it = meta.find("base_model_sha256"); it != meta.end()) lineage.base_sha256 = it->second;
  if (auto it = meta.find("run_config_sha256"); it != meta.end()) lineage.config_sha256 = it->second;
  return lineage;
}

}  // namespace fleetcal::storage
