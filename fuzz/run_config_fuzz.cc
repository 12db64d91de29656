// Fuzzes the run config parser: any JSON gives a config that passes Check() and
// round-trips through ToJson(), or an error.
#include <cstdint>
#include <string>

#include "jobs/run_config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  auto c = fleetcal::jobs::RunConfig::FromJson(j);
  if (!c.ok()) return 0;
  if (!c->Check().ok()) __builtin_trap();
  auto again = fleetcal::jobs::RunConfig::FromJson(c->ToJson());
  if (!again.ok() || again->Hash() != c->Hash()) __builtin_trap();
  return 0;
}
